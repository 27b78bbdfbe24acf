/* Deferred Phong / Blinn-Phong shading of a planar G-buffer with many lights: the colour of
 * every pixel from its position, normal, view and material, summed over every light.
 *
 *   I = Ia*ka + sum_k Ik * (kd * max(N.L_k, 0) + ks * S_k),   S_k = 0 where N.L_k <= 0
 *   Phong:        S = max(R.V, 0)^n,  R.V = 2 (N.L)(N.V) - L.V          (Phong 1975)
 *   Blinn-Phong:  S = max(N.H, 0)^n,  N.H = (N.L + N.V) / |L + V|,
 *                 |L + V| = sqrt(2 + 2 L.V)                             (Blinn 1977)
 *   Energy conserving (ENERGY_CONSERVING): kd/pi * N.L and ks * c(n) * S * N.L, with
 *   c(n) = (n+2)/(2 pi) for Phong (Lewis 1994) and the exact Blinn-Phong factor
 *   (n+2)(n+4) / (8 pi (2^(-n/2) + n)) (Giesen 2009), computed per material by the host
 *   (pyphongcl/materials.py) or per pixel here.
 * The light terms are in kernels/lighting.h, the shadowed lights in kernels/shadow.h; this
 * file loads the pixels, runs one blocked loop per light kind and combines and stores.
 *
 * Inputs (all planar: plane c of a buffer starts at c * plane; plane is a multiple of LANES):
 *   uniforms      one shade_uniforms record (pyphongcl/layout.py SHADE_UNIFORMS): sizes,
 *                 light counts, tiling, accumulate, Ia rgb, background rgb, camera position
 *   position      3 planes, camera-relative (the host subtracts a float64 origin)
 *   normal        3 planes, any non-negative length (normalised here; 0 = unlit)
 *   view          3 planes toward the viewer (VIEW_PER_PIXEL), else V = normalize(camera - p)
 *   material_id   1 plane, -1 = background (NEEDS_ID)
 *   pixel_material planes ka(3) kd(3) ks(3) n(1), only those whose *_SRC is SRC_PIXEL, in order
 *   ambient_light 3 planes of per-pixel Ia (AMBIENT_PER_PIXEL)
 *   lights        the unranged lights: PL_ROWS rows of n_point point lights (position xyz,
 *                 camera-relative; intensity rgb), then DL_ROWS rows of n_dir directional
 *                 lights (unit vector toward the light; intensity rgb)
 *   scene         MAT_ROWS rows of n_materials (ka rgb, kd rgb, ks rgb, n, c(n)), then the
 *                 RL_ROWS rows of n_ranged ranged point and spot lights (HAS_RANGED,
 *                 pyphongcl/lights.py RangedLights; layout.py RANGED_LIGHTS), then the
 *                 shadowed lights and their faces (HAS_SHADOWS, kernels/shadow.h)
 *   tile_count, tile_list   (TILED) per tile of tile_w x tile_h pixels, tiles_x per row: the
 *                 number of ranged lights that can reach it (kernels/cull.cl) and their indices
 *                 (kernels/lighting.h tile_lookup); TILE_LOCAL builds them here from the
 *                 bounding `spheres` and writes tile_count and tile_valid
 *   shadow_faces_i, shadow_depth   (HAS_SHADOWS) kernels/shadow.h
 * Output: out, interleaved rgb per pixel: real, or the OUTPUT_* format (kernels/output.h);
 * with accumulate, added to what it holds. ERROR_BOUND: after the image, the float32 plane of
 * the pixels' error bounds (kernels/bound.h), then the tiles' maxima of it as int bits
 * (raise_tile_maxima; tiles_x set in every build), in the region tile_region says.
 * SELECT_TILES: only the work-items (TILE_LOCAL: work-groups) in a tile whose maximum in the
 * region select_region says is above select_above are shaded (tiles_over). Unused buffers are bound to a 1-element dummy: the
 * signature never changes between variants.
 *
 * Feature flags (pyphongcl/variants.py canonicalises them; one #if per choice):
 *   MODEL_PHONG | MODEL_BLINN; HAS_POINT, HAS_DIRECTIONAL; HAS_DIFFUSE, HAS_SPECULAR;
 *   KA_SRC, KD_SRC, KS_SRC, N_SRC in {SRC_CONST, SRC_TABLE, SRC_PIXEL}; SHININESS_INT (a
 *   compile-time integer exponent: repeated squaring); AMBIENT_PER_PIXEL; NEEDS_ID;
 *   HAS_BACKGROUND; VIEW_PER_PIXEL; VIEW_ZERO; HIGH_N; ENERGY_CONSERVING; LIGHT_BLOCK
 *   (summation block length, 0 = one block). Ranged lights: HAS_RANGED, RANGE_LINEAR,
 *   RANGE_INVSQ (falloff terms compiled in; "none" needs neither), HAS_SPOT; TILED (loop over
 *   the tile's light list instead of all ranged lights), TILE_LOCAL (gpu: the list built per
 *   work-group). Scenes without ranged lights compile no ranged code. HAS_SHADOWS. Output:
 *   OUTPUT_HALF | OUTPUT_SRGB8 | OUTPUT_LINEAR8 (kernels/output.h; none for float), stored by
 *   the epilogue; never with accumulate.
 */
#include "common.h"
#include "layout.h"
#include "output.h"

