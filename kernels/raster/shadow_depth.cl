/* Shadow-depth rasteriser: depth-only shadow-map faces (host: pyphongcl/passes/shadow_depth.py).
 *
 * A binning rasteriser for depth faces of W x H texels, no atomics per texel. Face f maps an
 * uploaded corner v (`tri`, scene-centred, scaled by a power of two) to clip = M_f (v, 1)
 * (faces_f, layout.h SRF_*; depth [0, 1], z >= 0 only in front of the eye). Texel coordinates
 * of a clip point, centred on the face (texel i's centre at i + 0.5 - W/2; row 0 at NDC
 * y = +1): px = x/w W/2, py = -y/w H/2, so h = (x W/2, -y H/2, w) are its 2D homogeneous texel
 * coordinates, and the edge functions, fill rule and exact negation of raster/triangle.h apply
 * (edge_coef with plain products). NDC depth is affine in (px, py):
 * z(q) = sum_k z_k E_k(q) / det (Olano & Greer 1997), written za px + (zb py + zc) with the
 * association of the edge functions. A texel keeps the least depth in [0, 1] of the fragments
 * at its centre; 1 where none. Faces are stored in SHADOW_BLOCK blocks (shadow_index below).
 *
 *   shadow_setup  per (triangle t, face f) of the work units (SHADOW_UNITS: SHADOW_CHUNK
 *                 triangles from chunk * SHADOW_CHUNK on, one face; g = unit * SHADOW_CHUNK + i):
 *                 record g (SHADOW_TRI_F/_I; x0 > x1: culled) and a count per SHADOW_TILE tile
 *                 its edges can reach (tile_count)
 *   shadow_scan   one work-item: tile_start (exclusive prefix sums, n_tiles + 1) and tile_cursor
 *   shadow_bin    per (t, f): an entry (SHADOW_ENTRY: the record's fields a tile reads) in each
 *                 such tile's list, so that the raster reads its lists in order
 *   shadow_raster per tile: its texels (SHADOW_GPU=1: a work-group of one work-item per texel;
 *                 SHADOW_GPU=0: one work-item, 16 rows of float16)
 * Output: `depth`, every face's texels one face after another (faces_i SRI_TEXEL0).
 */
#pragma OPENCL FP_CONTRACT OFF
#include "layout.h"
#include "raster/triangle.h"

/* No built-ins below but atomics and the integer conversion: PoCL 3.0 calls fma, fmin, fabs,
 * clamp, ceil, isfinite... out of line, which costs the setup most of its time. */
static inline float sh_min(const float a, const float b) { return a < b ? a : b; }
static inline float sh_max(const float a, const float b) { return a > b ? a : b; }
static inline float sh_abs(const float a) { return a < 0.0f ? -a : a; }
static inline int sh_mini(const int a, const int b) { return a < b ? a : b; }
static inline int sh_maxi(const int a, const int b) { return a > b ? a : b; }
/* floor and ceil of x in [-8, 2^23] (clamped by the caller): the conversion toward zero, fixed */
static inline int sh_floor(const float x) { const int i = (int)x; return (float)i > x ? i - 1 : i; }
static inline int sh_ceil(const float x) { const int i = (int)x; return (float)i < x ? i + 1 : i; }
static inline float sh_clamp(const float x, const float lo, const float hi)
{
    return x > lo ? (x < hi ? x : hi) : lo;   /* NaN -> lo */
}

/* centred texel coordinates (texel i's centre at i + 0.5 - W/2) of a clip point, w > 0 */
static inline float2 shadow_texel(const float4 c, const float hw, const float hh)
{
    const float iw = 1.0f / c.w;
    return (float2)(c.x * iw * hw, -c.y * iw * hh);
}

/* can the triangle with edges e cover a texel centre of the tile at texel (bx, by)? Its edge
 * functions at the tile's corner centres (a margin for rounding: only a time cost) */
