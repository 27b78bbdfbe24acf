/* Visibility-buffer rasteriser: a triangle soup -> per-pixel (depth, triangle id) keys -> G-buffer.
 *
 * Host: pyphongcl/passes/raster.py (rasterize, rasterize_arrays). Per frame:
 *   raster_setup    one work-item per triangle: camera transform, near-plane cull, edge functions,
 *                   depth plane, pixel bounding box. Triangles whose box holds <= SMALL_AREA
 *                   pixels are rasterised here, by their own work-item; the others are appended
 *                   to a list of big triangles (record below).
 *   raster_big      `slots` work-items per big triangle, each taking every slots-th TILE x TILE
 *                   tile of the triangle's box: a full-screen triangle does not serialise.
 *   raster_resolve_planar  one work-item per pixel (+ padding): key -> triangle -> ray/triangle
 *                   barycentrics -> the planar G-buffer the shading kernels read (position,
 *                   normal, material ids); the keys stay on the device (depth, triangle id).
 *   raster_resolve_textured  the same, and also the per-pixel diffuse planes: each material's
 *                   kd times its base-colour texture's bilinear sample at the interpolated texture
 *                   coordinates (kernels/texture.h), kd alone where untextured. Only scenes with
 *                   a texture run it; raster_resolve_planar is the same code without that part.
 *   raster_resolve  the same per pixel, interleaved host arrays (rasterize_arrays, to_host).
 *
 * Coordinates. `tri` holds camera-relative world corners (the host subtracts the camera position
 * in float64, divides by a power of two CAM_SCALE that brings the largest to [0.5, 1), exactly,
 * then rounds: no product in the setup over- or underflows, whatever the scene's units).
 * h = M v are 2D homogeneous pixel coordinates: h = (px z, py z, z) for a point seen at
 * continuous pixel coordinates (px, py) (pixel centres at i + 0.5, py downwards, the convention
 * of pyphongcl.scene.Camera.ray_directions) and view depth z (along forward).
 *
 * Coverage: 2D homogeneous edge functions (Olano & Greer 1997, "Triangle scan conversion using
 * 2D homogeneous coordinates"): E_k(q) = (h_i x h_j) . q, q = (px, py, 1), for the edge opposite
 * corner k. The pixel ray meets the triangle's plane in front of the eye inside the triangle iff
 * sign(D) E_k(q) >= 0 for all k, D = det(h0, h1, h2); no clipping is needed, and corners behind
 * the eye (w < 0) are handled exactly. The near plane enters twice: a triangle with every corner
 * at z < near is culled, and a fragment is kept only if its depth is >= near. Only the bounding
 * box uses a clipped polygon (the triangle clipped to z >= near, up to four corners).
 *
 * Fill rule: a pixel centre exactly on an edge (E == 0) belongs to the triangle whose normalised
 * edge gradient (a, b) satisfies a > 0 || (a == 0 && b > 0): the top-left rule (left edges:
 * interior to the right; top edges: interior below, py grows downwards). Two triangles sharing an
 * edge hold exactly negated coefficients (edge_coef below) and evaluate them with negation-
 * symmetric arithmetic (FP_CONTRACT OFF, same association), so a pixel centre is covered by
 * exactly one of them whatever the rounding: no gaps, no double hits.
 *
 * Depth: z = hp / (n . d(q)), the plane n . v = hp (camera-relative world) met by the pixel ray
 * d(q) = DX px + DY py + D0 (forward component 1, so the ray parameter is the view depth). Keys
 * are (as_uint(z) << 32) | triangle id, minimised with atom_min: positive floats order as their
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
#pragma OPENCL FP_CONTRACT OFF
#include "layout.h"
#include "texture.h"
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

/* a*d - b*c with one rounding error's worth of accuracy (Kahan's algorithm with fma; Jeannerod,
 * Louvet & Muller 2013): the plain form loses all digits when the products nearly cancel, as
 * they do for a short edge far from the image origin (|h| ~ z W, |h_i x h_j| ~ z^2 W L). */