/* plane offsets inside pixel_material, from the channels the G-buffer packs (PIXEL_PLANES
 * bits: 1 ka, 2 kd, 4 ks, 8 n), not from the *_SRC this variant reads: a per-pixel channel
 * that is dropped (e.g. diffuse all zero) still occupies its planes */
#ifndef PIXEL_PLANES
#define PIXEL_PLANES 0
#endif
#define OFF_KA 0
#define OFF_KD (OFF_KA + PIX_PLANES_AMBIENT * ((PIXEL_PLANES & PIX_BIT_AMBIENT) != 0))
#define OFF_KS (OFF_KD + PIX_PLANES_DIFFUSE * ((PIXEL_PLANES & PIX_BIT_DIFFUSE) != 0))
#define OFF_N  (OFF_KS + PIX_PLANES_SPECULAR * ((PIXEL_PLANES & PIX_BIT_SPECULAR) != 0))

#if LANES == 16
#define GATHER(t, id) ((realv)(t[id.s0], t[id.s1], t[id.s2], t[id.s3], t[id.s4], t[id.s5],   \
    t[id.s6], t[id.s7], t[id.s8], t[id.s9], t[id.sa], t[id.sb], t[id.sc], t[id.sd], t[id.se], \
    t[id.sf]))
typedef int16 idv;
#define ID_LOAD(ptr, g) (((__global const int16 *)(ptr))[g])
#elif LANES == 8
#define GATHER(t, id) ((realv)(t[id.s0], t[id.s1], t[id.s2], t[id.s3], t[id.s4], t[id.s5],   \
    t[id.s6], t[id.s7]))
typedef int8 idv;
#define ID_LOAD(ptr, g) (((__global const int8 *)(ptr))[g])
#else
#define GATHER(t, id) ((t)[id])
typedef int idv;
#define ID_LOAD(ptr, g) ((ptr)[g])
#endif

/* Where the material fields of one work-item come from (*_SRC: SRC_CONST material 0,
 * SRC_TABLE a table lookup by id (background ids were clamped to 0), SRC_PIXEL a per-pixel
 * plane). */
typedef struct {
    __global const real *table;   /* material_table: MAT_ROWS rows of n_materials */
    int n_materials;
    __global const real *pixel;   /* pixel_material planes */
    int plane, g;
#if defined(NEEDS_ID)
    idv mid;
#endif
} materials;

/* material row `row` for the LANES pixels from source `src` (a compile-time constant: the
 * host passes each *_SRC as a literal; the other branches fold away), per-pixel plane
 * `pix_plane` */
static inline realv field(const materials *m, const int src, int row, int pix_plane) {
    if (src == SRC_PIXEL)
        return VLOAD(m->pixel + pix_plane * m->plane, m->g);
#if defined(NEEDS_ID)
    if (src == SRC_TABLE)
        return GATHER((m->table + row * m->n_materials), m->mid);
#endif
    return (realv)(m->table[row * m->n_materials]);
}

#include "lighting.h"

#if defined(TILE_LOCAL)
/* an int whose order is the order of the (finite) floats: local atomic_min/max on floats */
static inline int ordered_int(float f) {
    const int i = as_int(f);
    return i ^ ((i >> 31) & 0x7fffffff);
}
static inline float from_ordered_int(int i) { return as_float(i ^ ((i >> 31) & 0x7fffffff)); }
#endif


#if defined(HAS_SHADOWS)
#include "shadow.h"
#endif

/* The parts of `shade` below run once per work-item and are called once each: always inlined
 * (a call would pass the pixels' vectors through memory, and PoCL 3.0 may keep one out of
 * line once it holds a call). */
#define PART static inline __attribute__((always_inline))

/* Load and normalise a work-item's position, normal and view (pixels q, all but n). Filled
 * through a pointer, not returned: an inlined struct return (sret) leaves
 * llvm.experimental.noalias.scope.decl calls that Oclgrind cannot run. */
