/* Visibility rasteriser: a triangle soup -> per-pixel (depth, triangle id) keys -> G-buffer.
 *
 * Host: pyphongcl/passes/raster.py (rasterize, rasterize_arrays). Per frame:
 *   raster_setup    one work-item per triangle: camera transform, near-plane cull, edge functions,
 *                   depth plane, pixel bounding box. Triangles whose box holds <= SMALL_AREA
 *                   pixels are rasterised here, by their own work-item; the others are appended
 *                   to a list of big triangles (record below).
 *   raster_big      `slots` work-items per big triangle, each taking every slots-th TILE x TILE
 *                   tile of the triangle's box: a full-screen triangle does not serialise.
 *   raster_resolve_planar  RESOLVE_BLOCK pixels per work-item, in 8-lane vectors on AVX CPUs:
 *                   key -> triangle -> ray/triangle barycentrics -> the planar G-buffer the
 *                   shading kernels read (position, normal, material ids); the keys stay on
 *                   the device (depth, triangle id). Straight-line per lane; the rare cases
 *                   are left as codes in the ids for:
 *   raster_resolve_counts  one work-item per row: those codes resolved, the check counters,
 *                   the slack after the planes.
 *   raster_resolve_textured  a textured scene's per-pixel diffuse planes, after those two:
 *                   each material's kd times its base-colour texture's bilinear sample at the
 *                   interpolated texture coordinates (kernels/texture.h), kd alone where
 *                   untextured. Only scenes with a texture run it.
 *   raster_resolve  the same per pixel, interleaved host arrays (rasterize_arrays, to_host).
 *
 * Inputs: `tri`, camera-relative world corners (the host subtracts the camera position in
 * float64, divides by a power of two CAM_SCALE that brings the largest to [0.5, 1), exactly,
 * then rounds: no product in the setup over- or underflows, whatever the scene's units); `nrm`,
 * 9 floats of corner normals per triangle; `material`, one id per triangle; `cam`, the camera
 * block (layout.h CAM_*, pyphongcl/layout.py RASTER_CAMERA). Outputs: the keys, then the
 * G-buffer planes or arrays of the resolve kernels.
 *
 * h = M v are 2D homogeneous pixel coordinates: h = (px z, py z, z) for a point seen at
 * continuous pixel coordinates (px, py) (pixel centres at i + 0.5, py downwards, the convention
 * of pyphongcl.scene.Camera.ray_directions) and view depth z (along forward). Coverage and the
 * fill rule: raster/triangle.h (edge functions, exact negation on shared edges). Corners behind
 * the eye (w < 0) are handled exactly. The near plane enters twice: a triangle with every corner
 * at z < near is culled, and a fragment is kept only if its depth is >= near. Only the bounding
 * box uses a clipped polygon (the triangle clipped to z >= near, up to four corners).
 *
 * Depth: z = hp / (n . d(q)), the plane n . v = hp (camera-relative world) met by the pixel ray
 * d(q) = DX px + DY py + D0 (forward component 1, so the ray parameter is the view depth). Keys
 * are (as_uint(z) << 32) | triangle id, minimised atomically: positive floats order as their
 * bit patterns, so the nearest fragment wins and ties go to the lower triangle id.
 *   KEY64=1: 64-bit keys (cl_khr_int64_base_atomics + cl_khr_int64_extended_atomics).
 *   KEY64=0: fallback with 32-bit atomics, two passes over the triangles: PASS=1 atomic_min of
 *            the depth bits (keys[0 .. npix)), PASS=2 atomic_min of the id among fragments whose
 *            depth equals the minimum (keys[npix .. 2 npix)). Same winner as KEY64=1; relies on
 *            both passes computing bit-identical depths (same source, FP_CONTRACT OFF).
 *   COUNT_COVERAGE: also count every fragment that passes coverage and the near test (overdraw;
 *            the tests use it to check the fill rule).
 *
 * Big-triangle record b (layout.h BTF_*, BTI_*): rec_f[BTF_ROWS b ..]: 9 edge coefficients
 * (a, b, c per edge), pa, pb, pc, hp; rec_i[BTI_ROWS b ..]: x0, y0, x1, y1 (inclusive pixel
 * box), triangle id, edge ownership bits.
 * counters: [0] big triangles, [1] most tiles of one big triangle (atomic_max).
 */
/* for the whole file, headers included: the fill rule needs it (raster/triangle.h), and the
 * resolve and texture.h's sampling then round as written, on every device */
#pragma OPENCL FP_CONTRACT OFF
#include "layout.h"
#include "texture.h"
#include "raster/triangle.h"
#if KEY64
#pragma OPENCL EXTENSION cl_khr_int64_base_atomics : enable
#pragma OPENCL EXTENSION cl_khr_int64_extended_atomics : enable
typedef ulong key_t;
#else
typedef uint key_t;
#endif

#ifndef TILE
#define TILE 8
#endif
#ifndef SMALL_AREA
#define SMALL_AREA 256
#endif

/* __constant float cam[]: the camera, from the host (float64 -> float32): layout.h CAM_*
 * (pyphongcl/layout.py RASTER_CAMERA) */

static float3 to_pixel(__constant const float *cam, float3 v)
{
    /* explicit fma: every work-item that holds this corner computes the same bits */
    return (float3)(
        TRI_FMA(cam[CAM_M + 0], v.x, TRI_FMA(cam[CAM_M + 1], v.y, cam[CAM_M + 2] * v.z)),
        TRI_FMA(cam[CAM_M + 3], v.x, TRI_FMA(cam[CAM_M + 4], v.y, cam[CAM_M + 5] * v.z)),
        TRI_FMA(cam[CAM_M + 6], v.x, TRI_FMA(cam[CAM_M + 7], v.y, cam[CAM_M + 8] * v.z)));
}