static float det2(float a, float b, float c, float d)
{
    const float w = b * c;
    const float e = fma(-b, c, w);   /* w - b*c, exactly */
    const float f = fma(a, d, -w);
    return f + e;
}

static int lex_less(float3 p, float3 q)
{
    return p.x < q.x || (p.x == q.x && (p.y < q.y || (p.y == q.y && p.z < q.z)));
}

/* p x q, computed from the same ordered pair whichever way round the edge is given: the two
 * triangles on an edge get bit-identical coefficients, one of them negated (exactly). */
static float3 edge_coef(float3 p, float3 q)
{
    const int swap = !lex_less(p, q);
    const float3 a = swap ? q : p, b = swap ? p : q;
    const float3 c = (float3)(det2(a.y, a.z, b.y, b.z), det2(a.z, a.x, b.z, b.x),
                              det2(a.x, a.y, b.x, b.y));
    return swap ? -c : c;
}

static float3 to_pixel(__constant const float *cam, float3 v)
{
    /* explicit fma: every work-item that holds this corner computes the same bits */
    return (float3)(fma(cam[CAM_M + 0], v.x, fma(cam[CAM_M + 1], v.y, cam[CAM_M + 2] * v.z)),
                    fma(cam[CAM_M + 3], v.x, fma(cam[CAM_M + 4], v.y, cam[CAM_M + 5] * v.z)),
                    fma(cam[CAM_M + 6], v.x, fma(cam[CAM_M + 7], v.y, cam[CAM_M + 8] * v.z)));
}