static inline int shadow_tile_hit(const float *e, const int bx, const int by, const float hw,
                                  const float hh)
{
    const float xa = (float)bx + 0.5f - hw, xb = (float)(bx + SHADOW_TILE) - 0.5f - hw;
    const float ya = (float)by + 0.5f - hh, yb = (float)(by + SHADOW_TILE) - 0.5f - hh;
    for (int k = 0; k < 3; ++k) {
        const float a = e[3 * k], b = e[3 * k + 1], c = e[3 * k + 2];
        const float x = a > 0.0f ? xb : xa, y = b > 0.0f ? yb : ya;
        const float v = a * x + (b * y + c);
        if (v < -1e-5f * (sh_abs(a * x) + sh_abs(b * y) + sh_abs(c))) return 0;
    }
    return 1;
}

/* the blocked texel layout of the faces (layout.py shadow_texel_index, kernels/shadow.h) */
static inline int shadow_index(const int i, const int j, const int W)
{
    const int bw = (W + SHADOW_BLOCK - 1) / SHADOW_BLOCK;
    return ((j / SHADOW_BLOCK) * bw + i / SHADOW_BLOCK) * (SHADOW_BLOCK * SHADOW_BLOCK)
           + (j % SHADOW_BLOCK) * SHADOW_BLOCK + i % SHADOW_BLOCK;
}

/* The NDC depth plane z = za px + (zb py + zc), returned as (za, zb, zc), of a triangle with
 * clip corners c0, c1, c2, edge coefficients e and determinant det, in centred texel
 * coordinates (corners by value: nothing of them goes through memory if this is not inlined).
 * Every corner in front (w > 0, the usual case): through the corners' texel positions and NDC
 * depths, from their differences to corner 0 (a perspective map's depths lie near 1, and
 * sum_k z_k E_k / det would cancel ~|h|^2 terms down to them: errors of 1e-4 in depth at 2048
 * texels, seen as triangle-shaped self-shadowing). Else (a triangle through the eye's plane)
 * the homogeneous form. */
static inline float3 shadow_depth_plane(const float4 c0, const float4 c1, const float4 c2,
                                        const float *e, const float det, const float hw,
                                        const float hh)
{
    if (c0.w > 0.0f && c1.w > 0.0f && c2.w > 0.0f) {
        const float2 p0 = shadow_texel(c0, hw, hh), p1 = shadow_texel(c1, hw, hh);
        const float2 p2 = shadow_texel(c2, hw, hh);
        const float z0 = c0.z / c0.w, dz1 = c1.z / c1.w - z0;
        const float dz2 = c2.z / c2.w - z0;
        const float2 d1 = p1 - p0, d2 = p2 - p0;
        const float den = d1.x * d2.y - d1.y * d2.x;
        const float za = (dz1 * d2.y - dz2 * d1.y) / den;
        const float zb = (dz2 * d1.x - dz1 * d2.x) / den;
        return (float3)(za, zb, z0 - za * p0.x - zb * p0.y);
    }
    const float inv = 1.0f / sh_abs(det);
    return (float3)((c0.z * e[0] + c1.z * e[3] + c2.z * e[6]) * inv,
                    (c0.z * e[1] + c1.z * e[4] + c2.z * e[7]) * inv,
                    (c0.z * e[2] + c1.z * e[5] + c2.z * e[8]) * inv);
}

