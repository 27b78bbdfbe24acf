/* Tiled light culling on the device (pyphongcl/culling.py drives it): per screen tile, the
 * ranged lights that can reach its pixels, for kernels/phong.cl's TILED variants.
 * Inputs: the planar G-buffer's positions and ids, every ranged light's bounding sphere (4
 * planes cx cy cz r^2) and index. Outputs: per tile two boxes and its valid-pixel count
 * (tile_bounds), the coarse tiles' boxes (merge_bounds), per tile its light count and list
 * (tile_lights; the coarse level also the survivors' spheres).
 *
 * The image is cut into tiles of tile_w x tile_h pixels (tiles_x per row, row-major). Per tile:
 *   tile_bounds   two axis-aligned boxes of its valid pixels' positions (camera-relative frame
 *                 of the planar G-buffer; background ids < 0 and padding excluded): the pixels
 *                 nearer than the middle of the tile's distance range from the origin (the
 *                 camera) and the farther ones, so that a tile on a silhouette (a sphere in
 *                 front of a far wall) is not one box spanning the gap between them (the idea
 *                 of Harada 2012, "A 2.5D culling for Forward+", with two depth cells); and the
 *                 number of valid pixels. An empty box keeps lo = +inf, hi = -inf.
 *   merge_bounds  one box per coarse tile of ratio x ratio tiles (the union of their boxes).
 *   tile_lights   the lights whose bounding sphere can touch the tile's box: sphere-box test
 *                 by the squared distance from the centre to the box (Arvo 1990, "A simple
 *                 method for box-sphere intersection testing", Graphics Gems I). Two levels:
 *                 coarse tiles test every light and keep a compacted copy of the survivors'
 *                 spheres; tiles then test only their coarse tile's survivors. Every count is
 *                 the true count: where it exceeds the capacity the list is incomplete and the
 *                 consumer falls back to all lights (the coarse level: the tiles below test
 *                 every light; the shading kernel: brute force for that tile). Nothing is
 *                 ever dropped.
 * Spheres: spot cones are bounded on the host (pyphongcl/culling.py); r^2 is inflated there by
 * a relative 2e-4 so float rounding here (a few ulp) can never reject a light the shading
 * kernel's exact d^2 <= r^2 test would accept. Padding entries have r^2 = -1 (never hit).
 *
 * Lists: tile t's entries start at t * (capacity + LIST_PAD); compacted lists are padded with
 * r^2 = -1 up to a multiple of V, so the next level reads whole vectors.
 * Types: kernels/real.h (PRECISION_FLOAT64: double, V = 8; else float, V = 16). Built-ins are
 * fine here (no light loop of the shading kernel), but the hot light loop uses operators.
 */
/* Vector loads at any element: vloadN is an out-of-line call in PoCL 3.0, and so are fmin /
 * fmax (MIN_ / MAX_ below). On x86
 * (PoCL's CPU device) the loads go through a vector type of element alignment instead: plain
 * unaligned moves, no call. */
#if defined(__x86_64__) || defined(__i386__)
#define VLOAD_UNALIGNED 1
#endif
/* vectors of V = LANES reals on every target (real.h: REAL_VECTORS); maskv the comparison
 * mask of realv, masks one lane of it */
#define REAL_VECTORS
#include "real.h"
#include "layout.h"
#define V LANES
typedef intv maskv;
typedef intr masks;
#define BIG ((real)INFINITY)
#if V == 16
typedef int16 idv;
#define VLOAD_REAL(off, p) vload16((off), (p))
#define VLOAD_ID(p) vload16(0, (p))
#else
typedef int8 idv;
#define VLOAD_REAL(off, p) vload8((off), (p))
#define VLOAD_ID(p) vload8(0, (p))
#endif
#if defined(VLOAD_UNALIGNED)
typedef realv realv_u __attribute__((aligned(sizeof(real))));
typedef idv idv_u __attribute__((aligned(4)));
#define VLOADN(off, p) (*(__global const realv_u *)((p) + V * (off)))
#define VLOADI(p) (*(__global const idv_u *)(p))
#else
#define VLOADN(off, p) VLOAD_REAL((off), (p))
#define VLOADI(p) VLOAD_ID(p)
#endif
#define WHERE(c, a, b) ((c) ? (a) : (b))