static float3 cross3(float3 a, float3 b)
{
    return (float3)(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}

static float dot3(float3 a, float3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

/* corner i (0..2) of triangle t: 9 floats per triangle */
static float3 corner(__global const float *tri, const uint t, const int i)
{
    return (float3)(tri[9 * t + 3 * i], tri[9 * t + 3 * i + 1], tri[9 * t + 3 * i + 2]);
}

static float3 cam_vec(__constant const float *cam, int at)
{
    return (float3)(cam[at], cam[at + 1], cam[at + 2]);
}

/* one fragment: depth test into the key buffer */
static void emit(__global key_t *keys, __global uint *coverage, int p, float z, uint tid,
                 int npix)
{
#if COUNT_COVERAGE && (KEY64 || PASS == 1)
    atomic_inc(&coverage[p]);
#endif
    const uint zb = as_uint(z);
    /* Atomics only: no plain load of a key races with another work-item's atom_min (the
     * depth pre-test that read the high word first was a data race under the OpenCL memory
     * model, reported by Oclgrind; dropping it cost nothing on PoCL, python -m bench.raster). */
#if KEY64
    atom_min(&keys[p], ((ulong)zb << 32) | (ulong)tid);
#elif PASS == 1
    /* `^ ((uint)npix >> 31)` is an XOR with 0 (npix < 2^31) that the compiler cannot prove
     * zero: Mesa rusticl (llvmpipe; Mesa 22.3.6, Debian 12) silently drops atomic_min(&keys[p], zb)
     * when zb is computed from the depth, and the G-buffer comes out empty; with the XOR it is
     * kept. pyphongcl/passes/raster.py checks the atomic path once per context. */
    atomic_min(&keys[p], zb ^ ((uint)npix >> 31));
#else
    /* keys[0 .. npix) are final (PASS=1 ran before): a plain read races with nothing */
    if (zb == keys[p]) atomic_min(&keys[npix + p], tid);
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
    if (!(fabs(hp) > 0.0f) || !isfinite(hp)) return;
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
        const float3 c = sg * edge_coef(h[(k + 1) % 3], h[(k + 2) % 3]);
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
            xmin = fmin(xmin, px); xmax = fmax(xmax, px);
            ymin = fmin(ymin, py); ymax = fmax(ymax, py);
        }
        if (front[k] != front[(k + 1) % 3]) {
            const float u = (near - a.z) / (b.z - a.z);
            const float3 c = a + u * (b - a);
            const float px = c.x / near, py = c.y / near;
            xmin = fmin(xmin, px); xmax = fmax(xmax, px);
            ymin = fmin(ymin, py); ymax = fmax(ymax, py);
        }
    }
    /* pixel centres i + 0.5 in [min, max], padded by one pixel: the box only bounds the loop,
     * the edge functions decide, so rounding in it costs time, never coverage */
    const float W = (float)width, H = (float)height;
    const int x0 = max((int)ceil(clamp(xmin, -4.0f, W + 4.0f) - 0.5f) - 1, 0);
    const int x1 = min((int)floor(clamp(xmax, -4.0f, W + 4.0f) - 0.5f) + 1, width - 1);
    const int y0 = max((int)ceil(clamp(ymin, -4.0f, H + 4.0f) - 0.5f) - 1, 0);
    const int y1 = min((int)floor(clamp(ymax, -4.0f, H + 4.0f) - 0.5f) + 1, height - 1);
    if (x0 > x1 || y0 > y1) return;

    const int npix = width * height;
    if ((x1 - x0 + 1) * (y1 - y0 + 1) <= SMALL_AREA) {
        raster_box(e, own, pa, pb, pc, hp, near, x0, y0, x1, y1, width, (uint)t, keys,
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
        raster_box(e, own, pa, pb, pc, hp, near, bx, by, min(bx + TILE - 1, x1),
                   min(by + TILE - 1, y1), width, tid, keys, coverage, width * height);
    }
}

/* per pixel: the winning triangle's attributes. Barycentrics by Moller & Trumbore (1997) in
 * camera-relative float32 (the eye is the origin, so T = -v0 carries no cancellation); the
 * position is the pixel ray at the depth that won the depth test, z d(q). Returns 0 on
 * background; else the triangle id in *t, the view depth (world units) in *zw, the
 * camera-relative position, the interpolated (un-normalised) normal and the barycentric weights
 * of the three corners. */
static int resolve_pixel(__global const key_t *keys, __global const float *tri,
                         __global const float *nrm, __constant const float *cam,
                         const int width, const int npix, const int p, uint *t_out,
                         float *zw_out, float3 *pos_out, float3 *n_out, float3 *bary_out)
{
#if KEY64
    const ulong key = keys[p];
    const int hit = key != (ulong)(-1);
    const uint t = (uint)key;
    const float z = as_float((uint)(key >> 32));
#else
    const uint t = keys[npix + p];
    const int hit = t != (uint)(-1);
    const float z = as_float(keys[p]);
#endif
    if (!hit) return 0;
    const int y = p / width, x = p - y * width;
    const float px = (float)x + 0.5f, py = (float)y + 0.5f;
    const float3 d = cam_vec(cam, CAM_DX) * px + cam_vec(cam, CAM_DY) * py
                     + cam_vec(cam, CAM_D0);
    const float3 v0 = corner(tri, t, 0);
    const float3 e1 = corner(tri, t, 1) - v0, e2 = corner(tri, t, 2) - v0;
    const float3 pv = cross3(d, e2);
    const float det = dot3(e1, pv);
    const float3 tv = -v0;
    const float3 qv = cross3(tv, e1);
    float u = dot3(tv, pv) / det, v = dot3(d, qv) / det;
    float w = 1.0f - u - v;
    /* a covered pixel within rounding of an edge may give a barycentric of -1e-7: clamp to the
     * triangle; det = 0 (edge-on, covered only through rounding): the centroid */
    if (!(isfinite(u) && isfinite(v))) u = v = w = 1.0f / 3.0f;
    u = u < 0.0f ? 0.0f : u;
    v = v < 0.0f ? 0.0f : v;
    w = w < 0.0f ? 0.0f : w;
    const float sum = u + v + w;
    u /= sum; v /= sum; w /= sum;
    const float zw = z * cam[CAM_SCALE];   /* exact: a power of two */
    /* camera-relative: a float32 world position far from the origin would lose what the
     * camera-relative frame keeps */
    *pos_out = zw * d;
    float n[3];
    for (int c = 0; c < 3; ++c)
        n[c] = w * nrm[9 * t + c] + u * nrm[9 * t + 3 + c] + v * nrm[9 * t + 6 + c];
    *n_out = (float3)(n[0], n[1], n[2]);
    *bary_out = (float3)(w, u, v);   /* the weights of corners 0, 1, 2 */
    *t_out = t;
    *zw_out = zw;
    return 1;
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
    float zw;
    float3 wp, n, bary;
    if (!resolve_pixel(keys, tri, nrm, cam, width, npix, p, &t, &zw, &wp, &n, &bary)) {
        for (int c = 0; c < 3; ++c) position[3 * p + c] = normal[3 * p + c] = 0.0f;
        depth[p] = INFINITY;
        tri_id[p] = -1;
        material_id[p] = -1;
        return;
    }
    position[3 * p + 0] = wp.x;
    position[3 * p + 1] = wp.y;
    position[3 * p + 2] = wp.z;
    normal[3 * p + 0] = n.x;
    normal[3 * p + 1] = n.y;
    normal[3 * p + 2] = n.z;
    depth[p] = zw;
    tri_id[p] = (int)t;
    material_id[p] = material[t];
}

static int key_material(__global const key_t *keys, __global const int *material,
                        const int npix, const int p)
{
#if KEY64
    const uint t = (uint)keys[p];
#else
    const uint t = keys[npix + p];
#endif
    return t == (uint)(-1) ? -1 : material[t];
}

static int is_finite_bits(float x) { return (as_uint(x) & 0x7fffffffu) < 0x7f800000u; }

/* the planar G-buffer the shading kernels read (pyphongcl/passes/upload.py's layout), written
 * directly: one work-item per entry of [0, plane + PLANE_PAD).
 *   position  3 planes of `plane` floats, camera-relative, + PLANE_PAD floats of slack (0)
 *   normal    3 planes; each pixel's normal divided by a power of two so that its largest
 *             component is in [1, 2) (kernels/gbuffer.cl planarize, bit for bit)
 *   ids       material id, -1 on background and on [npix, plane + PLANE_PAD)
 * Background and padding pixels hold position = normal = 0. counters (UPLOAD_COUNTERS, zeroed
 * by the host; nothing here reads them): CNT_NONFINITE non-finite values on covered pixels,
 * CNT_ANY 1 if any pixel is background, CNT_MAX_ID the largest material id on a covered
 * pixel. This is the body of both planar resolves; `textured` (a constant in each kernel, so
 * raster_resolve_planar compiles without the texture code; it passes its pointers as 0): also
 * the diffuse planes (raster_resolve_textured). */
static inline void resolve_planar(__global const key_t *keys, __global const float *tri,
                                  __global const float *nrm, __global const int *material,
                                  __constant const float *cam, const int width,
                                  const int npix, const int plane,
                                  __global float *position, __global float *normal,
                                  __global int *ids, __global int *counters, const int textured,
                                  __global const float *uv, __global const float *tex_f,
                                  __global const int *tex_i, const int n_materials,
                                  __global const float *texels, __global float *diffuse)
{
    const int p = get_global_id(0);
    int nonfinite = 0, id = -1;
    if (p >= plane) {   /* the slack after the planes */
        if (p < plane + PLANE_PAD) {
            ids[p] = -1;
            position[3 * plane + (p - plane)] = 0.0f;
        }
    } else {
        uint t;
        float zw;
        float3 wp, n, bary;
        int finite = 0;
        if (p < npix && resolve_pixel(keys, tri, nrm, cam, width, npix, p, &t, &zw, &wp, &n,
                                      &bary)) {
            /* the normal divided by 2^ilogb(max |n_c|), exactly as planarize's ldexp (its
             * largest component then in [1, 2)). PoCL compiles this kernel to scalar code, its
             * builtins (fmax, fabs, ilogb, ldexp) to calls: the usual case (a normal maximum
             * below 2^127) takes the product with 2^-e, made from the bits, the rare one the
             * builtins. */
            const uint ax = as_uint(n.x) & 0x7fffffffu, ay = as_uint(n.y) & 0x7fffffffu;
            const uint az = as_uint(n.z) & 0x7fffffffu;
            const uint mxy = ax > ay ? ax : ay;
            const uint mb = mxy > az ? mxy : az;   /* the bits of max |n_c|; NaN above inf */
            finite = mb < 0x7f800000u && is_finite_bits(wp.x) && is_finite_bits(wp.y)
                     && is_finite_bits(wp.z);
            if (mb >= 0x00800000u && mb < 0x7f000000u) {
                n *= as_float((254u - (mb >> 23)) << 23);
            } else if (finite && mb != 0u) {
                const int e = ilogb(as_float(mb));
                n = (float3)(ldexp(n.x, -e), ldexp(n.y, -e), ldexp(n.z, -e));
            }
            nonfinite = !finite;   /* counted; the host raises */
        }
        if (finite) {
            id = material[t];
            position[p] = wp.x;
            position[plane + p] = wp.y;
            position[2 * plane + p] = wp.z;
            normal[p] = n.x;
            normal[plane + p] = n.y;
            normal[2 * plane + p] = n.z;
            if (textured) {
                /* the texture coordinates: 6 floats per triangle, (s, t) per corner */
                const float s = bary.x * uv[6 * t] + bary.y * uv[6 * t + 2]
                                + bary.z * uv[6 * t + 4];
                const float tc = bary.x * uv[6 * t + 1] + bary.y * uv[6 * t + 3]
                                 + bary.z * uv[6 * t + 5];
                const float3 kd = tex_diffuse(tex_f, tex_i, n_materials, texels, id, s, tc);
                diffuse[p] = kd.x;
                diffuse[plane + p] = kd.y;
                diffuse[2 * plane + p] = kd.z;
            }
        } else {   /* background, padding, or non-finite */
            for (int c = 0; c < 3; ++c) position[c * plane + p] = normal[c * plane + p] = 0.0f;
            if (textured)
                for (int c = 0; c < 3; ++c) diffuse[c * plane + p] = 0.0f;
        }
        ids[p] = id;
    }
    /* The counters, with atomics only where the answer can change, decided from read-only
     * data (the keys, the material ids), never from a counter: a pixel adds its material id
     * (-1: background) to the maximum where it exceeds its left neighbour's in linear order
     * (pixel 0: always), so the first pixel of every run of the largest id adds it; a
     * background pixel sets CNT_ANY where its left neighbour is not background. A handful of
     * atomics per row, no data race (plain reads of a counter being updated, as before, are
     * one; Oclgrind reports it), and straight-line code that PoCL compiles as before. A
     * non-finite pixel uses its material id here: the host raises on any. */
    if (nonfinite) atomic_inc(&counters[CNT_NONFINITE]);
    if (p < npix) {
        const int here = key_material(keys, material, npix, p);
        const int left = p > 0 ? key_material(keys, material, npix, p - 1) : -2;
        if (here > left) {
            if (here > 0) atomic_max(&counters[CNT_MAX_ID], here);
            else if (here < 0) atomic_or(&counters[CNT_ANY], 1);
        } else if (here < 0 && left >= 0) {
            atomic_or(&counters[CNT_ANY], 1);
        }
    }
}

__kernel void raster_resolve_planar(__global const key_t *keys, __global const float *tri,
                                    __global const float *nrm, __global const int *material,
                                    __constant const float *cam, const int width,
                                    const int npix, const int plane,
                                    __global float *position, __global float *normal,
                                    __global int *ids, __global int *counters)
{
    resolve_planar(keys, tri, nrm, material, cam, width, npix, plane, position, normal, ids,
                   counters, 0, 0, 0, 0, 0, 0, 0);
}

/* raster_resolve_planar, and the diffuse planes (3 of `plane` floats; 0 on background and
 * padding): material m's kd times its texture sampled at the pixel's interpolated texture
 * coordinates (kernels/texture.h), kd alone where m has no texture or the triangle no
 * coordinates (NaN). uv: (s, t) of corners 0, 1, 2 per triangle; tex_f, tex_i: layout.h
 * TEXTURE_F, TEXTURE_I, n_materials columns; texels: the packed linear RGB texels. */
__kernel void raster_resolve_textured(__global const key_t *keys, __global const float *tri,
                                      __global const float *nrm, __global const int *material,
                                      __constant const float *cam, const int width,
                                      const int npix, const int plane,
                                      __global float *position, __global float *normal,
                                      __global int *ids, __global int *counters,
                                      __global const float *uv, __global const float *tex_f,
                                      __global const int *tex_i, const int n_materials,
                                      __global const float *texels, __global float *diffuse)
{
    resolve_planar(keys, tri, nrm, material, cam, width, npix, plane, position, normal, ids,
                   counters, 1, uv, tex_f, tex_i, n_materials, texels, diffuse);
}

#if HAS_FP64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
/* float32 planes -> float64 planes (the "float64" precision of a rasterised G-buffer) */
__kernel void raster_widen(__global const float *src, const int n, __global double *dst)
{
    const int i = get_global_id(0);
    if (i < n) dst[i] = (double)src[i];
}

/* camera-relative float32 corners from the float64 world corners uploaded once per scene:
 * (world - camera) * 2^-scale_exp, rounded once, as the host would (exact subtraction order:
 * the difference in float64, the power-of-two scale exact, one rounding to float32) */
__kernel void raster_corners(__global const double *world, const int n, const double cx,
                             const double cy, const double cz, const double inv_scale,
                             __global float *tri)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    const int c = i % 3;
    const double o = c == 0 ? cx : (c == 1 ? cy : cz);
    tri[i] = (float)((world[i] - o) * inv_scale);
}
#endif