__kernel void shadow_setup(__global const float *tri, const int ntri, const int n_faces,
                           const int n_items, __global const int *units,
                           __global const float *faces_f, __global const int *faces_i,
                           __global float *rec_f, __global int *rec_i, __global int *tile_count)
{
    const int g = get_global_id(0);
    if (g >= n_items) return;
    const int u = g / SHADOW_CHUNK;
    const int f = units[SU_ROWS * u + SU_FACE];
    const int t = units[SU_ROWS * u + SU_CHUNK] * SHADOW_CHUNK + (g - u * SHADOW_CHUNK);
    __global float *rf = rec_f + STF_ROWS * g;
    __global int *ri = rec_i + STI_ROWS * g;
    ri[STI_X0] = 1;
    ri[STI_X1] = 0;
    ri[STI_FACE] = f;
    if (t >= ntri) return;   /* the last chunk's slack */
    const int W = faces_i[SRI_WIDTH * n_faces + f], H = faces_i[SRI_HEIGHT * n_faces + f];
    float m[16];
    for (int k = 0; k < 16; ++k) m[k] = faces_f[(SRF_M + k) * n_faces + f];
    float4 c[3];
    for (int k = 0; k < 3; ++k) {
        const float3 v = corner(tri, t, k);
        c[k] = (float4)(m[0] * v.x + m[1] * v.y + m[2] * v.z + m[3],
                        m[4] * v.x + m[5] * v.y + m[6] * v.z + m[7],
                        m[8] * v.x + m[9] * v.y + m[10] * v.z + m[11],
                        m[12] * v.x + m[13] * v.y + m[14] * v.z + m[15]);
    }
    /* wholly outside one plane of the clip volume (linear tests: exact for any w) */
    if ((c[0].x > c[0].w && c[1].x > c[1].w && c[2].x > c[2].w) ||
        (c[0].x < -c[0].w && c[1].x < -c[1].w && c[2].x < -c[2].w) ||
        (c[0].y > c[0].w && c[1].y > c[1].w && c[2].y > c[2].w) ||
        (c[0].y < -c[0].w && c[1].y < -c[1].w && c[2].y < -c[2].w) ||
        (c[0].z < 0.0f && c[1].z < 0.0f && c[2].z < 0.0f) ||
        (c[0].z > c[0].w && c[1].z > c[1].w && c[2].z > c[2].w))
        return;
    const float hw = 0.5f * (float)W, hh = 0.5f * (float)H;
    /* texel box of the part in front of the near plane (z >= 0, where w > 0), first: a
     * triangle between texel centres has an empty box and leaves here (most triangles of a
     * fine mesh in a coarse map) */
    float xmin = INFINITY, xmax = -INFINITY, ymin = INFINITY, ymax = -INFINITY;
    for (int k = 0; k < 3; ++k) {
        const float4 a = c[k], b = c[(k + 1) % 3];
        if (a.z >= 0.0f) {
            const float2 p = shadow_texel(a, hw, hh);
            xmin = sh_min(xmin, p.x); xmax = sh_max(xmax, p.x);
            ymin = sh_min(ymin, p.y); ymax = sh_max(ymax, p.y);
        }
        if ((a.z >= 0.0f) != (b.z >= 0.0f)) {
            const float u = a.z / (a.z - b.z);
            const float2 p = shadow_texel(a + u * (b - a), hw, hh);
            xmin = sh_min(xmin, p.x); xmax = sh_max(xmax, p.x);
            ymin = sh_min(ymin, p.y); ymax = sh_max(ymax, p.y);
        }
    }
    /* texel centres i + 0.5 in [min, max] (uncentred), with 1/64 texel to spare for the
     * rounding of the corners' coordinates (|error| < 1e-3 texel below 2^14 texels) */
    const float Wf = (float)W, Hf = (float)H, tol = 1.0f / 64.0f;
    const int x0 = sh_maxi(sh_ceil(sh_clamp(xmin + hw, -4.0f, Wf + 4.0f) - 0.5f - tol), 0);
    const int x1 = sh_mini(sh_floor(sh_clamp(xmax + hw, -4.0f, Wf + 4.0f) - 0.5f + tol), W - 1);
    const int y0 = sh_maxi(sh_ceil(sh_clamp(ymin + hh, -4.0f, Hf + 4.0f) - 0.5f - tol), 0);
    const int y1 = sh_mini(sh_floor(sh_clamp(ymax + hh, -4.0f, Hf + 4.0f) - 0.5f + tol), H - 1);
    if (x0 > x1 || y0 > y1) return;
    float3 h[3];
    for (int k = 0; k < 3; ++k)   /* centred: texel coordinates minus (W/2, H/2) */
        h[k] = (float3)(c[k].x * hw, -c[k].y * hh, c[k].w);
    const float det = dot3(h[0], edge_coef(h[1], h[2], 0));
    if (!(sh_abs(det) > 0.0f) || !is_finite_bits(det)) return;   /* edge-on to the light */
    const float sg = det > 0.0f ? 1.0f : -1.0f;
    float e[9];
    int own = 0;
    for (int k = 0; k < 3; ++k) {
        const float3 ek = sg * edge_coef(h[(k + 1) % 3], h[(k + 2) % 3], 0);
        e[3 * k] = ek.x;
        e[3 * k + 1] = ek.y;
        e[3 * k + 2] = ek.z;
        own |= (ek.x > 0.0f || (ek.x == 0.0f && ek.y > 0.0f)) << k;
    }
    const float3 z = shadow_depth_plane(c[0], c[1], c[2], e, det, hw, hh);
    if (!is_finite_bits(z.x) || !is_finite_bits(z.y) || !is_finite_bits(z.z)) return;
    for (int k = 0; k < 9; ++k) rf[STF_EDGES + k] = e[k];
    rf[STF_Z] = z.x;
    rf[STF_Z + 1] = z.y;
    rf[STF_Z + 2] = z.z;
    ri[STI_X0] = x0;
    ri[STI_Y0] = y0;
    ri[STI_X1] = x1;
    ri[STI_Y1] = y1;
    ri[STI_OWN] = own;
    const int tiles_x = faces_i[SRI_TILES_X * n_faces + f];
    const int tile0 = faces_i[SRI_TILE0 * n_faces + f];
    for (int ty = y0 / SHADOW_TILE; ty <= y1 / SHADOW_TILE; ++ty)
        for (int tx = x0 / SHADOW_TILE; tx <= x1 / SHADOW_TILE; ++tx)
            if (shadow_tile_hit(e, tx * SHADOW_TILE, ty * SHADOW_TILE, hw, hh))
                atomic_inc(&tile_count[tile0 + ty * tiles_x + tx]);
}