static float3 cam_vec(__constant const float *cam, int at)
{
    return (float3)(cam[at], cam[at + 1], cam[at + 2]);
}

/* *key = min(*key, v), atomically. On an AVX CPU (PoCL) clang's __atomic builtins, inlined
 * (PoCL calls its atomic_min / atom_min out of line), after a relaxed atomic load: a fragment
 * that loses the depth test (most of the overdraw) then costs a load, no locked instruction.
 * The load is an atomic, so it races with nothing (C11 / OpenCL 2.0 memory model).
 * Elsewhere the OpenCL atomics (Oclgrind checks them for races). */
#if defined(__AVX__)
#define KEY_MIN32(key, v) \
    do { if ((v) < __atomic_load_n(key, __ATOMIC_RELAXED)) \
             __atomic_fetch_min(key, v, __ATOMIC_RELAXED); } while (0)
#else
#define KEY_MIN32(key, v) atomic_min(key, v)
#endif

#if KEY64
/* 64-bit keys. A driver that has the 64-bit atomics declares cl_khr_int64_extended_atomics
 * (PoCL, NVIDIA's, ROCm's): atom_min. clang-19's NVPTX target (bench/registers.py's stand-in
 * for NVIDIA's compiler) declares neither extension, so its OpenCL header has no 64-bit
 * atom_min (only the int and uint overloads: "ambiguous"), and libclc's nvptx bitcode defines
 * none; Clang's builtin lowers there to atom.global.min.u64. */
static void key_min(__global ulong *key, const ulong v)
{
#if defined(__AVX__)
    if (v < __atomic_load_n(key, __ATOMIC_RELAXED)) __atomic_fetch_min(key, v, __ATOMIC_RELAXED);
#elif defined(cl_khr_int64_extended_atomics)
    atom_min(key, v);
#else
    __atomic_fetch_min(key, v, __ATOMIC_RELAXED);
#endif
}
#endif

/* one fragment: depth test into the key buffer */
static void emit(__global key_t *keys, __global uint *coverage, int p, float z, uint tid,
                 int npix)
{
#if COUNT_COVERAGE && (KEY64 || PASS == 1)
    atomic_inc(&coverage[p]);
#endif
    const uint zb = as_uint(z);
    /* Atomics only: no plain load of a key races with another work-item's atomic (a depth
     * pre-test that read the high word first would be a data race under the OpenCL memory
     * model; Oclgrind reports it). */
#if KEY64
    key_min(&keys[p], ((ulong)zb << 32) | (ulong)tid);
#elif PASS == 1
    /* `^ ((uint)npix >> 31)` is an XOR with 0 (npix < 2^31) that the compiler cannot prove
     * zero: Mesa rusticl (llvmpipe; Mesa 22.3.6, Debian 12) silently drops atomic_min(&keys[p], zb)
     * when zb is computed from the depth, and the G-buffer comes out empty; with the XOR it is
     * kept. pyphongcl/passes/raster.py checks the atomic path once per context. */
    KEY_MIN32(&keys[p], zb ^ ((uint)npix >> 31));
#else
    /* keys[0 .. npix) are final (PASS=1 ran before): a plain read races with nothing */
    if (zb == keys[p]) KEY_MIN32(&keys[npix + p], tid);
#endif
}

/* every pixel centre of the box [x0, x1] x [y0, y1] (inclusive) against one triangle.
 * e: a, b, c per edge (normalised: interior positive); own: bit k = edge k owns E == 0.
 * Each E is evaluated as a*px + (b*py + c) with FP_CONTRACT OFF: with (a, b, c) exactly negated
 * the result is exactly negated, which the fill rule relies on. Do not re-associate. */
static void raster_box(const float *e, int own, float pa, float pb, float pc, float hp,
                       float near, int x0, int y0, int x1, int y1, int width, uint tid,
                       __global key_t *keys, __global uint *coverage, int npix)
{
    const int o0 = own & 1, o1 = (own >> 1) & 1, o2 = (own >> 2) & 1;
    for (int y = y0; y <= y1; ++y) {
        const float py = (float)y + 0.5f;   /* exact below 2^23 */
        const float r0 = e[1] * py + e[2], r1 = e[4] * py + e[5], r2 = e[7] * py + e[8];
        const float rd = pb * py + pc;
        for (int x = x0; x <= x1; ++x) {
            const float px = (float)x + 0.5f;
            const float E0 = e[0] * px + r0, E1 = e[3] * px + r1, E2 = e[6] * px + r2;
            const int in = (E0 > 0.0f || (E0 == 0.0f && o0)) &&
                           (E1 > 0.0f || (E1 == 0.0f && o1)) &&
                           (E2 > 0.0f || (E2 == 0.0f && o2));
            if (!in) continue;
            /* den <= 0: the ray meets the plane behind the eye or not at all (only possible
             * within rounding of an edge-on plane); z = +inf: grazing, dropped */
            const float den = pa * px + rd;
            const float z = hp / den;
            if (!(den > 0.0f) || !(z >= near) || !(z < INFINITY)) continue;
            emit(keys, coverage, y * width + x, z, tid, npix);
        }
    }
}

#if defined(__AVX__)
/* raster_box on an AVX CPU: each row's pixel centres 8 at a time in float8, with raster_box's
 * operations in its order (FP_CONTRACT OFF: every E, den and z has raster_box's bits, so the
 * fill rule and the depths are unchanged), then the fragments that pass, one by one. */
