/* Visibility rasteriser: a triangle soup -> per-pixel (depth, triangle id) keys -> G-buffer.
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
    return (float3)(fma(cam[CAM_M + 0], v.x, fma(cam[CAM_M + 1], v.y, cam[CAM_M + 2] * v.z)),
                    fma(cam[CAM_M + 3], v.x, fma(cam[CAM_M + 4], v.y, cam[CAM_M + 5] * v.z)),
                    fma(cam[CAM_M + 6], v.x, fma(cam[CAM_M + 7], v.y, cam[CAM_M + 8] * v.z)));
}

static float3 cam_vec(__constant const float *cam, int at)
{
    return (float3)(cam[at], cam[at + 1], cam[at + 2]);
}

#if KEY64
/* *key = min(*key, v), atomically, on 64-bit keys. A driver that has the 64-bit atomics
 * declares cl_khr_int64_extended_atomics (PoCL, NVIDIA's, ROCm's): atom_min. clang-19's NVPTX
 * target (bench/registers.py's stand-in for NVIDIA's compiler) declares neither extension, so
 * its OpenCL header has no 64-bit atom_min (only the int and uint overloads: "ambiguous"), and
 * libclc's nvptx bitcode defines none; Clang's builtin lowers there to atom.global.min.u64. */
static void key_min(__global ulong *key, const ulong v)
{
#ifdef cl_khr_int64_extended_atomics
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
     * atomics per row, no data race (a plain read of a counter being updated would be one;
     * Oclgrind reports it), and straight-line code that PoCL compiles well. A non-finite
     * pixel uses its material id here: the host raises on any. */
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