PART void load_pixels(pixels *qp, __global const shade_uniforms *u, int g,
                      __global const real *position, __global const real *normal,
                      __global const real *view) {
    const int plane = u->plane;
    pixels q;
    q.px = VLOAD(position, g);
    q.py = VLOAD(position + plane, g);
    q.pz = VLOAD(position + 2 * plane, g);
#if defined(EB_ATT)
    q.pn = sqrt(q.px * q.px + q.py * q.py + q.pz * q.pz);   /* once a pixel: a built-in */
#endif

    /* N: robust normalise. The host pre-scales normals by a power of two so that |N|^2 neither
     * under- nor overflows; a zero normal stays zero (no light reaches it). */
    realv nx = VLOAD(normal, g), ny = VLOAD(normal + plane, g), nz = VLOAD(normal + 2 * plane, g);
    {
        realv n2 = nx * nx + ny * ny + nz * nz;
        realv inv = WHERE(n2 > R(0), RSQRT_PIXEL(n2), R(0));
        nx *= inv; ny *= inv; nz *= inv;
    }
#if defined(VIEW_PER_PIXEL)
    realv vx = VLOAD(view, g), vy = VLOAD(view + plane, g), vz = VLOAD(view + 2 * plane, g);
#else
    /* camera position relative to the host's origin (0 with the default origin = camera) */
    realv vx = u->camera[0] - q.px, vy = u->camera[1] - q.py, vz = u->camera[2] - q.pz;
#endif
    {
        realv v2 = vx * vx + vy * vy + vz * vz;
        realv inv = WHERE(v2 > R(0), RSQRT_PIXEL(v2), R(0));
        vx *= inv; vy *= inv; vz *= inv;
    }
#if defined(VIEW_ZERO)
    /* V = 0 (the camera at the point, or a zero view vector; the upload's check sets
     * VIEW_ZERO where a valid pixel has one): no view direction, no specular. The classic
     * base then reads N.V = -2 (R.V = -4 N.L and N.L + N.V < 0 for every lit light, so POS
     * gives base 0) and HIGH_N reads V = NaN (spec_end, float64: spec_mid, maps NaN to 0):
     * S = 0 (1 for n = 0, as 0^0); nothing is added to the light loops (diffuse and the
     * attenuations never read V). */
    const intv has_view = (vx != R(0)) | (vy != R(0)) | (vz != R(0));
#if defined(HIGH_N)
    vx = WHERE(has_view, vx, (realv)(R(NAN)));
    vy = WHERE(has_view, vy, (realv)(R(NAN)));
    vz = WHERE(has_view, vz, (realv)(R(NAN)));
#endif
#endif
    q.nx = nx; q.ny = ny; q.nz = nz;
    q.vx = vx; q.vy = vy; q.vz = vz;
#if defined(VIEW_ZERO)
    q.ndv = WHERE(has_view, nx * vx + ny * vy + nz * vz, (realv)(R(-2)));
#else
    q.ndv = nx * vx + ny * vy + nz * vz;
#endif
#if defined(MODEL_PHONG)
    q.rx = R(2) * q.ndv * nx - vx; q.ry = R(2) * q.ndv * ny - vy; q.rz = R(2) * q.ndv * nz - vz;
#endif
    *qp = q;
}

#if defined(HAS_RANGED) && defined(TILED) && LANES == 1
/* The ranged lights of a work-item's pixel from the tile lists (gpu target): its tile's list,
 * or every ranged light where it overflowed */
PART void sum_ranged_tiled(sums *total, const pixels *q, __global const shade_uniforms *u,
                           int g, __global const real *rl, __global const int *tile_count,
                           __global const int *tile_list) {
    if (u->n_ranged > 0 && g < u->npix) {
        const int y = g / u->width, x = g - y * u->width;
        const tile_span s = tile_lookup(tile_count, tile_list,
                                        (y / u->tile_h) * u->tiles_x + x / u->tile_w,
                                        u->tile_capacity, u->n_ranged);
        SUM_LIGHTS(total, s.count, k, ranged_light(&b, q, rl, u->n_ranged,
                                                   s.use_list ? s.list[k] : k, 0, R(0)))
    }
}
#elif defined(HAS_RANGED) && defined(TILED)
/* The ranged lights of a work-item's LANES pixels from the tile lists (cpu target). The
 * pixels split into segments of consecutive lanes in one tile (same row, same tile column):
 * one segment when the tile width is a multiple of LANES and so is the image width; two for
 * 8-wide tiles; more where a row ends inside the group. Each segment loops over its tile's
 * list with the other lanes masked. */
PART void sum_ranged_tiled(sums *total, const pixels *q, __global const shade_uniforms *u,
                           int g, __global const real *rl, __global const int *tile_count,
                           __global const int *tile_list) {
    const int n_ranged = u->n_ranged, width = u->width;
#if LANES == 16
    const intv lane_id = (intv)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
#else
    const int8 lane_id = (int8)(0, 1, 2, 3, 4, 5, 6, 7);
#endif
    const int p0 = g * LANES;
    /* n_ranged = 0: a launch of a split frame without ranged lights (no lists were built) */
    for (int l0 = 0; n_ranged > 0 && l0 < LANES && p0 + l0 < u->npix; ) {
        const int p = p0 + l0, y = p / width, x = p - y * width;
        const int tx = x / u->tile_w, ty = y / u->tile_h;
        const int xe = (tx + 1) * u->tile_w < width ? (tx + 1) * u->tile_w : width;
        const int l1 = l0 + (xe - x) < LANES ? l0 + (xe - x) : LANES;
        const tile_span s = tile_lookup(tile_count, tile_list, ty * u->tiles_x + tx,
                                        u->tile_capacity, n_ranged);
        const realv lane_off = WHERE(INT_MASK((lane_id >= l0) & (lane_id < l1)), R(0),
                                     (realv)(R(NAN)));
        if (s.use_list && l0 == 0 && l1 == LANES) {
            /* the hot path: the whole group in one tile, its list, no lane mask
             * (SUM_RANGED_LIST: software-pipelined on AVX-512) */
            SUM_RANGED_LIST(total, q, rl, s.list, s.count, n_ranged);
        } else {
            SUM_LIGHTS(total, s.count, k,
                       ranged_light(&b, q, rl, n_ranged, s.use_list ? s.list[k] : k, 1,
                                    lane_off))
        }
        l0 = l1;
    }
}
#endif

#if defined(TILE_LOCAL)
/* The tile's light list, built in local memory by all its work-items (Andersson 2009,
 * "Parallel graphics in Frostbite"; Harada et al. 2012, Forward+): the box of the tile's
 * valid pixels by local atomics on order-preserving integer images of the coordinates, then
 * each work-item tests every lsize-th light's bounding sphere against it (the sphere-box test
 * of kernels/cull.cl, on the host's inflated spheres). A tile with more than tile_capacity
 * (<= TILE_LIST_LOCAL) lights keeps its true count and is shaded with every ranged light
 * (brute force, never a drop); the counts go to tile_count for CullingStats. Every work-item
 * of the group calls it (barriers). */