static void raster_box8(const float *e, int own, float pa, float pb, float pc, float hp,
                        float near, int x0, int y0, int x1, int y1, int width, uint tid,
                        __global key_t *keys, __global uint *coverage, int npix)
{
    const int8 o0 = (int8)(-(own & 1)), o1 = (int8)(-((own >> 1) & 1));
    const int8 o2 = (int8)(-((own >> 2) & 1));
    for (int cx = x0; cx <= x1; cx += 8) {
        const int8 x = (int8)(cx) + (int8)(0, 1, 2, 3, 4, 5, 6, 7);
        const float8 px = convert_float8(x) + 0.5f;   /* exact below 2^23 */
        const int8 cols = x <= (int8)(x1);
        const float8 a0 = e[0] * px, a1 = e[3] * px, a2 = e[6] * px, ad = pa * px;
        for (int y = y0; y <= y1; ++y) {
            const float py = (float)y + 0.5f;
            const float r0 = e[1] * py + e[2], r1 = e[4] * py + e[5], r2 = e[7] * py + e[8];
            const float rd = pb * py + pc;
            const float8 E0 = a0 + r0, E1 = a1 + r1, E2 = a2 + r2;
            const int8 in = ((E0 > 0.0f) | ((E0 == 0.0f) & o0))
                            & ((E1 > 0.0f) | ((E1 == 0.0f) & o1))
                            & ((E2 > 0.0f) | ((E2 == 0.0f) & o2)) & cols;
            const float8 den = ad + rd;
            const float8 z = hp / den;
            const int8 ok = in & (den > 0.0f) & (z >= near) & (z < INFINITY);
            if (!((ok.s0 | ok.s1 | ok.s2 | ok.s3 | ok.s4 | ok.s5 | ok.s6 | ok.s7) != 0))
                continue;
            float zs[8];
            int oks[8];
            vstore8(z, 0, zs);
            vstore8(ok, 0, oks);
            for (int i = 0; i < 8; ++i)
                if (oks[i]) emit(keys, coverage, y * width + cx + i, zs[i], tid, npix);
        }
    }
}
#define RASTER_BOX raster_box8
#else
#define RASTER_BOX raster_box
#endif

__kernel void raster_setup(__global const float *tri, const int ntri,
                           __constant const float *cam, const int width, const int height,
                           __global key_t *keys, __global uint *coverage,
                           __global float *rec_f, __global int *rec_i,
                           __global int *counters)
{
    const int t = get_global_id(0);
    if (t >= ntri) return;
    const float near = cam[CAM_NEAR];
    const float3 v0 = corner(tri, t, 0), v1 = corner(tri, t, 1), v2 = corner(tri, t, 2);
    const float3 h[3] = {to_pixel(cam, v0), to_pixel(cam, v1), to_pixel(cam, v2)};
    const int front0 = h[0].z >= near, front1 = h[1].z >= near, front2 = h[2].z >= near;
    if (!(front0 | front1 | front2)) return;                 /* wholly before the near plane */

    /* depth plane n . v = hp in camera-relative world coordinates, oriented so that hp > 0
     * (the eye is at the origin). hp = 0: the plane holds the eye, the triangle is edge-on. */
    float3 n = cross3(v1 - v0, v2 - v0);
    float hp = dot3(n, v0);
    if (!(TRI_FABS(hp) > 0.0f) || !is_finite_bits(hp)) return;
    const float s = hp > 0.0f ? 1.0f : -1.0f;
    n *= s;
    hp *= s;
    /* n . d(q) = pa px + pb py + pc: each term is |n| times an O(1) ray component, so the
     * rounding is relative to |n|; the result is small only for grazing rays */
    const float pa = dot3(n, cam_vec(cam, CAM_DX)), pb = dot3(n, cam_vec(cam, CAM_DY));
    const float pc = dot3(n, cam_vec(cam, CAM_D0));

    /* edge functions, normalised so the interior is positive: sign(D) with
     * D = det(h0, h1, h2) = det(M) det(v0, v1, v2) = det(M) n_orig . v0, whose sign s * sign(det M)
     * is taken from the accurate world-space plane, not from the rounded h */
    const float sg = s * cam[CAM_SIGN];
    float e[9];
    int own = 0;
    for (int k = 0; k < 3; ++k) {
        const float3 c = sg * edge_coef(h[(k + 1) % 3], h[(k + 2) % 3], 1);
        e[3 * k] = c.x;
        e[3 * k + 1] = c.y;
        e[3 * k + 2] = c.z;
        own |= (c.x > 0.0f || (c.x == 0.0f && c.y > 0.0f)) << k;
    }

    /* bounding box of the part at z >= near: corners in front, plus the points where edges
     * cross the near plane. Coordinates are clamped before the int conversion. */
    float xmin = INFINITY, xmax = -INFINITY, ymin = INFINITY, ymax = -INFINITY;
    const int front[3] = {front0, front1, front2};
    for (int k = 0; k < 3; ++k) {
        const float3 a = h[k], b = h[(k + 1) % 3];
        if (front[k]) {
            const float px = a.x / a.z, py = a.y / a.z;
            xmin = TRI_FMIN(xmin, px); xmax = TRI_FMAX(xmax, px);
            ymin = TRI_FMIN(ymin, py); ymax = TRI_FMAX(ymax, py);
        }
        if (front[k] != front[(k + 1) % 3]) {
            const float u = (near - a.z) / (b.z - a.z);
            const float3 c = a + u * (b - a);
            const float px = c.x / near, py = c.y / near;
            xmin = TRI_FMIN(xmin, px); xmax = TRI_FMAX(xmax, px);
            ymin = TRI_FMIN(ymin, py); ymax = TRI_FMAX(ymax, py);
        }
    }
    /* pixel centres i + 0.5 in [min, max], padded by one pixel: the box only bounds the loop,
     * the edge functions decide, so rounding in it costs time, never coverage */
    const float W = (float)width, H = (float)height;
    /* clamp(x, lo, hi) is fmin(fmax(x, lo), hi) (OpenCL C 6.15.4) */
    const int bx0 = (int)TRI_CEIL(TRI_FMIN(TRI_FMAX(xmin, -4.0f), W + 4.0f) - 0.5f) - 1;
    const int bx1 = (int)TRI_FLOOR(TRI_FMIN(TRI_FMAX(xmax, -4.0f), W + 4.0f) - 0.5f) + 1;
    const int by0 = (int)TRI_CEIL(TRI_FMIN(TRI_FMAX(ymin, -4.0f), H + 4.0f) - 0.5f) - 1;
    const int by1 = (int)TRI_FLOOR(TRI_FMIN(TRI_FMAX(ymax, -4.0f), H + 4.0f) - 0.5f) + 1;
    const int x0 = bx0 > 0 ? bx0 : 0, x1 = bx1 < width - 1 ? bx1 : width - 1;
    const int y0 = by0 > 0 ? by0 : 0, y1 = by1 < height - 1 ? by1 : height - 1;
    if (x0 > x1 || y0 > y1) return;

    const int npix = width * height;
    if ((x1 - x0 + 1) * (y1 - y0 + 1) <= SMALL_AREA) {
        RASTER_BOX(e, own, pa, pb, pc, hp, near, x0, y0, x1, y1, width, (uint)t, keys,
                   coverage, npix);
        return;
    }
    const int b = atomic_inc(&counters[RC_BIG]);
    const int tiles = ((x1 - x0) / TILE + 1) * ((y1 - y0) / TILE + 1);
    atomic_max(&counters[RC_MAX_TILES], tiles);
    __global float *rf = rec_f + BTF_ROWS * b;
    __global int *ri = rec_i + BTI_ROWS * b;
    for (int k = 0; k < 9; ++k) rf[BTF_EDGES + k] = e[k];
    rf[BTF_PA] = pa;
    rf[BTF_PB] = pb;
    rf[BTF_PC] = pc;
    rf[BTF_HP] = hp;
    ri[BTI_X0] = x0;
    ri[BTI_Y0] = y0;
    ri[BTI_X1] = x1;
    ri[BTI_Y1] = y1;
    ri[BTI_TRI] = t;
    ri[BTI_OWN] = own;
}