__kernel void shadow_scan(__global const int *tile_count, const int n_tiles,
                          __global int *tile_start, __global int *tile_cursor,
                          __global int *counters)
{
    if (get_global_id(0) != 0) return;
    int acc = 0;
    for (int i = 0; i < n_tiles; ++i) {
        tile_start[i] = acc;
        tile_cursor[i] = acc;
        acc += tile_count[i];
    }
    tile_start[n_tiles] = acc;
    counters[SC_TOTAL] = acc;
}

__kernel void shadow_bin(__global const float *tri, const int ntri, const int n_faces,
                         const int n_items, __global const int *units,
                         __global const float *faces_f, __global const int *faces_i,
                         __global float *rec_f, __global int *rec_i, __global int *tile_cursor,
                         __global float *tile_list)
{
    const int g = get_global_id(0);
    if (g >= n_items) return;
    __global const float *rf = rec_f + STF_ROWS * g;
    __global const int *ri = rec_i + STI_ROWS * g;
    const int x0 = ri[STI_X0], x1 = ri[STI_X1], y0 = ri[STI_Y0], y1 = ri[STI_Y1];
    if (x0 > x1) return;
    const int f = ri[STI_FACE];
    float e[9];
    for (int k = 0; k < 9; ++k) e[k] = rf[STF_EDGES + k];
    const int tiles_x = faces_i[SRI_TILES_X * n_faces + f];
    const int tile0 = faces_i[SRI_TILE0 * n_faces + f];
    const float hw = 0.5f * (float)faces_i[SRI_WIDTH * n_faces + f];
    const float hh = 0.5f * (float)faces_i[SRI_HEIGHT * n_faces + f];
    for (int ty = y0 / SHADOW_TILE; ty <= y1 / SHADOW_TILE; ++ty)
        for (int tx = x0 / SHADOW_TILE; tx <= x1 / SHADOW_TILE; ++tx)
            if (shadow_tile_hit(e, tx * SHADOW_TILE, ty * SHADOW_TILE, hw, hh)) {
                __global float *o = tile_list
                                    + SE_ROWS * atomic_inc(&tile_cursor[tile0 + ty * tiles_x + tx]);
                for (int k = 0; k < 9; ++k) o[SE_EDGES + k] = e[k];
                for (int k = 0; k < 3; ++k) o[SE_Z + k] = rf[STF_Z + k];
                o[SE_Y0] = as_float(y0);
                o[SE_Y1] = as_float(y1);
                o[SE_OWN] = as_float(ri[STI_OWN]);
                o[SE_UNUSED] = 0.0f;
            }
}

#if SHADOW_GPU
/* one texel (x, y) = (bx, by) + (lid % SHADOW_TILE, lid / SHADOW_TILE) of the tile at (bx, by):
 * the least depth of the list entries [i0, i1) at its centre */