#if SHADOW_DEPTH
/* ---- depth only: shadow maps (pyphongcl/passes/shadows.py) ----------------------------------- *
 * A binning rasteriser for depth faces of W x H texels, no atomics per texel. Face f maps an
 * uploaded corner v to clip = M_f (v, 1) (faces_f, layout.h SRF_*; depth [0, 1], z >= 0 only in
 * front of the eye). Texel coordinates of a clip point, centred on the face (texel i's centre at
 * i + 0.5 - W/2; row 0 at NDC y = +1): px = x/w W/2, py = -y/w H/2, so h = (x W/2, -y H/2, w)
 * are its 2D homogeneous texel coordinates and the edge functions, fill rule and exact negation
 * of edge_coef apply as above (shadow_edge_coef: plain products, see there).
 * NDC depth is affine in (px, py): z(q) = sum_k z_k E_k(q) / det (Olano & Greer 1997), written
 * za px + (zb py + zc) with the association of the edge functions. A texel keeps the least depth
 * in [0, 1] of the fragments at its centre; 1 where none. Faces are stored in SHADOW_BLOCK
 * blocks (shadow_index below).
 *   shadow_setup  per (triangle t, face f) of the work units (SHADOW_UNITS: SHADOW_CHUNK
 *                 triangles from chunk * SHADOW_CHUNK on, one face; g = unit * SHADOW_CHUNK + i):
 *                 record g (SHADOW_TRI_F/_I; x0 > x1: culled) and a count per SHADOW_TILE tile
 *                 its edges can reach (tile_count)
 *   shadow_scan   one work-item: tile_start (exclusive prefix sums, n_tiles + 1) and tile_cursor
 *   shadow_bin    per (t, f): an entry (SHADOW_ENTRY: the record's fields a tile reads) in each
 *                 such tile's list, so that the raster reads its lists in order
 *   shadow_raster per tile: its texels (SHADOW_GPU: a work-group of one work-item per texel;
 *                 else one work-item, 16 rows of float16) */