__kernel void raster_big(__global const float *rec_f, __global const int *rec_i,
                         __global const int *counters, const int slots,
                         __constant const float *cam, const int width, const int height,
                         __global key_t *keys, __global uint *coverage)
{
    const int g = get_global_id(0);
    const int b = g / slots, slot = g - b * slots;
    if (b >= counters[RC_BIG]) return;
    float e[9];
    __global const float *rf = rec_f + BTF_ROWS * b;
    __global const int *ri = rec_i + BTI_ROWS * b;
    for (int k = 0; k < 9; ++k) e[k] = rf[BTF_EDGES + k];
    const float pa = rf[BTF_PA], pb = rf[BTF_PB], pc = rf[BTF_PC];
    const float hp = rf[BTF_HP];
    const int x0 = ri[BTI_X0], y0 = ri[BTI_Y0];
    const int x1 = ri[BTI_X1], y1 = ri[BTI_Y1];
    const uint tid = (uint)ri[BTI_TRI];
    const int own = ri[BTI_OWN];
    const int tiles_x = (x1 - x0) / TILE + 1, tiles = tiles_x * ((y1 - y0) / TILE + 1);
    const float near = cam[CAM_NEAR];
    for (int tile = slot; tile < tiles; tile += slots) {
        const int ty = tile / tiles_x, tx = tile - ty * tiles_x;
        const int bx = x0 + tx * TILE, by = y0 + ty * TILE;
        RASTER_BOX(e, own, pa, pb, pc, hp, near, bx, by, min(bx + TILE - 1, x1),
                   min(by + TILE - 1, y1), width, tid, keys, coverage, width * height);
    }
}

/* per pixel: the winning triangle's attributes. Barycentrics by Moller & Trumbore (1997) in
 * camera-relative float32 (the eye is the origin, so T = -v0 carries no cancellation); the
 * position is the pixel ray at the depth that won the depth test, z d(q). Pixel p is at column
 * x, row y. Returns 0 on background; else 1, the triangle id in *t, the view depth (world units)
 * in *zw, the camera-relative position, the interpolated (un-normalised) normal and the
 * barycentric weights of the three corners. Straight-line code: on background it computes the
 * same for triangle 0 and the caller discards it, so that PoCL vectorises the per-pixel
 * kernels across work-items (a branch on the key kept them scalar). */