/* horizontal min / max / or of a V-vector */
#if V == 16
#define HRED(op, v, out) { __typeof__((v).lo) h8 = op((v).lo, (v).hi);                       \
    __typeof__(h8.lo) h4 = op(h8.lo, h8.hi); __typeof__(h4.lo) h2 = op(h4.lo, h4.hi);        \
    out = op(h2.lo, h2.hi); }
#else
#define HRED(op, v, out) { __typeof__((v).lo) h4 = op((v).lo, (v).hi);                       \
    __typeof__(h4.lo) h2 = op(h4.lo, h4.hi); out = op(h2.lo, h2.hi); }
#endif
#define OR_(a, b) ((a) | (b))
#define ADD_(a, b) ((a) + (b))
/* min / max as selects (fmin / fmax are calls in PoCL 3.0); no NaN reaches them (valid
 * positions are finite; empty boxes are +-inf) */
#define MIN_(a, b) WHERE((b) < (a), (b), (a))
#define MAX_(a, b) WHERE((b) > (a), (b), (a))

/* One work-item per tile. position: 3 planes of `plane` reals; ids: 1 plane. The buffers
 * carry V elements of slack after the last plane (pyphongcl/shader.py), so a vector load
 * starting at any valid pixel stays inside them; lanes past the tile's row end are masked. */