static inline void raster_tile_texel(__global const float *tile_list, const int i0,
                                     const int i1, const int bx, const int by, const int lid,
                                     const int W, const int H, __global float *out)
{
    const int x = bx + lid % SHADOW_TILE, y = by + lid / SHADOW_TILE;
    const float px = (float)x + 0.5f - 0.5f * (float)W, py = (float)y + 0.5f - 0.5f * (float)H;
    float best = 1.0f;
    for (int i = i0; i < i1; ++i) {
        __global const float *rf = tile_list + SE_ROWS * i;
        if (y < as_int(rf[SE_Y0]) || y > as_int(rf[SE_Y1])) continue;
        const int own = as_int(rf[SE_OWN]);
        const float E0 = rf[SE_EDGES + 0] * px + (rf[SE_EDGES + 1] * py + rf[SE_EDGES + 2]);
        const float E1 = rf[SE_EDGES + 3] * px + (rf[SE_EDGES + 4] * py + rf[SE_EDGES + 5]);
        const float E2 = rf[SE_EDGES + 6] * px + (rf[SE_EDGES + 7] * py + rf[SE_EDGES + 8]);
        const int in = (E0 > 0.0f || (E0 == 0.0f && (own & 1))) &&
                       (E1 > 0.0f || (E1 == 0.0f && (own & 2))) &&
                       (E2 > 0.0f || (E2 == 0.0f && (own & 4)));
        const float z = rf[SE_Z] * px + (rf[SE_Z + 1] * py + rf[SE_Z + 2]);
        if (in && z >= 0.0f && z <= 1.0f && z < best) best = z;
    }
    if (x < W && y < H) out[shadow_index(x, y, W)] = best;
}
#else
/* the whole tile at (bx, by), one work-item: 16 rows of float16 accumulators over the list
 * entries [i0, i1), then blocked stores */