static int resolve_pixel(__global const key_t *keys, __global const float *tri,
                         __global const float *nrm, __constant const float *cam,
                         const int npix, const int p, const int x, const int y, uint *t_out,
                         float *zw_out, float *pos, float *n, float *bary)
{
#if KEY64
    const ulong key = keys[p];
    const int hit = key != (ulong)(-1);
    const uint t = hit ? (uint)key : 0u;
    const float z = as_float((uint)(key >> 32));
#else
    const uint tk = keys[npix + p];
    const int hit = tk != (uint)(-1);
    const uint t = hit ? tk : 0u;
    const float z = as_float(keys[p]);
#endif
    /* scalar arithmetic, no loops (no float3, no small arrays): LLVM's loop vectoriser, which
     * PoCL applies across work-items, gives up on a loop holding vector-typed values, and
     * vectorises a 3-iteration inner loop instead of the work-item loop */
    const float px = (float)x + 0.5f, py = (float)y + 0.5f;
    const float d0 = cam[CAM_DX] * px + cam[CAM_DY] * py + cam[CAM_D0];
    const float d1 = cam[CAM_DX + 1] * px + cam[CAM_DY + 1] * py + cam[CAM_D0 + 1];
    const float d2 = cam[CAM_DX + 2] * px + cam[CAM_DY + 2] * py + cam[CAM_D0 + 2];
    __global const float *c = tri + 9 * t;
    const float v00 = c[0], v01 = c[1], v02 = c[2];
    const float e10 = c[3] - v00, e11 = c[4] - v01, e12 = c[5] - v02;
    const float e20 = c[6] - v00, e21 = c[7] - v01, e22 = c[8] - v02;
    /* pv = d x e2, det = e1 . pv, tv = -v0, qv = tv x e1 (raster/triangle.h cross3, dot3) */
    const float pv0 = d1 * e22 - d2 * e21, pv1 = d2 * e20 - d0 * e22;
    const float pv2 = d0 * e21 - d1 * e20;
    const float det = e10 * pv0 + e11 * pv1 + e12 * pv2;
    const float tv0 = -v00, tv1 = -v01, tv2 = -v02;
    const float qv0 = tv1 * e12 - tv2 * e11, qv1 = tv2 * e10 - tv0 * e12;
    const float qv2 = tv0 * e11 - tv1 * e10;
    float u = (tv0 * pv0 + tv1 * pv1 + tv2 * pv2) / det;
    float v = (d0 * qv0 + d1 * qv1 + d2 * qv2) / det;
    float w = 1.0f - u - v;
    /* a covered pixel within rounding of an edge may give a barycentric of -1e-7: clamp to the
     * triangle; det = 0 (edge-on, covered only through rounding): the centroid */
    const int degenerate = !(is_finite_bits(u) & is_finite_bits(v));
    u = degenerate ? 1.0f / 3.0f : u;
    v = degenerate ? 1.0f / 3.0f : v;
    w = degenerate ? 1.0f / 3.0f : w;
    u = u < 0.0f ? 0.0f : u;
    v = v < 0.0f ? 0.0f : v;
    w = w < 0.0f ? 0.0f : w;
    const float sum = u + v + w;
    u /= sum; v /= sum; w /= sum;
    const float zw = z * cam[CAM_SCALE];   /* exact: a power of two */
    /* camera-relative: a float32 world position far from the origin would lose what the
     * camera-relative frame keeps */
    pos[0] = zw * d0;
    pos[1] = zw * d1;
    pos[2] = zw * d2;
    __global const float *m = nrm + 9 * t;
    n[0] = w * m[0] + u * m[3] + v * m[6];
    n[1] = w * m[1] + u * m[4] + v * m[7];
    n[2] = w * m[2] + u * m[5] + v * m[8];
    bary[0] = w;   /* the weights of corners 0, 1, 2 */
    bary[1] = u;
    bary[2] = v;
    *t_out = t;
    *zw_out = zw;
    return hit;
}

/* interleaved host arrays (rasterize_arrays, DeviceGBuffer.to_host): (npix, 3) position
 * (camera-relative; the host adds the camera position in float64) and normal, depth, ids */
__kernel void raster_resolve(__global const key_t *keys, __global const float *tri,
                             __global const float *nrm, __global const int *material,
                             __constant const float *cam, const int width, const int npix,
                             __global float *position, __global float *normal,
                             __global float *depth, __global int *tri_id,
                             __global int *material_id)
{
    const int p = get_global_id(0);
    if (p >= npix) return;
    uint t;
    float zw, wp[3], n[3], bary[3];
    const int y = p / width;
    if (!resolve_pixel(keys, tri, nrm, cam, npix, p, p - y * width, y, &t, &zw, wp, n, bary)) {
        for (int c = 0; c < 3; ++c) position[3 * p + c] = normal[3 * p + c] = 0.0f;
        depth[p] = INFINITY;
        tri_id[p] = -1;
        material_id[p] = -1;
        return;
    }
    for (int c = 0; c < 3; ++c) {
        position[3 * p + c] = wp[c];
        normal[3 * p + c] = n[c];
    }
    depth[p] = zw;
    tri_id[p] = (int)t;
    material_id[p] = material[t];
}

/* The planar resolve works on RESOLVE_BLOCK pixels per work-item, RESOLVE_LANES at a time in
 * vectors: on an AVX CPU (PoCL) 8 lanes, so that the per-pixel arithmetic runs in 256-bit
 * registers (PoCL's own vectorisation across work-items gives up on this code: by then the
 * SLP pass has paired its scalar operations into 2-wide vectors); elsewhere (GPUs, Oclgrind,
 * rusticl) scalars. Each lane does resolve_pixel's operations in the same order (FP_CONTRACT
 * OFF), so its bits are those of resolve_pixel (tests/test_raster.py compares them). */
#ifndef RESOLVE_BLOCK
#define RESOLVE_BLOCK 16   /* spec.py RASTER_RESOLVE_BLOCK */
#endif
#if defined(__AVX__)
#define RESOLVE_LANES 8
typedef float8 fv;
typedef int8 iv;
typedef uint8 uv;
#if KEY64
typedef ulong8 key_t_v;
#endif
#define convert_fv convert_float8
#define AS_FV(x) as_float8(x)
#define AS_UV(x) as_uint8(x)
#define LOAD_U(p) vload8(0, p)
/* Streaming stores (MOVNTPS: past the caches, no read of the line first): a one-triangle
 * 1920x1080 resolve wrote its 55 MiB in 2.6-2.9 ms with ordinary stores, 1.0-1.6 ms so, and
 * the shading that reads the planes next was not slowed at any size tried (Zen 5). They are
 * weakly ordered: raster_resolve_planar's last work-item of each work-group fences them. */