__kernel void tile_bounds(const int n_tiles, const int tiles_x, const int tile_w,
                          const int tile_h, const int width, const int height,
                          const int plane, __global const real *position,
                          __global const int *ids, __global real *bounds,
                          __global int *valid)
{
    const int t = get_global_id(0);
    if (t >= n_tiles) return;
    const int tx = t % tiles_x, ty = t / tiles_x;
    const int x0 = tx * tile_w, y0 = ty * tile_h;
    const int x1 = min(x0 + tile_w, width), y1 = min(y0 + tile_h, height);
#if V == 16
    const int16 lane = (int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
#else
    const int8 lane = (int8)(0, 1, 2, 3, 4, 5, 6, 7);
#endif
    /* pass 1: the range of squared distances from the origin, and the count */
    realv dmin = BIG, dmax = -BIG;
#if V == 16
    int16 nv = 0;   /* per-lane valid counts (masks are -1): one horizontal sum at the end */
#else
    int8 nv = 0;
#endif
    for (int y = y0; y < y1; ++y) {
        for (int x = x0; x < x1; x += V) {
            const int p = y * width + x;
#if V == 16
            const int16 id = VLOADI(ids + p);
            const int16 ok = (id >= 0) & (lane < x1 - x);
            const maskv m = ok;
#else
            const int8 id = VLOADI(ids + p);
            const int8 ok = (id >= 0) & (lane < x1 - x);
            const maskv m = convert_long8(ok);
#endif
            nv -= ok;
            const realv qx = VLOADN(0, position + p), qy = VLOADN(0, position + plane + p);
            const realv qz = VLOADN(0, position + 2 * plane + p);
            const realv q2 = qx * qx + qy * qy + qz * qz;
            dmin = WHERE(m & (q2 < dmin), q2, dmin); dmax = WHERE(m & (q2 > dmax), q2, dmax);
        }
    }
    int n;
    HRED(ADD_, nv, n)
    real smin, smax;
    HRED(MIN_, dmin, smin) HRED(MAX_, dmax, smax)
    /* split at the middle distance; any split is correct (each pixel is in one box) */
    const real split = n ? (real)0.25f * (sqrt(smin) + sqrt(smax)) * (sqrt(smin) + sqrt(smax))
                         : (real)0;
    /* pass 2: the near box (q2 <= split) and the far box */
    realv lox = BIG, loy = BIG, loz = BIG, hix = -BIG, hiy = -BIG, hiz = -BIG;
    realv fox = BIG, foy = BIG, foz = BIG, gix = -BIG, giy = -BIG, giz = -BIG;
    for (int y = y0; n && y < y1; ++y) {
        for (int x = x0; x < x1; x += V) {
            const int p = y * width + x;
#if V == 16
            const int16 id = VLOADI(ids + p);
            const int16 ok = (id >= 0) & (lane < x1 - x);
            maskv m = ok;
#else
            const int8 id = VLOADI(ids + p);
            const int8 ok = (id >= 0) & (lane < x1 - x);
            maskv m = convert_long8(ok);
#endif
            const realv qx = VLOADN(0, position + p), qy = VLOADN(0, position + plane + p);
            const realv qz = VLOADN(0, position + 2 * plane + p);
            const maskv near = (qx * qx + qy * qy + qz * qz) <= split;
            const maskv f = m & ~near;
            fox = WHERE(f & (qx < fox), qx, fox); gix = WHERE(f & (qx > gix), qx, gix);
            foy = WHERE(f & (qy < foy), qy, foy); giy = WHERE(f & (qy > giy), qy, giy);
            foz = WHERE(f & (qz < foz), qz, foz); giz = WHERE(f & (qz > giz), qz, giz);
            m &= near;
            lox = WHERE(m & (qx < lox), qx, lox); hix = WHERE(m & (qx > hix), qx, hix);
            loy = WHERE(m & (qy < loy), qy, loy); hiy = WHERE(m & (qy > hiy), qy, hiy);
            loz = WHERE(m & (qz < loz), qz, loz); hiz = WHERE(m & (qz > hiz), qz, hiz);
        }
    }
    __global real *b = bounds + BOUNDS_STRIDE * t;
    HRED(MIN_, lox, b[0]) HRED(MIN_, loy, b[1]) HRED(MIN_, loz, b[2])
    HRED(MAX_, hix, b[4]) HRED(MAX_, hiy, b[5]) HRED(MAX_, hiz, b[6])
    HRED(MIN_, fox, b[8]) HRED(MIN_, foy, b[9]) HRED(MIN_, foz, b[10])
    HRED(MAX_, gix, b[12]) HRED(MAX_, giy, b[13]) HRED(MAX_, giz, b[14])
    b[3] = 0; b[7] = 0; b[11] = 0; b[15] = 0;
    valid[t] = n;
}

/* One work-item per coarse tile: union of the boxes of its ratio x ratio tiles. */
__kernel void merge_bounds(const int n_coarse, const int coarse_x, const int ratio,
                           const int tiles_x, const int tiles_y,
                           __global const real *bounds, __global const int *valid,
                           __global real *coarse_bounds, __global int *coarse_valid)
{
    const int c = get_global_id(0);
    if (c >= n_coarse) return;
    const int cx = c % coarse_x, cy = c / coarse_x;
    real lo0 = BIG, lo1 = BIG, lo2 = BIG, hi0 = -BIG, hi1 = -BIG, hi2 = -BIG;
    int n = 0;
    for (int ty = cy * ratio; ty < min(cy * ratio + ratio, tiles_y); ++ty)
        for (int tx = cx * ratio; tx < min(cx * ratio + ratio, tiles_x); ++tx) {
            const int t = ty * tiles_x + tx;
            if (valid[t] == 0) continue;
            __global const real *b = bounds + BOUNDS_STRIDE * t;
            for (int h = 0; h < BOUNDS_STRIDE; h += BOUNDS_STRIDE / 2) {
                lo0 = MIN_(lo0, b[h]); lo1 = MIN_(lo1, b[h + 1]); lo2 = MIN_(lo2, b[h + 2]);
                hi0 = MAX_(hi0, b[h + 4]); hi1 = MAX_(hi1, b[h + 5]); hi2 = MAX_(hi2, b[h + 6]);
            }
            n += valid[t];
        }
    __global real *o = coarse_bounds + BOUNDS_STRIDE * c;   /* box 2 = box 1 */
    for (int h = 0; h < BOUNDS_STRIDE; h += BOUNDS_STRIDE / 2) {
        o[h] = lo0; o[h + 1] = lo1; o[h + 2] = lo2; o[h + 3] = 0;
        o[h + 4] = hi0; o[h + 5] = hi1; o[h + 6] = hi2; o[h + 7] = 0;
    }
    coarse_valid[c] = n;
}

/* One work-item per tile of this level (level: layout.py CULL_LEVEL, by value). Candidates: the parent (coarse) tile's compacted list
 * when there is a parent (ratio > 0) that did not overflow, else every light (all_*: 4 planes
 * cx cy cz r^2 of stride n_all, n_all a multiple of V, and the light indices).
 * compact != 0: write the survivors' spheres (4 planes of stride out_stride) and indices,
 * padded with r^2 = -1 to a multiple of V (for the level below); else write indices only.
 * count[t] is always the true number of survivors, also past the capacity. */
__kernel void tile_lights(const cull_level level,
                          __global const real *bounds, __global const int *valid,
                          __global const real *all_sph, __global const int *all_idx,
                          __global const real *par_sph, __global const int *par_idx,
                          __global const int *par_count,
                          __global int *count, __global real *out_sph, __global int *out_idx)
{
    const int n_tiles = level.n_tiles, tiles_x = level.tiles_x, n_all = level.n_all;
    const int par_stride = level.par_stride, par_cap = level.par_cap, par_x = level.par_x;
    const int ratio = level.ratio, capacity = level.capacity, compact = level.compact;
    const int out_stride = level.out_stride;
    const int t = get_global_id(0);
    if (t >= n_tiles) return;
    if (valid[t] == 0) { count[t] = 0; return; }   /* empty tile: no pixel to light */
    __global const real *b = bounds + BOUNDS_STRIDE * t;
    const real lox = b[0], loy = b[1], loz = b[2], hix = b[4], hiy = b[5], hiz = b[6];
    const real fox = b[8], foy = b[9], foz = b[10], gix = b[12], giy = b[13], giz = b[14];

    __global const real *sph = all_sph;
    __global const int *idx = all_idx;
    int stride = n_all, n_src = n_all;
    if (ratio > 0) {
        const int pt = (t / tiles_x / ratio) * par_x + (t % tiles_x) / ratio;
        const int pc = par_count[pt];
        if (pc <= par_cap) {
            const int base = pt * (par_cap + LIST_PAD);
            sph = par_sph + base; idx = par_idx + base; stride = par_stride;
            n_src = (pc + V - 1) / V * V;
        }
    }
    const int base_out = t * (capacity + LIST_PAD);
    int c = 0;
    for (int k0 = 0; k0 < n_src; k0 += V) {
        const realv cx = VLOADN(0, sph + k0), cy = VLOADN(0, sph + stride + k0);
        const realv cz = VLOADN(0, sph + 2 * stride + k0);
        const realv r2 = VLOADN(0, sph + 3 * stride + k0);
        realv ax = lox - cx, bx = cx - hix, ay = loy - cy, by = cy - hiy;
        realv az = loz - cz, bz = cz - hiz;
        ax = WHERE(bx > ax, bx, ax); ay = WHERE(by > ay, by, ay); az = WHERE(bz > az, bz, az);
        ax = WHERE(ax > (real)0, ax, (real)0); ay = WHERE(ay > (real)0, ay, (real)0);
        az = WHERE(az > (real)0, az, (real)0);
        realv ex = fox - cx, fx = cx - gix, ey = foy - cy, fy = cy - giy;
        realv ez = foz - cz, fz = cz - giz;
        ex = WHERE(fx > ex, fx, ex); ey = WHERE(fy > ey, fy, ey); ez = WHERE(fz > ez, fz, ez);
        ex = WHERE(ex > (real)0, ex, (real)0); ey = WHERE(ey > (real)0, ey, (real)0);
        ez = WHERE(ez > (real)0, ez, (real)0);
        const maskv hit = ((ax * ax + ay * ay + az * az) <= r2)
                        | ((ex * ex + ey * ey + ez * ez) <= r2);
        masks any_hit;
        HRED(OR_, hit, any_hit)
        if (!any_hit) continue;
#define APPEND(i)                                                                            \
        if (hit.s##i) {                                                                      \
            if (c < capacity) {                                                              \
                out_idx[base_out + c] = idx[k0 + 0x##i];                                     \
                if (compact) {                                                               \
                    out_sph[base_out + c] = cx.s##i;                                         \
                    out_sph[out_stride + base_out + c] = cy.s##i;                            \
                    out_sph[2 * out_stride + base_out + c] = cz.s##i;                        \
                    out_sph[3 * out_stride + base_out + c] = r2.s##i;                        \
                }                                                                            \
            }                                                                                \
            ++c;                                                                             \
        }
        APPEND(0) APPEND(1) APPEND(2) APPEND(3) APPEND(4) APPEND(5) APPEND(6) APPEND(7)
#if V == 16
        APPEND(8) APPEND(9) APPEND(a) APPEND(b) APPEND(c) APPEND(d) APPEND(e) APPEND(f)
#endif
#undef APPEND
    }
    count[t] = c;
    if (compact && c <= capacity) {
        for (int j = c; j < (c + V - 1) / V * V; ++j) {
            out_sph[3 * out_stride + base_out + j] = (real)(-1);
            out_sph[base_out + j] = 0; out_sph[out_stride + base_out + j] = 0;
            out_sph[2 * out_stride + base_out + j] = 0;
            out_idx[base_out + j] = 0;
        }
    }
}