static inline void raster_tile_rows(__global const float *tile_list, const int i0,
                                    const int i1, const int bx, const int by, const int W,
                                    const int H, __global float *out)
{
    float16 acc[SHADOW_TILE];
    for (int r = 0; r < SHADOW_TILE; ++r) acc[r] = (float16)(1.0f);
    /* centred texel coordinates (exact: integers + 0.5 below 2^23) */
    const float16 px = (float16)(0.5f, 1.5f, 2.5f, 3.5f, 4.5f, 5.5f, 6.5f, 7.5f, 8.5f, 9.5f,
                                 10.5f, 11.5f, 12.5f, 13.5f, 14.5f, 15.5f)
                       + ((float)bx - 0.5f * (float)W);
    const float cy = 0.5f * (float)H;
    const float y_lo = (float)by + 0.5f - cy;   /* the tile's first row of centres */
    for (int i = i0; i < i1; ++i) {
        __global const float *rf = tile_list + SE_ROWS * i;
        const int ya = sh_maxi(as_int(rf[SE_Y0]), by);
        const int yb = sh_mini(as_int(rf[SE_Y1]), by + SHADOW_TILE - 1);
        const int own = as_int(rf[SE_OWN]);
        const int16 o0 = (int16)(own & 1), o1 = (int16)((own >> 1) & 1);
        const int16 o2 = (int16)((own >> 2) & 1);
        const float16 a0 = rf[SE_EDGES + 0] * px, a1 = rf[SE_EDGES + 3] * px;
        const float16 a2 = rf[SE_EDGES + 6] * px, az = rf[SE_Z] * px;
        /* a triangle over the whole tile (its edge functions positive at the tile's four
         * corner centres, with a margin for rounding): the depth plane alone */
        int full = 1;
        for (int k = 0; k < 3; ++k) {
            const float a = rf[SE_EDGES + 3 * k], b = rf[SE_EDGES + 3 * k + 1];
            const float c = rf[SE_EDGES + 3 * k + 2];
            const float x = a > 0.0f ? px.s0 : px.sf, yy = b > 0.0f ? y_lo : y_lo + 15.0f;
            const float v = a * x + (b * yy + c);
            full &= v > 1e-5f * (sh_abs(a * x) + sh_abs(b * yy) + sh_abs(c));
        }
        if (full) {
            for (int r = 0; r < SHADOW_TILE; ++r) {
                const float16 z = az + (rf[SE_Z + 1] * (y_lo + (float)r) + rf[SE_Z + 2]);
                const float16 cur = acc[r];
                acc[r] = ((z >= 0.0f) & (z <= 1.0f) & (z < cur)) ? z : cur;
            }
            continue;
        }
        for (int y = ya; y <= yb; ++y) {
            const float py = (float)y + 0.5f - cy;
            const float16 E0 = a0 + (rf[SE_EDGES + 1] * py + rf[SE_EDGES + 2]);
            const float16 E1 = a1 + (rf[SE_EDGES + 4] * py + rf[SE_EDGES + 5]);
            const float16 E2 = a2 + (rf[SE_EDGES + 7] * py + rf[SE_EDGES + 8]);
            const float16 z = az + (rf[SE_Z + 1] * py + rf[SE_Z + 2]);
            const float16 cur = acc[y - by];
            /* on the bit patterns (E is never -0 for a triangle with det != 0): E > 0 is
             * as_int(E) > 0, E >= 0 is as_int(E) + 1 > 0; 0 <= z < cur likewise; all at once
             * as the least of the five (an overflow of cur - z only where z < 0, whose own
             * term is negative) */
            const int16 d0 = as_int16(E0) + o0, d1 = as_int16(E1) + o1, d2 = as_int16(E2) + o2;
            const int16 dz = as_int16(z) + 1, dc = as_int16(cur) - as_int16(z);
            int16 m = d0 < d1 ? d0 : d1;
            m = m < d2 ? m : d2;
            m = m < dz ? m : dz;
            m = m < dc ? m : dc;
            acc[y - by] = m > 0 ? z : cur;
        }
    }
    /* blocked stores (SHADOW_BLOCK 4: a row of 16 texels is 4 aligned float4 in 4 blocks) */
    const int full = SHADOW_BLOCK == 4 && bx + SHADOW_TILE <= W;
    for (int r = 0; r < SHADOW_TILE && by + r < H; ++r) {
        const int y = by + r;
        __global float *row = out + shadow_index(bx, y, W);
        if (full) {
            const int step = SHADOW_BLOCK * SHADOW_BLOCK;
            *((__global float4 *)(row)) = acc[r].s0123;
            *((__global float4 *)(row + step)) = acc[r].s4567;
            *((__global float4 *)(row + 2 * step)) = acc[r].s89ab;
            *((__global float4 *)(row + 3 * step)) = acc[r].scdef;
        } else {
            float16 v = acc[r];
            const float *pv = (const float *)&v;
            for (int c = 0; c < SHADOW_TILE && bx + c < W; ++c)
                out[shadow_index(bx + c, y, W)] = pv[c];
        }
    }
}
#endif

__kernel void shadow_raster(const int n_faces, __global const int *faces_i,
                            __global const int *tile_start, __global const float *tile_list,
                            const int n_tiles, __global float *depth)
{
#if SHADOW_GPU
    const int tile = get_group_id(0), lid = get_local_id(0);
#else
    const int tile = get_global_id(0);
#endif
    if (tile >= n_tiles) return;
    int f = 0;
    while (f + 1 < n_faces && faces_i[SRI_TILE0 * n_faces + f + 1] <= tile) ++f;
    const int W = faces_i[SRI_WIDTH * n_faces + f], H = faces_i[SRI_HEIGHT * n_faces + f];
    const int tiles_x = faces_i[SRI_TILES_X * n_faces + f];
    const int lt = tile - faces_i[SRI_TILE0 * n_faces + f];
    const int ty = lt / tiles_x, tx = lt - ty * tiles_x;
    const int bx = tx * SHADOW_TILE, by = ty * SHADOW_TILE;
    __global float *out = depth + faces_i[SRI_TEXEL0 * n_faces + f];
    const int i0 = tile_start[tile], i1 = tile_start[tile + 1];
#if SHADOW_GPU
    raster_tile_texel(tile_list, i0, i1, bx, by, lid, W, H, out);
#else
    raster_tile_rows(tile_list, i0, i1, bx, by, W, H, out);
#endif
}