#define STORE_F(v, p) __builtin_nontemporal_store((v), (__global float8 *)(p))
#define STORE_I(v, p) __builtin_nontemporal_store((v), (__global int8 *)(p))
#define STREAM_FENCE() __builtin_ia32_sfence()
#define LANE_INDEX ((iv)(0, 1, 2, 3, 4, 5, 6, 7))
/* a[i] per lane; uniform (a constant at each call): every lane's i is i.s0, one load */
static inline fv gather_f(__global const float *a, const uv i, const int uniform)
{
    return uniform ? (fv)(a[i.s0])
                   : (fv)(a[i.s0], a[i.s1], a[i.s2], a[i.s3], a[i.s4], a[i.s5], a[i.s6], a[i.s7]);
}
static inline iv gather_i(__global const int *a, const uv i, const int uniform)
{
    return uniform ? (iv)(a[i.s0])
                   : (iv)(a[i.s0], a[i.s1], a[i.s2], a[i.s3], a[i.s4], a[i.s5], a[i.s6], a[i.s7]);
}
#define LANES_ANY(m) (((m).s0 | (m).s1 | (m).s2 | (m).s3 | (m).s4 | (m).s5 | (m).s6 | (m).s7) != 0)
#define LANES_SAME(t) (((t) == (uv)((t).s0)).s0 & ((t) == (uv)((t).s0)).s1 \
                       & ((t) == (uv)((t).s0)).s2 & ((t) == (uv)((t).s0)).s3 \
                       & ((t) == (uv)((t).s0)).s4 & ((t) == (uv)((t).s0)).s5 \
                       & ((t) == (uv)((t).s0)).s6 & ((t) == (uv)((t).s0)).s7)
/* p / width per lane: (p * row_magic) >> row_shift in 64 bits */
static iv row_of(const iv q, const uint row_magic, const int row_shift)
{
    return convert_int8((convert_ulong8(as_uint8(q)) * (ulong)row_magic)
                        >> (ulong8)(row_shift));
}
#if KEY64
#define LOAD_KEY(p) vload8(0, p)
#define KEY_HIT(k) convert_int8((k) != (ulong8)(~0ul))   /* long8 masks -> int8 */
#define KEY_TRI(k) convert_uint8(k)
#define KEY_Z(k) as_float8(convert_uint8((k) >> (ulong8)(32)))
#endif
#else
#define RESOLVE_LANES 1
typedef float fv;
typedef int iv;
typedef uint uv;
typedef key_t key_t_v;
#define convert_fv convert_float
#define AS_FV(x) as_float(x)
#define AS_UV(x) as_uint(x)
#define LOAD_U(p) (*(p))
#define STORE_F(v, p) (*(p) = (v))
#define STORE_I(v, p) (*(p) = (v))
#define STREAM_FENCE()   /* ordinary stores: nothing to fence */
#define LANE_INDEX 0
#define gather_f(a, i, uniform) ((a)[i])
#define gather_i(a, i, uniform) ((a)[i])
#define LANES_ANY(m) (m)
#define LANES_SAME(t) 1
static iv row_of(const iv q, const uint row_magic, const int row_shift)
{
    return (int)(((ulong)(uint)q * row_magic) >> row_shift);
}
#if KEY64
#define LOAD_KEY(p) (*(p))
#define KEY_HIT(k) ((k) != ~0ul)
#define KEY_TRI(k) ((uint)(k))
#define KEY_Z(k) as_float((uint)((k) >> 32))
#endif
#endif

/* finite (not inf, not NaN) from the bits, per lane (raster/triangle.h is_finite_bits) */
static iv finite_v(const fv x) { return (AS_UV(x) & 0x7fffffffu) < 0x7f800000u; }

/* the arithmetic of resolve_lanes for its lanes' triangles t (uniform: all lanes' t is t.s0,
 * a constant at each call) and the planar outputs */
static inline void resolve_math(__global const float *tri, __global const float *nrm,
                                __global const int *material, __constant const float *cam,
                                const int width, const int plane, const uint row_magic,
                                const int row_shift, const int p0, const iv p, const iv inside,
                                const iv hit, const uv t, const fv z, __global float *position,
                                __global float *normal, __global int *ids, const int uniform)
{
    const iv q = inside ? p : 0;
    const iv y = row_of(q, row_magic, row_shift), x = q - y * width;
    const fv px = convert_fv(x) + 0.5f, py = convert_fv(y) + 0.5f;
    const fv d0 = cam[CAM_DX] * px + cam[CAM_DY] * py + cam[CAM_D0];
    const fv d1 = cam[CAM_DX + 1] * px + cam[CAM_DY + 1] * py + cam[CAM_D0 + 1];
    const fv d2 = cam[CAM_DX + 2] * px + cam[CAM_DY + 2] * py + cam[CAM_D0 + 2];
    const uv t9 = 9u * t;
    const fv v00 = gather_f(tri, t9, uniform), v01 = gather_f(tri, t9 + 1u, uniform);
    const fv v02 = gather_f(tri, t9 + 2u, uniform);
    const fv e10 = gather_f(tri, t9 + 3u, uniform) - v00;
    const fv e11 = gather_f(tri, t9 + 4u, uniform) - v01;
    const fv e12 = gather_f(tri, t9 + 5u, uniform) - v02;
    const fv e20 = gather_f(tri, t9 + 6u, uniform) - v00;
    const fv e21 = gather_f(tri, t9 + 7u, uniform) - v01;
    const fv e22 = gather_f(tri, t9 + 8u, uniform) - v02;
    const fv pv0 = d1 * e22 - d2 * e21, pv1 = d2 * e20 - d0 * e22;
    const fv pv2 = d0 * e21 - d1 * e20;
    const fv det = e10 * pv0 + e11 * pv1 + e12 * pv2;
    const fv tv0 = -v00, tv1 = -v01, tv2 = -v02;
    const fv qv0 = tv1 * e12 - tv2 * e11, qv1 = tv2 * e10 - tv0 * e12;
    const fv qv2 = tv0 * e11 - tv1 * e10;
    fv u = (tv0 * pv0 + tv1 * pv1 + tv2 * pv2) / det;
    fv v = (d0 * qv0 + d1 * qv1 + d2 * qv2) / det;
    fv w = 1.0f - u - v;
    const iv degenerate = !(finite_v(u) & finite_v(v));
    u = degenerate ? 1.0f / 3.0f : u;
    v = degenerate ? 1.0f / 3.0f : v;
    w = degenerate ? 1.0f / 3.0f : w;
    u = u < 0.0f ? 0.0f : u;
    v = v < 0.0f ? 0.0f : v;
    w = w < 0.0f ? 0.0f : w;
    const fv sum = u + v + w;
    u /= sum; v /= sum; w /= sum;
    const fv zw = z * cam[CAM_SCALE];
    const fv wp0 = zw * d0, wp1 = zw * d1, wp2 = zw * d2;
    const fv n0 = w * gather_f(nrm, t9, uniform) + u * gather_f(nrm, t9 + 3u, uniform)
                  + v * gather_f(nrm, t9 + 6u, uniform);
    const fv n1 = w * gather_f(nrm, t9 + 1u, uniform) + u * gather_f(nrm, t9 + 4u, uniform)
                  + v * gather_f(nrm, t9 + 7u, uniform);
    const fv n2 = w * gather_f(nrm, t9 + 2u, uniform) + u * gather_f(nrm, t9 + 5u, uniform)
                  + v * gather_f(nrm, t9 + 8u, uniform);
    /* the normal divided by 2^ilogb(max |n_c|), exactly as planarize's ldexp (its largest
     * component then in [1, 2)): the usual case (a normal maximum in [2^-126, 2^127)) takes the
     * product with 2^-e, made from the bits; the rare one is left to raster_resolve_counts. */
    const uv ax = AS_UV(n0) & 0x7fffffffu, ay = AS_UV(n1) & 0x7fffffffu;
    const uv az = AS_UV(n2) & 0x7fffffffu;
    const uv mxy = ax > ay ? ax : ay;
    const uv mb = mxy > az ? mxy : az;   /* the bits of max |n_c|; NaN above inf */
    const iv finite = hit & (mb < 0x7f800000u) & finite_v(wp0) & finite_v(wp1) & finite_v(wp2);
    const iv usual = (mb >= 0x00800000u) & (mb < 0x7f000000u);
    const fv scale = usual ? AS_FV((254u - (mb >> 23)) << 23) : 1.0f;
    const iv id = gather_i(material, t, uniform);
    const iv rare = finite & !usual & (mb != 0u);
    STORE_I(finite ? (rare ? -3 - id : id) : (hit ? -2 : -1), ids + p0);
    STORE_F(finite ? wp0 : 0.0f, position + p0);
    STORE_F(finite ? wp1 : 0.0f, position + plane + p0);
    STORE_F(finite ? wp2 : 0.0f, position + 2 * plane + p0);
    STORE_F(finite ? n0 * scale : 0.0f, normal + p0);
    STORE_F(finite ? n1 * scale : 0.0f, normal + plane + p0);
    STORE_F(finite ? n2 * scale : 0.0f, normal + 2 * plane + p0);
}