PART tile_span build_local_list(__global const shade_uniforms *u, const pixels *q, int lid,
                                int tile, int valid, __global const real *spheres,
                                __global int *tile_count, __global int *tile_valid,
                                __local int *box, __local int *n_hit, __local int *n_valid,
                                __local int *list) {
    const int lsize = u->tile_w * u->tile_h, n_spheres = u->n_spheres;
    if (lid == 0) {
        box[0] = box[1] = box[2] = INT_MAX;
        box[3] = box[4] = box[5] = INT_MIN;
        *n_hit = 0; *n_valid = 0;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    if (valid) {
        atomic_inc(n_valid);
        atomic_min(&box[0], ordered_int((float)q->px)); atomic_max(&box[3], ordered_int((float)q->px));
        atomic_min(&box[1], ordered_int((float)q->py)); atomic_max(&box[4], ordered_int((float)q->py));
        atomic_min(&box[2], ordered_int((float)q->pz)); atomic_max(&box[5], ordered_int((float)q->pz));
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    if (*n_valid > 0) {
        const real lox = from_ordered_int(box[0]), loy = from_ordered_int(box[1]);
        const real loz = from_ordered_int(box[2]), hix = from_ordered_int(box[3]);
        const real hiy = from_ordered_int(box[4]), hiz = from_ordered_int(box[5]);
        for (int k = lid; k < n_spheres; k += lsize) {
            const real cx = spheres[k], cy = spheres[n_spheres + k];
            const real cz = spheres[2 * n_spheres + k], r2 = spheres[3 * n_spheres + k];
            const real ax = fmax(fmax(lox - cx, cx - hix), R(0));
            const real ay = fmax(fmax(loy - cy, cy - hiy), R(0));
            const real az = fmax(fmax(loz - cz, cz - hiz), R(0));
            if (ax * ax + ay * ay + az * az <= r2) {
                const int at = atomic_inc(n_hit);
                if (at < u->tile_capacity) list[at] = k;
            }
        }
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    const int cnt = *n_hit;
    if (lid == 0) {
        tile_count[tile] = cnt;
        tile_valid[tile] = *n_valid;
    }
    return tile_span_of(cnt, u->tile_capacity, u->n_ranged, 0);
}
#endif

#if defined(HAS_SPECULAR)
/* The specular sums' factor: c(n) (ENERGY_CONSERVING), else 1 */
PART realv spec_scale(const materials *mat, const pixels *q) {
    const realv n = q->n;
#if defined(ENERGY_CONSERVING) && (N_SRC == SRC_PIXEL)
    /* c(n) per pixel: outside the light loop, so built-ins are fine here */
#if defined(MODEL_PHONG)
    return (n + R(2)) * RC(0.159154943091895335769);
#else
    return (n + R(2)) * (n + R(4)) * RC(0.0397887357729738339423) / (exp2(RC(-0.5) * n) + n);
#endif
#elif defined(ENERGY_CONSERVING)
    return field(mat, N_SRC, MAT_NORM, 0);
#else
    return (realv)(R(1));
#endif
}
#endif

/* The colour of the work-item's pixels from the light sums and the material: ambient (unless
 * accumulating), diffuse, specular. */
PART void combine(__global const shade_uniforms *u, const materials *mat, const sums *total,
                  const pixels *q, int g, __global const real *ambient_light,
                  realv *cr_out, realv *cg_out, realv *cb_out, realv *spec_max) {
    const realv dr = total->dr, dg = total->dg, db = total->db;
    const realv sr = total->sr, sg = total->sg, sb = total->sb;
    const int accumulate = u->accumulate;
#if defined(AMBIENT_PER_PIXEL)
    const int plane = u->plane;
    const realv iar = VLOAD(ambient_light, g), iag = VLOAD(ambient_light + plane, g);
    const realv iab = VLOAD(ambient_light + 2 * plane, g);
#else
    const realv iar = (realv)(u->ambient[0]), iag = (realv)(u->ambient[1]);
    const realv iab = (realv)(u->ambient[2]);
#endif
    /* accumulate (a later launch of a frame whose lights are split across launches, see
     * pyphongcl/passes/shading.py): only this launch's lights, added to out; the first launch
     * wrote the ambient term and the background */
    realv cr = R(0), cg = R(0), cb = R(0);
    if (!accumulate) {
        cr = iar * field(mat, KA_SRC, MAT_KA + 0, OFF_KA);
        cg = iag * field(mat, KA_SRC, MAT_KA + 1, OFF_KA + 1);
        cb = iab * field(mat, KA_SRC, MAT_KA + 2, OFF_KA + 2);
    }
#if defined(HAS_DIFFUSE)
#if defined(ENERGY_CONSERVING)
    const real dscale = RC(0.318309886183790671538);   /* Lambert BRDF kd / pi */
#else
    const real dscale = R(1);
#endif
    cr += dscale * field(mat, KD_SRC, MAT_KD + 0, OFF_KD) * dr;
    cg += dscale * field(mat, KD_SRC, MAT_KD + 1, OFF_KD + 1) * dg;
    cb += dscale * field(mat, KD_SRC, MAT_KD + 2, OFF_KD + 2) * db;
#endif
#if defined(HAS_SPECULAR)
    const realv sscale = spec_scale(mat, q);
    cr += sscale * field(mat, KS_SRC, MAT_KS + 0, OFF_KS) * sr;
    cg += sscale * field(mat, KS_SRC, MAT_KS + 1, OFF_KS + 1) * sg;
    cb += sscale * field(mat, KS_SRC, MAT_KS + 2, OFF_KS + 2) * sb;
#if defined(ERROR_BOUND)
    /* pixel_bound's exponent term is the largest of these times f(kmax): computed here,
     * where ks is loaded (a table lookup is a gather, ~50 instructions a channel on AVX2).
     * The sums above stay the plain build's expressions: its image, bit for bit. */
    const realv spr = sscale * field(mat, KS_SRC, MAT_KS + 0, OFF_KS) * sr;
    const realv spg = sscale * field(mat, KS_SRC, MAT_KS + 1, OFF_KS + 1) * sg;
    const realv spb = sscale * field(mat, KS_SRC, MAT_KS + 2, OFF_KS + 2) * sb;
    const realv sm = WHERE(spr > spg, spr, spg);
    *spec_max = WHERE(sm > spb, sm, spb);
#else
    *spec_max = R(0);
#endif
#else
    *spec_max = R(0);
#endif
    *cr_out = cr; *cg_out = cg; *cb_out = cb;
}

/* Store the rgb of LANES pixels, interleaved: out is (pixels, 3), row-major */
PART void store(__global real *out, int g, int accumulate, realv cr, realv cg, realv cb) {
#if LANES == 16
    realv o0 = (realv)(cr.s0, cg.s0, cb.s0, cr.s1, cg.s1, cb.s1, cr.s2, cg.s2, cb.s2,
                       cr.s3, cg.s3, cb.s3, cr.s4, cg.s4, cb.s4, cr.s5);
    realv o1 = (realv)(cg.s5, cb.s5, cr.s6, cg.s6, cb.s6, cr.s7, cg.s7, cb.s7,
                       cr.s8, cg.s8, cb.s8, cr.s9, cg.s9, cb.s9, cr.sa, cg.sa);
    realv o2 = (realv)(cb.sa, cr.sb, cg.sb, cb.sb, cr.sc, cg.sc, cb.sc, cr.sd,
                       cg.sd, cb.sd, cr.se, cg.se, cb.se, cr.sf, cg.sf, cb.sf);
#elif LANES == 8
    realv o0 = (realv)(cr.s0, cg.s0, cb.s0, cr.s1, cg.s1, cb.s1, cr.s2, cg.s2);
    realv o1 = (realv)(cb.s2, cr.s3, cg.s3, cb.s3, cr.s4, cg.s4, cb.s4, cr.s5);
    realv o2 = (realv)(cg.s5, cb.s5, cr.s6, cg.s6, cb.s6, cr.s7, cg.s7, cb.s7);
#else
    realv o0 = cr, o1 = cg, o2 = cb;
#endif
#if defined(OUTPUT_ENCODED)
    /* half or 8-bit (kernels/output.h): a frame in one launch only (accumulate is 0; split
     * frames are shaded in float and encoded by kernels/encode.cl) */
    STORE_ENCODED(out, g, o0, o1, o2);
#else
    if (accumulate) {
        o0 += VLOAD(out, 3 * g); o1 += VLOAD(out, 3 * g + 1); o2 += VLOAD(out, 3 * g + 2);
    }
    VSTORE(out, 3 * g, o0);
    VSTORE(out, 3 * g + 1, o1);
    VSTORE(out, 3 * g + 2, o2);
#endif
}

#if defined(ERROR_BOUND)
/* The pixels' error bound (kernels/bound.h) from their colour (cr, cg, cb: ambient included),
 * the exponent term's sum and the lights looped over */
PART realv pixel_bound(__global const shade_uniforms *u, const materials *mat, const sums *total,
                       const pixels *q, realv cr, realv cg, realv cb, realv spec_max) {
    realv v = WHERE(cr > cg, cr, cg);
    v = WHERE(v > cb, v, cb);
    v = v * (R(1) + R(2) * EB_RTOL);   /* the true value from the computed one */
    const int k = u->n_point + u->n_dir + u->n_ranged + u->n_shadow;
    const int block = LIGHT_BLOCK > 0 && LIGHT_BLOCK < k ? LIGHT_BLOCK : (k > 0 ? k : 1);
    real sum_ulps = R(block + k / block + 2);   /* blocked summation, and the combine */
#if defined(OUTPUT_HALF)
    sum_ulps += RC(0.00048828125) / EB_U;    /* the half store: 2^-11 relative */
#elif defined(OUTPUT_FLOAT32)
    sum_ulps += RC(5.9604644775390625e-8) / EB_U;   /* the float32 store: 2^-24 relative */
#endif
    realv e = EB_ATOL + (EB_RTOL + sum_ulps * EB_U) * v;
#if defined(HAS_SPECULAR)
#if defined(HIGH_N) || defined(EB_ATT)
    const realv ksr = field(mat, KS_SRC, MAT_KS + 0, OFF_KS);
    const realv ksg = field(mat, KS_SRC, MAT_KS + 1, OFF_KS + 1);
    const realv ksb = field(mat, KS_SRC, MAT_KS + 2, OFF_KS + 2);
#endif
    /* kappa's cap (bound.h) */
    const realv kmax = WHERE(total->kmax < RC(1.152921504606846976e18), total->kmax,
                             RC(1.152921504606846976e18));
#if defined(HIGH_N)
    const realv er = ksr * total->ebr, eg = ksg * total->ebg, eb = ksb * total->ebb;
    realv se = WHERE(er > eg, er, eg);
    se = spec_scale(mat, q) * WHERE(se > eb, se, eb);
#else
    /* the exponent term's sums are at most the specular sums times f(kmax) (bound.h): per
     * channel c(n) ks times them is combine's specular term */
    const realv se = spec_max;
#endif
#if defined(MODEL_PHONG)
    const realv rel = EB_N_RTOL;   /* kappa = 1 */
#else
    const realv rel = kmax * (EB_N_RTOL + EB_KAPPA2 * kmax) - EB_KAPPA2;   /* f(kmax) */
#endif
#if defined(SHININESS_INT)
    const realv n = (realv)(R(SHININESS_INT));
#else
    const realv n = q->n;
#endif
#if defined(HIGH_N)
    const realv term = sqrt(n) * EB_SQRT_N_RTOL;
    const realv inflate = (R(1) + R(2) * EB_RTOL) * kmax;
#else
    const realv term = n;
    /* S_k computed stands for the true one: its relative error is n rel */
    const realv inflate = (R(1) + R(2) * EB_RTOL) * (R(1) + R(2) * n * rel) * rel;
#endif
    e += term * inflate * se;
#endif
#if defined(EB_ATT)
    /* the attenuation's error (kernels/bound.h): kd N.L + c(n) ks S <= max(kd, c(n) ks)
     * (N.L + S) per channel; the exponent term was summed with the computed att, so S's own
     * error on att's error is added as its relative figure (classic: n rel, HIGH_N: the
     * complement's sqrt(n) term on S <= 1) */
#if defined(HAS_DIFFUSE) && defined(ENERGY_CONSERVING)
    const real ascale = RC(0.318309886183790671538);
#else
    const real ascale = R(1);
#endif
    realv ar = R(0), ag = R(0), ab = R(0);
#if defined(HAS_DIFFUSE)
    ar = ascale * field(mat, KD_SRC, MAT_KD + 0, OFF_KD);
    ag = ascale * field(mat, KD_SRC, MAT_KD + 1, OFF_KD + 1);
    ab = ascale * field(mat, KD_SRC, MAT_KD + 2, OFF_KD + 2);
#endif
    realv ainf = (realv)(R(1) + R(2) * EB_RTOL);
#if defined(HAS_SPECULAR)
    const realv sc = spec_scale(mat, q);
    ar = WHERE(ar > sc * ksr, ar, sc * ksr);
    ag = WHERE(ag > sc * ksg, ag, sc * ksg);
    ab = WHERE(ab > sc * ksb, ab, sc * ksb);
#if defined(HIGH_N)
    ainf *= R(1) + sqrt(n) * EB_SQRT_N_RTOL * kmax;
#else
    ainf *= R(1) + R(2) * n * rel;
#endif
#endif
    ar *= total->ear; ag *= total->eag; ab *= total->eab;
    realv ae = WHERE(ar > ag, ar, ag);
    ae = WHERE(ae > ab, ae, ab);
    e += ainf * ae;
#endif
    return e;
}

/* The bound plane (plane float32 values) follows the image (3 planes) in out */
#if defined(PRECISION_FLOAT64) && !defined(OUTPUT_FLOAT32)
#define BOUND_PLANE(out, plane) ((__global float *)((out) + 3 * (plane)))
#else
#define BOUND_PLANE(out, plane) ((__global float *)(out) + 3 * (plane))
#endif

/* Store the bound of LANES pixels (float32 planar, rounded up from a double bound); returns
 * what it stored (with accumulate, the sum) */
#if LANES == 1
#define BOUNDV float
#elif LANES == 8
#define BOUNDV float8
#else
#define BOUNDV float16
#endif
PART BOUNDV store_bound(__global float *bound, int g, int accumulate, realv e) {
#if defined(PRECISION_FLOAT64)
    e *= RC(1.0000002);
#endif
#if LANES == 1
    float f = (float)e;
    if (accumulate) f += bound[g];
    bound[g] = f;
#elif LANES == 8
    float8 f = convert_float8(e);
    if (accumulate) f += vload8(g, bound);
    vstore8(f, g, bound);
#else
    float16 f = e;
    if (accumulate) f += vload16(g, bound);
    vstore16(f, g, bound);
#endif
    return f;
}

/* The bound's tile maxima (pyphongcl/passes/bound.py), tiles_x a row of tile_w x tile_h
 * pixels, after the plane: each work-item raises those of the tiles its pixels lie in to its
 * largest stored bound there, one atomic_max per run of its lanes in one tile (16 lanes
 * span one tile, or two at a tile's or the row's end; the index divisions happen only
 * there). Non-negative floats order as their bits do; NaN (never expected) counts as
 * unbounded: inf. The host zeroes the maxima before the frame's first launch; a split
 * frame's later launches raise them with the sums so far (bounds only grow), so the last
 * leaves the frame's. Done here, not in a pass of its own: that pass cost 0.3-0.45 ms a frame
 * on PoCL (its launch, fill and wait), 6-8% of a 480x300 frame. */
PART void raise_tile_maxima(__global const float *bound, __global const shade_uniforms *u,
                            int g, BOUNDV f) {
    __global int *tile_max = (__global int *)(bound + u->plane) + u->tile_region;
    const int width = u->width, tw = u->tile_w, p0 = g * LANES;
    const int p1 = p0 + LANES < u->npix ? p0 + LANES : u->npix;   /* padding lanes: none */
    int y = p0 / width, x = p0 - y * width;
    int t = (y / u->tile_h) * u->tiles_x + x / tw;
    int x_end = (x / tw + 1) * tw < width ? (x / tw + 1) * tw : width;
#if LANES > 1
    if (x + LANES <= x_end && p1 - p0 == LANES) {
        /* the common case, every lane in one tile: a vector max (NaN as inf) */
        f = WHERE(f == f, f, INFINITY);
#if LANES == 16
        const float8 m8 = WHERE(f.lo > f.hi, f.lo, f.hi);
#else
        const float8 m8 = f;
#endif
        const float4 m4 = WHERE(m8.lo > m8.hi, m8.lo, m8.hi);
        const float2 m2 = WHERE(m4.lo > m4.hi, m4.lo, m4.hi);
        const float m = m2.x > m2.y ? m2.x : m2.y;
        /* `^ (npix >> 31)`: an XOR with 0 the compiler cannot prove zero, as in
         * kernels/raster/visibility.cl (Mesa rusticl drops an atomic_min of a computed
         * value without it) */
        atomic_max(&tile_max[t], as_int(m) ^ (u->npix >> 31));
        return;
    }
#endif
    (void)f;
    float m = 0.0f;
    for (int p = p0; p < p1; ++p, ++x) {
        if (x == x_end) {   /* the next tile of this row, or of the next row */
            atomic_max(&tile_max[t], as_int(m) ^ (u->npix >> 31));
            m = 0.0f;
            if (x == width) { x = 0; ++y; }
            t = (y / u->tile_h) * u->tiles_x + x / tw;
            x_end = (x / tw + 1) * tw < width ? (x / tw + 1) * tw : width;
        }
        const float b = bound[p];
        m = (b > m) ? b : ((b == b) ? m : INFINITY);
    }
    if (p1 > p0)
        atomic_max(&tile_max[t], as_int(m) ^ (u->npix >> 31));
}
#endif

#if defined(SELECT_TILES)
/* the first work-item (TILE_LOCAL: tile) of a launch over the rows of the tiles it may
 * select (where the host knows them) */
#define FIRST_ITEM (u->select_first)

/* Whether a tile that work-item g's pixels lie in has its maximum in the region the pass
 * before raised (tile_max: select_region's; that pass has finished, the queue is in order)
 * above select_above, as int bits (non-negative floats order as their bits; NaN was stored as
 * inf, above any). One test per tile its lanes span (one, or two at a tile's or the row's end).
 * A tile the pass before did not re-shade is above in the host's merge (passes/bound.py merge)
 * exactly where that pass's maximum is (its own was not), so the pass's region alone decides.
 * Selecting on the device lets auto launch its re-shading passes right after the first,
 * with no host read between: a read, a work-group list and its upload cost 0.4 ms a pass on
 * PoCL, 7% of a 480x300 frame. */
PART int tiles_over(__global const int *tile_max, __global const shade_uniforms *u, int g) {
    const int width = u->width, tw = u->tile_w, p0 = g * LANES;
    const int p1 = p0 + LANES < u->npix ? p0 + LANES : u->npix;
    int y = p0 / width, x = p0 - y * width;
    for (int p = p0; p < p1;) {
        if (tile_max[(y / u->tile_h) * u->tiles_x + x / tw] > u->select_above)
            return 1;
        const int x_end = (x / tw + 1) * tw < width ? (x / tw + 1) * tw : width;
        p += x_end - x;   /* the next tile of this row, or the next row's first */
        x = x_end;
        if (x == width) { x = 0; ++y; }
    }
    return 0;
}
/* the maxima a SELECT_TILES launch selects by */
#define TILE_MAXIMA(out, u) \
    ((__global const int *)(BOUND_PLANE(out, (u)->plane) + (u)->plane) + (u)->select_region)
#else
#define FIRST_ITEM 0
#endif

__kernel void shade(__global const shade_uniforms *uniforms,
                    __global const real *position, __global const real *normal,
                    __global const real *view, __global const int *material_id,
                    __global const real *pixel_material, __global const real *ambient_light,
                    __global real *out, LIGHT_MEM const real *lights,
                    __global const real *scene, __global int *tile_count,
                    __global const int *tile_list, __global const real *spheres,
                    __global int *tile_valid, __global const int *shadow_faces_i,
                    __global const float *shadow_depth)
{
    /* the record is read through its pointer, not copied: a private copy kept its colours
     * live across the light loops (more spills in the loop on AVX2) */
    __global const shade_uniforms *u = uniforms;
#if defined(TILE_LOCAL)
    /* gpu target, tiled: one work-group per tile (tile_w x tile_h work-items, one pixel
     * each); every work-item reaches the barriers of build_local_list, those outside the
     * image too */
    __local int box[6], n_hit, n_valid;      /* the tile's box, list length, valid pixels */
    __local int list[TILE_LIST_LOCAL];       /* the tile's light list */
    const int lid = get_local_id(0), tile = get_group_id(0) + FIRST_ITEM;
#if defined(SELECT_TILES)
    /* the same for every work-item of the group: it leaves before the barriers together */
    if (TILE_MAXIMA(out, u)[tile] <= u->select_above)
        return;
#endif
    const int x = (tile % u->tiles_x) * u->tile_w + lid % u->tile_w;
    const int y = (tile / u->tiles_x) * u->tile_h + lid / u->tile_w;
    const int inside = x < u->width && y < u->height;
    const int g = inside ? y * u->width + x : 0;
#else
    const int g = get_global_id(0) + FIRST_ITEM;
    if (g >= u->n_groups) return;
#if defined(SELECT_TILES)
    if (!tiles_over(TILE_MAXIMA(out, u), u, g)) return;
#endif
#endif
    /* the tables (layout.py): unranged lights point then directional; the scene's materials,
     * ranged lights, shadowed lights and their faces */
    LIGHT_MEM const real *point_lights = lights;
    LIGHT_MEM const real *dir_lights = lights + PL_ROWS * u->n_point;
    __global const real *material_table = scene;
    __global const real *ranged_lights = material_table + MAT_ROWS * u->n_materials;
    __global const real *shadow_lights = ranged_lights + RL_ROWS * u->n_ranged;
    __global const real *shadow_faces = shadow_lights + SL_ROWS * u->n_shadow;

    pixels q;
    load_pixels(&q, u, g, position, normal, view);
#if defined(NEEDS_ID)
    const idv id = ID_LOAD(material_id, g);
#endif
    materials mat;
    mat.table = material_table; mat.n_materials = u->n_materials;
    mat.pixel = pixel_material; mat.plane = u->plane; mat.g = g;
#if defined(NEEDS_ID)
    mat.mid = WHERE(id >= 0, id, 0);
#endif
#if defined(HAS_SPECULAR) && !defined(SHININESS_INT)
    q.n = field(&mat, N_SRC, MAT_N, OFF_N);
#else
    q.n = (realv)(R(0));
#endif

    /* A group of LANES pixels that are all background skips the light loops (its colour is
     * the background either way): a sky costs a load and a store per pixel, no lights. */
#if defined(HAS_BACKGROUND)
    const int any_shaded = ANY(INT_MASK(id >= 0));
#else
    const int any_shaded = 1;
#endif
    const int n_point = any_shaded ? u->n_point : 0, n_dir = any_shaded ? u->n_dir : 0;
    sums total = sums_zero();
#if defined(HAS_POINT)
    SUM_UNRANGED(&total, &q, n_point, point_dir, point_lights, u->n_point)
#endif
#if defined(HAS_RANGED)
#if defined(TILE_LOCAL)
#if defined(NEEDS_ID)
    const int valid = inside && id >= 0;
#else
    const int valid = inside;
#endif
    {
        const tile_span s = build_local_list(u, &q, lid, tile, valid, spheres, tile_count,
                                             tile_valid, box, &n_hit, &n_valid, list);
        if (any_shaded && valid)
            SUM_LIGHTS(&total, s.count, k, ranged_light(&b, &q, ranged_lights, u->n_ranged,
                                                        s.use_list ? list[k] : k, 0, R(0)))
    }
#elif defined(TILED)
    if (any_shaded)   /* kernels/cull.cl's lists */
        sum_ranged_tiled(&total, &q, u, g, ranged_lights, tile_count, tile_list);
#else
    const int n_ranged = any_shaded ? u->n_ranged : 0;
    SUM_BLOCKS(&total, n_ranged, k0, k1, ranged_span(&b, &q, ranged_lights, u->n_ranged, k0, k1))
#endif
#endif
#if defined(HAS_DIRECTIONAL)
    SUM_UNRANGED(&total, &q, n_dir, directional_dir, dir_lights, u->n_dir)
#endif
#if defined(HAS_SHADOWS)
    /* shadowed lights (kernels/shadow.h): a loop of their own, each light times its visibility */
    const int n_shadow = any_shaded ? u->n_shadow : 0;
    SUM_LIGHTS(&total, n_shadow, k, shadow_light(&b, &q, shadow_lights, u->n_shadow, k,
                                                 shadow_faces, u->n_shadow_faces,
                                                 shadow_faces_i, shadow_depth))
#endif

    realv cr, cg, cb;
    realv spec_max;   /* pixel_bound's (ERROR_BOUND) */
    combine(u, &mat, &total, &q, g, ambient_light, &cr, &cg, &cb, &spec_max);
#if defined(HAS_BACKGROUND)
    const intv shaded = INT_MASK(id >= 0);
    const real bgr = u->accumulate ? R(0) : u->background[0];
    const real bgg = u->accumulate ? R(0) : u->background[1];
    const real bgb = u->accumulate ? R(0) : u->background[2];
    cr = WHERE(shaded, cr, (realv)(bgr));
    cg = WHERE(shaded, cg, (realv)(bgg));
    cb = WHERE(shaded, cb, (realv)(bgb));
#endif
#if defined(ERROR_BOUND)
    realv e = pixel_bound(u, &mat, &total, &q, cr, cg, cb, spec_max);
#if defined(HAS_BACKGROUND)
    e = WHERE(shaded, e, EB_ATOL + EB_RTOL * (realv)(fmax(fmax(bgr, bgg), bgb)));
#endif
#endif
#if defined(TILE_LOCAL)
    if (!inside) return;
#endif
    store(out, g, u->accumulate, cr, cg, cb);
#if defined(ERROR_BOUND)
    raise_tile_maxima(BOUND_PLANE(out, u->plane), u, g,
                      store_bound(BOUND_PLANE(out, u->plane), g, u->accumulate, e));
#endif
}