/* No built-ins below but atomics and the integer conversion: PoCL 3.0 calls fma, fmin, fabs,
 * clamp, ceil, isfinite... out of line, and the setup ran 3x slower with them. */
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

/* edge_coef with plain products: the same ordered pair for both triangles of an edge, so
 * exactly negated coefficients (the fill rule needs only that); a short edge far from the map's
 * centre loses digits (texel coordinates are centred on the map to halve that) */
static inline float3 shadow_edge_coef(const float3 p, const float3 q)
{
    const int swap = !lex_less(p, q);
    const float3 a = swap ? q : p, b = swap ? p : q;
    const float3 c = (float3)(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z,
                              a.x * b.y - a.y * b.x);
    return swap ? -c : c;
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
    const float det = dot3(h[0], shadow_edge_coef(h[1], h[2]));
    if (!(sh_abs(det) > 0.0f) || !is_finite_bits(det)) return;   /* edge-on to the light */
    const float sg = det > 0.0f ? 1.0f : -1.0f;
    float e[9];
    int own = 0;
    for (int k = 0; k < 3; ++k) {
        const float3 ek = sg * shadow_edge_coef(h[(k + 1) % 3], h[(k + 2) % 3]);
        e[3 * k] = ek.x;
        e[3 * k + 1] = ek.y;
        e[3 * k + 2] = ek.z;
        own |= (ek.x > 0.0f || (ek.x == 0.0f && ek.y > 0.0f)) << k;
    }
    /* The depth plane. Every corner in front (w > 0, the usual case): through the corners'
     * texel positions and NDC depths, from their differences to corner 0 (a perspective map's
     * depths lie near 1, and sum_k z_k E_k / det would cancel ~|h|^2 terms down to them:
     * errors of 1e-4 in depth at 2048 texels, seen as triangle-shaped self-shadowing).
     * Else (a triangle through the eye's plane) the homogeneous form. */
    float za, zb, zc;
    if (c[0].w > 0.0f && c[1].w > 0.0f && c[2].w > 0.0f) {
        const float2 p0 = shadow_texel(c[0], hw, hh), p1 = shadow_texel(c[1], hw, hh);
        const float2 p2 = shadow_texel(c[2], hw, hh);
        const float z0 = c[0].z / c[0].w, dz1 = c[1].z / c[1].w - z0;
        const float dz2 = c[2].z / c[2].w - z0;
        const float2 d1 = p1 - p0, d2 = p2 - p0;
        const float den = d1.x * d2.y - d1.y * d2.x;
        za = (dz1 * d2.y - dz2 * d1.y) / den;
        zb = (dz2 * d1.x - dz1 * d2.x) / den;
        zc = z0 - za * p0.x - zb * p0.y;
    } else {
        const float inv = 1.0f / sh_abs(det);
        za = (c[0].z * e[0] + c[1].z * e[3] + c[2].z * e[6]) * inv;
        zb = (c[0].z * e[1] + c[1].z * e[4] + c[2].z * e[7]) * inv;
        zc = (c[0].z * e[2] + c[1].z * e[5] + c[2].z * e[8]) * inv;
    }
    if (!is_finite_bits(za) || !is_finite_bits(zb) || !is_finite_bits(zc)) return;
    for (int k = 0; k < 9; ++k) rf[STF_EDGES + k] = e[k];
    rf[STF_Z] = za;
    rf[STF_Z + 1] = zb;
    rf[STF_Z + 2] = zc;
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
#else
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
    const int full = bx + SHADOW_TILE <= W && SHADOW_BLOCK == 4;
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
#endif
}
#endif