/* pixels p0 .. p0 + RESOLVE_LANES - 1 of the planar resolve (see raster_resolve_planar).
 * The keys are read at every lane, padding included: the host pads the key buffer by
 * RESOLVE_BLOCK entries (filled like the rest), and padding lanes discard what they read. */
static void resolve_lanes(__global const key_t *keys, __global const float *tri,
                          __global const float *nrm, __global const int *material,
                          __constant const float *cam, const int width, const int npix,
                          const int plane, const uint row_magic, const int row_shift,
                          const int p0, __global float *position, __global float *normal,
                          __global int *ids)
{
    const iv p = p0 + LANE_INDEX;
    const iv inside = p < npix;
#if KEY64
    const key_t_v key = LOAD_KEY(keys + p0);
    const iv hit = KEY_HIT(key) & inside;
    const uv tk = KEY_TRI(key);
    const fv z = KEY_Z(key);
#else
    const uv tk = LOAD_U(keys + npix + p0);
    const iv hit = (tk != 0xffffffffu) & inside;
    const fv z = AS_FV(LOAD_U(keys + p0));
#endif
    if (!LANES_ANY(hit)) {   /* all background (or padding): no triangle to read */
        STORE_I((iv)(-1), ids + p0);
        for (int c = 0; c < 3; ++c) {
            STORE_F((fv)(0.0f), position + c * plane + p0);
            STORE_F((fv)(0.0f), normal + c * plane + p0);
        }
        return;
    }
    const uv t = hit ? tk : 0u;   /* background lanes: triangle 0's values, discarded */
    /* one triangle for every lane (the usual case inside a triangle): its attributes are
     * loaded once, not per lane; the arithmetic is the same */
    if (LANES_SAME(t))
        resolve_math(tri, nrm, material, cam, width, plane, row_magic, row_shift, p0, p,
                     inside, hit, t, z, position, normal, ids, 1);
    else
        resolve_math(tri, nrm, material, cam, width, plane, row_magic, row_shift, p0, p,
                     inside, hit, t, z, position, normal, ids, 0);
}

/* the planar G-buffer the shading kernels read (pyphongcl/passes/upload.py's layout), written
 * directly: work-item g < blocks (= plane / RESOLVE_BLOCK) resolves pixels
 * [RESOLVE_BLOCK g, RESOLVE_BLOCK (g + 1)); the host rounds the launch up to whole work-groups,
 * whose last work-item fences the group's streaming stores (a work-group runs on one CPU
 * thread, its work-items in order; a fence a work-item made the resolve 3x slower than
 * ordinary stores). The slack after the planes is raster_resolve_counts' job.
 *   position  3 planes of `plane` floats, camera-relative, + PLANE_PAD floats of slack (0)
 *   normal    3 planes; each pixel's normal divided by a power of two so that its largest
 *             component is in [1, 2) (kernels/gbuffer.cl planarize, bit for bit)
 *   ids       material id, -1 on background and on [npix, plane + PLANE_PAD)
 * Background and padding pixels hold position = normal = 0. The pixel's row is
 * (p * row_magic) >> row_shift (p / width exactly, Granlund & Montgomery 1994; the host makes
 * the pair): no integer division. Straight-line code (selects, no branch on a pixel, no
 * atomics); what needs a branch is left to raster_resolve_counts through codes in `ids`:
 *   -2       a covered pixel with a non-finite position or normal (the host raises on any)
 *   -3 - id  a normal whose largest component is subnormal or >= 2^127, written unscaled (the
 *            bit trick of the usual case does not reach it; the counts kernel scales it with
 *            ilogb / ldexp and writes the id) */
__kernel void raster_resolve_planar(__global const key_t *keys, __global const float *tri,
                                    __global const float *nrm, __global const int *material,
                                    __constant const float *cam, const int width,
                                    const int npix, const int plane, const uint row_magic,
                                    const int row_shift, const int blocks,
                                    __global float *position, __global float *normal,
                                    __global int *ids)
{
    const int p0 = (int)get_global_id(0) * RESOLVE_BLOCK;
    if ((int)get_global_id(0) < blocks)
        for (int i = 0; i < RESOLVE_BLOCK; i += RESOLVE_LANES)
            resolve_lanes(keys, tri, nrm, material, cam, width, npix, plane, row_magic,
                          row_shift, p0 + i, position, normal, ids);
    if (get_local_id(0) == get_local_size(0) - 1)
        STREAM_FENCE();
}

/* a textured scene's diffuse planes (3 of `plane` floats; 0 on background and padding), after
 * raster_resolve_planar and raster_resolve_counts (the ids are final: >= 0 exactly on the
 * finite covered pixels): material m's kd times its texture sampled at the pixel's
 * interpolated texture coordinates (kernels/texture.h), kd alone where m has no texture or
 * the triangle no coordinates (NaN). One work-item per pixel of [0, plane). uv: (s, t) of
 * corners 0, 1, 2 per triangle; tex_f, tex_i: layout.h TEXTURE_F, TEXTURE_I, n_materials
 * columns; texels: the packed linear RGB texels. */
__kernel void raster_resolve_textured(__global const key_t *keys, __global const float *tri,
                                      __global const float *nrm, __constant const float *cam,
                                      const int width, const int npix, const int plane,
                                      __global const int *ids, __global const float *uv,
                                      __global const float *tex_f, __global const int *tex_i,
                                      const int n_materials, __global const float *texels,
                                      __global float *diffuse)
{
    const int p = get_global_id(0);
    if (p >= plane) return;
    const int id = ids[p];
    float3 kd = (float3)(0.0f, 0.0f, 0.0f);
    if (id >= 0) {
        uint t;
        float zw, wp[3], n[3], bary[3];
        const int y = p / width;
        resolve_pixel(keys, tri, nrm, cam, npix, p, p - y * width, y, &t, &zw, wp, n, bary);
        /* the texture coordinates: 6 floats per triangle, (s, t) per corner */
        const float s = bary[0] * uv[6 * t] + bary[1] * uv[6 * t + 2] + bary[2] * uv[6 * t + 4];
        const float tc = bary[0] * uv[6 * t + 1] + bary[1] * uv[6 * t + 3]
                         + bary[2] * uv[6 * t + 5];
        kd = tex_diffuse(tex_f, tex_i, n_materials, texels, id, s, tc);
    }
    diffuse[p] = kd.x;
    diffuse[plane + p] = kd.y;
    diffuse[2 * plane + p] = kd.z;
}

/* after a planar resolve, one work-item per row: the codes it left in `ids` resolved (a rare
 * normal scaled by ilogb / ldexp, its id written) and the counters (UPLOAD_COUNTERS, zeroed by
 * the host): CNT_NONFINITE non-finite covered pixels, CNT_ANY 1 if any pixel is background,
 * CNT_MAX_ID the largest material id. Per row a loop that vectorises (reductions of the ids),
 * the fix-up loop only in rows that need it, and at most three atomics: no per-pixel atomic
 * (they kept the resolve scalar and bounce a cache line between cores) and no plain read of a
 * counter (a data race; Oclgrind reports it). Work-item 0 also writes the slack after the
 * planes (ids -1, position 0). */
__kernel void raster_resolve_counts(const int width, const int height, const int plane,
                                    __global float *position, __global float *normal,
                                    __global int *ids, __global int *counters)
{
    const int y = get_global_id(0);
    if (y == 0) {
        for (int i = 0; i < PLANE_PAD; ++i) {
            ids[plane + i] = -1;
            position[3 * plane + i] = 0.0f;
        }
    }
    if (y >= height) return;
    __global int *row = ids + y * width;
    int max_id = 0, any = 0, nonfinite = 0, rare = 0;
    for (int x = 0; x < width; ++x) {
        const int id = row[x];
        max_id = id > max_id ? id : max_id;   /* not max(): PoCL calls its builtins */
        any |= id == -1;
        nonfinite += id == -2;
        rare |= id <= -3;
    }
    if (rare) {
        for (int x = 0; x < width; ++x) {
            const int code = row[x];
            if (code > -3) continue;
            const int p = y * width + x;
            const float3 n = (float3)(normal[p], normal[plane + p], normal[2 * plane + p]);
            const uint ax = as_uint(n.x) & 0x7fffffffu, ay = as_uint(n.y) & 0x7fffffffu;
            const uint az = as_uint(n.z) & 0x7fffffffu;
            const uint mxy = ax > ay ? ax : ay;
            const int e = ilogb(as_float(mxy > az ? mxy : az));
            normal[p] = ldexp(n.x, -e);
            normal[plane + p] = ldexp(n.y, -e);
            normal[2 * plane + p] = ldexp(n.z, -e);
            row[x] = -3 - code;
            max_id = -3 - code > max_id ? -3 - code : max_id;
        }
    }
    if (nonfinite) atomic_add(&counters[CNT_NONFINITE], nonfinite);
    if (any) atomic_or(&counters[CNT_ANY], 1);
    if (max_id > 0) atomic_max(&counters[CNT_MAX_ID], max_id);
}
