/* Deferred Phong / Blinn-Phong shading of a planar G-buffer with many lights.
 *
 *   I = Ia*ka + sum_k Ik * (kd * max(N.L_k, 0) + ks * S_k),   S_k = 0 where N.L_k <= 0
 *   Phong:        S = max(R.V, 0)^n,  R.V = 2 (N.L)(N.V) - L.V          (Phong 1975)
 *   Blinn-Phong:  S = max(N.H, 0)^n,  N.H = (N.L + N.V) / |L + V|,
 *                 |L + V| = sqrt(2 + 2 L.V)                             (Blinn 1977)
 *   Energy conserving (ENERGY_CONSERVING): kd/pi * N.L and ks * c(n) * S * N.L, with
 *   c(n) = (n+2)/(2 pi) for Phong (Lewis 1994) and the exact Blinn-Phong factor
 *   (n+2)(n+4) / (8 pi (2^(-n/2) + n)) (Giesen 2009), computed per material by the host
 *   (pyphongcl/materials.py) or per pixel here.
 *
 * Parameters (all planar: plane c of a buffer starts at c * plane; plane is a multiple of LANES):
 *   position      3 planes, camera-relative (the host subtracts a float64 origin)
 *   normal        3 planes, any non-negative length (normalised here; 0 = unlit)
 *   view          3 planes toward the viewer (VIEW_PER_PIXEL), else V = normalize(-position)
 *   material_id   1 plane, -1 = background (NEEDS_ID)
 *   pixel_material planes ka(3) kd(3) ks(3) n(1), only those whose *_SRC is SRC_PIXEL, in order
 *   material_table 11 fields (ka rgb, kd rgb, ks rgb, n, c(n)) of n_materials entries each
 *   ambient_light 3 planes of per-pixel Ia (AMBIENT_PER_PIXEL)
 *   point_lights  6 planes of n_point: position xyz (camera-relative), intensity rgb
 *   dir_lights    6 planes of n_dir: unit vector toward the light xyz, intensity rgb
 *   uniforms      Ia rgb, background rgb, camera position rgb (in the shifted frame)
 *   out           interleaved rgb per pixel
 *   ranged_lights RANGED_PLANES planes of n_ranged (HAS_RANGED: ranged point and spot lights,
 *                 pyphongcl/lights.py RangedLights): position xyz, intensity rgb, r^2, linear
 *                 falloff a, b, inverse-square 1/r^4, invsq flag, 1/d_min^2, d_min^2, spot
 *                 axis xyz, cos(outer), 1/(cos(inner) - cos(outer))
 *   tile_count, tile_list   (TILED) per tile of tile_w x tile_h pixels, tiles_x per row: the
 *                 number of ranged lights that can reach it (kernels/cull.cl) and their indices
 *                 at tile_list[t * (tile_capacity + LIST_PAD) ..]; a count above tile_capacity is an
 *                 overflowed tile, shaded with every ranged light (brute force, never a drop)
 *   width, npix   image width and pixel count (TILED: pixel -> tile)
 * Unused buffers are bound to a 1-element dummy: the signature never changes between variants.
 *
 * Feature flags (pyphongcl/variants.py canonicalises them; one #if per choice):
 *   MODEL_PHONG | MODEL_BLINN; HAS_POINT, HAS_DIRECTIONAL; HAS_DIFFUSE, HAS_SPECULAR;
 *   KA_SRC, KD_SRC, KS_SRC, N_SRC in {SRC_CONST, SRC_TABLE, SRC_PIXEL}; SHININESS_INT (a
 *   compile-time integer exponent: repeated squaring); AMBIENT_PER_PIXEL; NEEDS_ID;
 *   HAS_BACKGROUND; VIEW_PER_PIXEL; ENERGY_CONSERVING; LIGHT_BLOCK (summation block length,
 *   0 = one block). Ranged lights: HAS_RANGED, RANGE_LINEAR, RANGE_INVSQ (falloff terms
 *   compiled in; "none" needs neither), HAS_SPOT; TILED (loop over the tile's light list
 *   instead of all ranged lights). Scenes without ranged lights compile exactly the kernel
 *   they did before ranges existed.
 */
#include "layout.h"
#include "common.h"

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

/* per-tile list stride: capacity + LIST_PAD (layout.h; kernels/cull.cl writes up to
 * LIST_PAD - 1 padding entries and a scratch slot past the capacity) */

#if LANES == 16
#define GATHER(t, id) ((realv)(t[id.s0], t[id.s1], t[id.s2], t[id.s3], t[id.s4], t[id.s5],   \
    t[id.s6], t[id.s7], t[id.s8], t[id.s9], t[id.sa], t[id.sb], t[id.sc], t[id.sd], t[id.se], \
    t[id.sf]))
typedef int16 idv;
#define ID_LOAD(ptr, g) (((__global const int16 *)(ptr))[g])
#else
#define GATHER(t, id) ((realv)(t[id.s0], t[id.s1], t[id.s2], t[id.s3], t[id.s4], t[id.s5],   \
    t[id.s6], t[id.s7]))
typedef int8 idv;
#define ID_LOAD(ptr, g) (((__global const int8 *)(ptr))[g])
#endif

/* One material field for the LANES pixels, by source: FIELD_0 a constant (material 0),
 * FIELD_1 a table lookup by id (background ids were clamped to 0), FIELD_2 a per-pixel plane.
 * The host passes each *_SRC as a literal digit, so FIELD pastes it into the macro name. */
#define FIELD_0(field, pix_plane) ((realv)(material_table[(field) * n_materials]))
#define FIELD_1(field, pix_plane) GATHER((material_table + (field) * n_materials), mid)
#define FIELD_2(field, pix_plane) VLOAD(pixel_material + (pix_plane) * plane, g)
#define FIELD_(SRC, field, pix_plane) FIELD_##SRC(field, pix_plane)
#define FIELD(SRC, field, pix_plane) FIELD_(SRC, field, pix_plane)

/* row `row` (layout.h PL_*, DL_*) of light k in the planar light arrays */
#define PL(row, k) point_lights[(row) * n_point + (k)]
#define DL(row, k) dir_lights[(row) * n_dir + (k)]

/* x^n for base x in [0, 1] */
#if defined(SHININESS_INT)
/* n is a compile-time integer 0..4096: binary powering, fully unrolled by the #if chain.
 * Exact up to one rounding per multiply (<= 13 squarings + 12 products). */
static inline realv spec_pow(realv x, realv unused) {
    realv r = (realv)(R(1));
    realv p = x;
#define POW_BIT(b) if ((SHININESS_INT >> (b)) & 1) r *= p; if ((SHININESS_INT >> ((b) + 1)) != 0) p *= p;
    POW_BIT(0) POW_BIT(1) POW_BIT(2) POW_BIT(3) POW_BIT(4) POW_BIT(5) POW_BIT(6)
    POW_BIT(7) POW_BIT(8) POW_BIT(9) POW_BIT(10) POW_BIT(11) POW_BIT(12)
#undef POW_BIT
    return r;
}
#elif defined(PRECISION_FLOAT64)
/* float64 with a non-integer exponent: built-in exp2/log2 (accurate; slow, out of line on
 * PoCL). Not pow(): PoCL 3.0 and 3.1 return inf for some lanes of pow(double8, double8) in
 * this loop. x == 0 is masked as in pow_poly: 0 for n > 0, 1 for n = 0. */
static inline realv spec_pow(realv x, realv n) {
    realv p = exp2(n * log2(x));
    return WHERE(x > R(0), p, WHERE(n > R(0), R(0), R(1)));
}
#else
static inline realv spec_pow(realv x, realv n) { return pow_poly(x, n); }
#endif

__kernel void shade(const int n_groups, const int plane,
                    __global const real *position, __global const real *normal,
                    __global const real *view, __global const int *material_id,
                    __global const real *pixel_material, __global const real *material_table,
                    const int n_materials, __global const real *ambient_light,
                    __global const real *point_lights, const int n_point,
                    __global const real *dir_lights, const int n_dir,
                    __global const real *uniforms, __global real *out,
                    __global const real *ranged_lights, const int n_ranged,
                    __global const int *tile_count, __global const int *tile_list,
                    const int tile_capacity, const int width, const int npix,
                    const int tile_w, const int tile_h, const int tiles_x)
{
    const int g = get_global_id(0);
    if (g >= n_groups) return;

    const realv px = VLOAD(position, g);
    const realv py = VLOAD(position + plane, g);
    const realv pz = VLOAD(position + 2 * plane, g);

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
    realv vx = uniforms[U_CAMERA] - px, vy = uniforms[U_CAMERA + 1] - py, vz = uniforms[U_CAMERA + 2] - pz;
#endif
    {
        realv v2 = vx * vx + vy * vy + vz * vz;
        realv inv = WHERE(v2 > R(0), RSQRT_PIXEL(v2), R(0));
        vx *= inv; vy *= inv; vz *= inv;
    }
    const realv ndv = nx * vx + ny * vy + nz * vz;

#if defined(NEEDS_ID)
    const idv id = ID_LOAD(material_id, g);
    const idv mid = WHERE(id >= 0, id, 0);
#endif

#if defined(HAS_SPECULAR) && !defined(SHININESS_INT)
    const realv n = FIELD(N_SRC, MAT_N, OFF_N);
#else
    const realv n = (realv)(R(0));
#endif

    realv dr = R(0), dg = R(0), db = R(0);   /* sum Ik * max(N.L, 0) */
    realv sr = R(0), sg = R(0), sb = R(0);   /* sum Ik * S_k (times N.L if energy conserving) */

    /* Accumulate one light given N.L and L.V (L unit length) into the block sums. NaN from
     * degenerate geometry (L = 0) fails the N.L > 0 test and is masked to an exact 0. N.L is
     * clamped to 1: a light closer than float precision can resolve (|L|^2 flushed to 0 while
     * L is not) gives an inf or huge N.L; clamped, its contribution stays within Ik*(kd + ks). */
#if defined(MODEL_PHONG)
#define SPEC_BASE(ndl, ldv) (R(2) * (ndl) * ndv - (ldv))
#else
    /* |L+V|^2 = 2 + 2 L.V clamped at 0: rounding can make it slightly negative near L = -V */
#define SPEC_BASE(ndl, ldv) (((ndl) + ndv) * RSQRT(POS(R(2) + R(2) * (ldv))))
#endif
#if defined(ENERGY_CONSERVING)
#define SPEC_WEIGHT(s, dif) ((s) * (dif))
#else
#define SPEC_WEIGHT(s, dif) (s)
#endif
#if defined(HAS_DIFFUSE)
#define ADD_DIFFUSE(ir, ig, ib, dif) bdr += (ir) * (dif); bdg += (ig) * (dif); bdb += (ib) * (dif);
#else
#define ADD_DIFFUSE(ir, ig, ib, dif)
#endif
#if defined(HAS_SPECULAR)
/* base clamped to [0, 1]: rounding can push R.V or N.H above 1, and S must never exceed 1 */
#define ADD_SPECULAR(ir, ig, ib, ndl, ldv, lit, dif)                                         \
    {                                                                                        \
        realv base = POS(SPEC_BASE(ndl, ldv));                                               \
        base = WHERE(base < R(1), base, R(1));                                               \
        realv s = WHERE(lit, SPEC_WEIGHT(spec_pow(base, n), dif), R(0));                     \
        bsr += (ir) * s; bsg += (ig) * s; bsb += (ib) * s;                                   \
    }
#else
#define ADD_SPECULAR(ir, ig, ib, ndl, ldv, lit, dif)
#endif
#define ADD_LIGHT(ir, ig, ib, ndl, ldv)                                                      \
    {                                                                                        \
        intv lit = (ndl) > R(0);                                                             \
        realv dif = WHERE(lit, WHERE((ndl) < R(1), (ndl), R(1)), R(0));                      \
        ADD_DIFFUSE(ir, ig, ib, dif)                                                         \
        ADD_SPECULAR(ir, ig, ib, ndl, ldv, lit, dif)                                         \
    }

    /* The same with an attenuation att (distance falloff x spot cone) and a range mask inr.
     * att multiplies inside the lit select, so a NaN att (d = 0 * inf at a light exactly on the
     * point, where N.L is NaN and lit is false anyway) never reaches the sums. In energy-
     * conserving mode the specular weight is the unattenuated N.L times att. */
#if defined(HAS_DIFFUSE)
#define ADD_DIFFUSE_ATT(ir, ig, ib, cl, lit, att)                                            \
    { realv difa = WHERE(lit, (cl) * (att), R(0));                                           \
      bdr += (ir) * difa; bdg += (ig) * difa; bdb += (ib) * difa; }
#else
#define ADD_DIFFUSE_ATT(ir, ig, ib, cl, lit, att)
#endif
#if defined(HAS_SPECULAR)
#define ADD_SPECULAR_ATT(ir, ig, ib, ndl, ldv, lit, cl, att)                                 \
    {                                                                                        \
        realv base = POS(SPEC_BASE(ndl, ldv));                                               \
        base = WHERE(base < R(1), base, R(1));                                               \
        realv s = WHERE(lit, SPEC_WEIGHT(spec_pow(base, n), cl) * (att), R(0));              \
        bsr += (ir) * s; bsg += (ig) * s; bsb += (ib) * s;                                   \
    }
#else
#define ADD_SPECULAR_ATT(ir, ig, ib, ndl, ldv, lit, cl, att)
#endif
#define ADD_LIGHT_ATT(ir, ig, ib, ndl, ldv, inr, att)                                        \
    {                                                                                        \
        intv lit = ((ndl) > R(0)) & (inr);                                                   \
        realv cl = WHERE((ndl) < R(1), (ndl), R(1));                                         \
        ADD_DIFFUSE_ATT(ir, ig, ib, cl, lit, att)                                            \
        ADD_SPECULAR_ATT(ir, ig, ib, ndl, ldv, lit, cl, att)                                 \
    }

    /* Blocked summation: lights are summed in blocks of LIGHT_BLOCK, each block's sum then
     * added to the total. The float32 rounding error of a sum of K positive terms drops from
     * ~K ulp (one long chain) to ~(LIGHT_BLOCK + K / LIGHT_BLOCK) ulp, at the cost of six
     * additions per block. LIGHT_BLOCK = 0 (the host's choice) means one block. */
#if LIGHT_BLOCK > 0
#define BLOCK_LEN LIGHT_BLOCK
#else
#define BLOCK_LEN 0x40000000
#endif
#define BLOCKS_BEGIN(count)                                                                  \
    for (int k0 = 0; k0 < (count); k0 += BLOCK_LEN) {                                        \
        const int k1 = ((count) - k0 < BLOCK_LEN) ? (count) : k0 + BLOCK_LEN;                \
        realv bdr = R(0), bdg = R(0), bdb = R(0), bsr = R(0), bsg = R(0), bsb = R(0);        \
        for (int k = k0; k < k1; ++k) {
#define BLOCKS_END                                                                           \
        }                                                                                    \
        dr += bdr; dg += bdg; db += bdb; sr += bsr; sg += bsg; sb += bsb;                    \
    }

    /* A group of LANES pixels that are all background skips the light loops (its colour is
     * the background either way): a sky costs a load and a store per pixel, no lights. */
#if defined(HAS_BACKGROUND)
    const int any_shaded = any(id >= 0);
    const int n_point_used = any_shaded ? n_point : 0, n_dir_used = any_shaded ? n_dir : 0;
#else
    const int n_point_used = n_point, n_dir_used = n_dir;
#endif

#if defined(HAS_POINT)
    BLOCKS_BEGIN(n_point_used)
        const real lx = PL(PL_POS, k), ly = PL(PL_POS + 1, k), lz = PL(PL_POS + 2, k);
        const realv ux = lx - px, uy = ly - py, uz = lz - pz;   /* unnormalised L */
        const realv inv = RSQRT(ux * ux + uy * uy + uz * uz);
        const realv ndl = (nx * ux + ny * uy + nz * uz) * inv;
        const realv ldv = (ux * vx + uy * vy + uz * vz) * inv;
        ADD_LIGHT(PL(PL_INTENSITY, k), PL(PL_INTENSITY + 1, k), PL(PL_INTENSITY + 2, k), ndl, ldv)
    BLOCKS_END
#endif
#if defined(HAS_RANGED)
    /* One ranged light k; LANE_OFF is added to d^2 before the range test (TILED: NaN on the
     * lanes outside the current tile segment, so the test fails and they get exactly nothing
     * from this list; not +inf, which would pass inf <= r^2 = inf for an unbounded spot).
     *   inr:  d^2 <= r^2, on d^2 itself (no rsqrt error): beyond the range exactly 0
     *   linear:  clamp(b - d a, 0, 1), d = d^2 * rsqrt(d^2)
     *   inverse-square:  saturate(1 - d^2 (d^2 / r^4))^2 * (d^2 > d_min^2 ? rsqrt(d^2)^2 :
     *                    1/d_min^2); d^2 (d^2 c4) cannot overflow to inf*0 for c4 = 0
     *                    (precision: rsqrt(d^2)^2 carries twice the rsqrt error, fast: 5e-6)
     *   spot:  t = clamp((cos_t - cos_o) * scale, 0, 1), t^2 (3 - 2t)  */
#define RL(row, k) ranged_lights[(row) * n_ranged + (k)]
#if defined(RANGE_LINEAR)
#define ATT_LINEAR(k)                                                                        \
        { realv t = RL(RL_LIN_B, k) - (d2 * inv) * RL(RL_LIN_A, k);                          \
          t = WHERE(t < R(1), t, R(1)); att = POS(t); }
#else
#define ATT_LINEAR(k)
#endif
#if defined(RANGE_INVSQ)
#define ATT_INVSQ(k)                                                                         \
        { realv w = POS(R(1) - d2 * (d2 * RL(RL_INV_R4, k)));                                \
          realv q = WHERE(d2 > RL(RL_DMIN2, k), inv * inv, (realv)(RL(RL_INV_DMIN2, k)));    \
          q = (RL(RL_INVSQ, k) != R(0)) ? q : (realv)(R(1));                                \
          att *= w * w * q; }
#else
#define ATT_INVSQ(k)
#endif
#if defined(HAS_SPOT)
#define ATT_SPOT(k)                                                                          \
        { realv ct = -(ux * RL(RL_AXIS, k) + uy * RL(RL_AXIS + 1, k) + uz * RL(RL_AXIS + 2, k)) * inv; \
          realv t = (ct - RL(RL_COS_OUTER, k)) * RL(RL_SPOT_SCALE, k);                      \
          t = POS(WHERE(t < R(1), t, R(1)));                                                 \
          att *= t * t * (R(3) - R(2) * t); }
#else
#define ATT_SPOT(k)
#endif
#define RANGED_LIGHT(k, LANE_OFF)                                                            \
    {                                                                                        \
        const realv ux = RL(RL_POS, k) - px, uy = RL(RL_POS + 1, k) - py, uz = RL(RL_POS + 2, k) - pz; \
        const realv d2 = ux * ux + uy * uy + uz * uz;                                        \
        const realv inv = RSQRT(d2);                                                         \
        const realv ndl = (nx * ux + ny * uy + nz * uz) * inv;                               \
        const realv ldv = (ux * vx + uy * vy + uz * vz) * inv;                               \
        const intv inr = (d2 LANE_OFF) <= RL(RL_R2, k);                                      \
        realv att = (realv)(R(1));                                                           \
        ATT_LINEAR(k) ATT_INVSQ(k) ATT_SPOT(k)                                               \
        ADD_LIGHT_ATT(RL(RL_INTENSITY, k), RL(RL_INTENSITY + 1, k), RL(RL_INTENSITY + 2, k),  \
                      ndl, ldv, inr, att)                                                \
    }
#if defined(HAS_BACKGROUND)
    const int ranged_used = any_shaded;
#else
    const int ranged_used = 1;
#endif
#if defined(TILED)
    /* The LANES pixels of this work-item split into segments of consecutive lanes in one
     * tile (same row, same tile column): one segment when the tile width is a multiple of
     * LANES and so is the image width; two for 8-wide tiles; more where a row ends inside
     * the group. Each segment loops over its tile's list with the other lanes masked. */
#if LANES == 16
    const intv lane_id = (intv)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
#else
    const int8 lane_id = (int8)(0, 1, 2, 3, 4, 5, 6, 7);
#endif
    const int p0 = g * LANES;
    for (int l0 = 0; ranged_used && l0 < LANES && p0 + l0 < npix; ) {
        const int p = p0 + l0, y = p / width, x = p - y * width;
        const int tx = x / tile_w, ty = y / tile_h;
        const int xe = (tx + 1) * tile_w < width ? (tx + 1) * tile_w : width;
        const int l1 = l0 + (xe - x) < LANES ? l0 + (xe - x) : LANES;
        const int t = ty * tiles_x + tx;
        const int cnt = tile_count[t];
        const int use_list = cnt <= tile_capacity;   /* else overflowed: every ranged light */
        const int count = use_list ? cnt : n_ranged;
        __global const int *lst = tile_list + t * (tile_capacity + LIST_PAD);
        const realv lane_off = WHERE(INT_MASK((lane_id >= l0) & (lane_id < l1)), R(0),
                                     (realv)(R(NAN)));
        if (use_list && l0 == 0 && l1 == LANES) {
            /* the hot path: the whole group in one tile, its list (no lane mask) */
            BLOCKS_BEGIN(count)
                const int kk = lst[k];
                RANGED_LIGHT(kk, )
            BLOCKS_END
        } else {
            BLOCKS_BEGIN(count)
                const int kk = use_list ? lst[k] : k;
                RANGED_LIGHT(kk, + lane_off)
            BLOCKS_END
        }
        l0 = l1;
    }
#else
    BLOCKS_BEGIN(ranged_used ? n_ranged : 0)
        RANGED_LIGHT(k, )
    BLOCKS_END
#endif
#endif
#if defined(HAS_DIRECTIONAL)
    BLOCKS_BEGIN(n_dir_used)
        const real lx = DL(DL_DIR, k), ly = DL(DL_DIR + 1, k), lz = DL(DL_DIR + 2, k);
        const realv ndl = nx * lx + ny * ly + nz * lz;
        const realv ldv = lx * vx + ly * vy + lz * vz;
        ADD_LIGHT(DL(DL_INTENSITY, k), DL(DL_INTENSITY + 1, k), DL(DL_INTENSITY + 2, k), ndl, ldv)
    BLOCKS_END
#endif

    /* ---- combine with the material ---- */
#if defined(AMBIENT_PER_PIXEL)
    const realv iar = VLOAD(ambient_light, g), iag = VLOAD(ambient_light + plane, g);
    const realv iab = VLOAD(ambient_light + 2 * plane, g);
#else
    const realv iar = (realv)(uniforms[U_AMBIENT]), iag = (realv)(uniforms[U_AMBIENT + 1]);
    const realv iab = (realv)(uniforms[U_AMBIENT + 2]);
#endif
    realv cr = iar * FIELD(KA_SRC, MAT_KA + 0, OFF_KA);
    realv cg = iag * FIELD(KA_SRC, MAT_KA + 1, OFF_KA + 1);
    realv cb = iab * FIELD(KA_SRC, MAT_KA + 2, OFF_KA + 2);
#if defined(HAS_DIFFUSE)
#if defined(ENERGY_CONSERVING)
    const real dscale = RC(0.318309886183790671538);   /* Lambert BRDF kd / pi */
#else
    const real dscale = R(1);
#endif
    cr += dscale * FIELD(KD_SRC, MAT_KD + 0, OFF_KD) * dr;
    cg += dscale * FIELD(KD_SRC, MAT_KD + 1, OFF_KD + 1) * dg;
    cb += dscale * FIELD(KD_SRC, MAT_KD + 2, OFF_KD + 2) * db;
#endif
#if defined(HAS_SPECULAR)
#if defined(ENERGY_CONSERVING) && (N_SRC == SRC_PIXEL)
    /* c(n) per pixel: outside the light loop, so built-ins are fine here */
#if defined(MODEL_PHONG)
    const realv sscale = (n + R(2)) * RC(0.159154943091895335769);
#else
    const realv sscale = (n + R(2)) * (n + R(4)) * RC(0.0397887357729738339423) / (exp2(RC(-0.5) * n) + n);
#endif
#elif defined(ENERGY_CONSERVING)
    const realv sscale = FIELD(N_SRC, MAT_NORM, 0);
#else
    const real sscale = R(1);
#endif
    cr += sscale * FIELD(KS_SRC, MAT_KS + 0, OFF_KS) * sr;
    cg += sscale * FIELD(KS_SRC, MAT_KS + 1, OFF_KS + 1) * sg;
    cb += sscale * FIELD(KS_SRC, MAT_KS + 2, OFF_KS + 2) * sb;
#endif
#if defined(HAS_BACKGROUND)
    const intv shaded = INT_MASK(id >= 0);
    cr = WHERE(shaded, cr, (realv)(uniforms[U_BACKGROUND + 0]));
    cg = WHERE(shaded, cg, (realv)(uniforms[U_BACKGROUND + 1]));
    cb = WHERE(shaded, cb, (realv)(uniforms[U_BACKGROUND + 2]));
#endif

    /* interleave rgb for LANES pixels into 3 vectors: out is (pixels, 3), row-major */
#if LANES == 16
    VSTORE(out, 3 * g, ((realv)(cr.s0, cg.s0, cb.s0, cr.s1, cg.s1, cb.s1, cr.s2, cg.s2, cb.s2,
                                cr.s3, cg.s3, cb.s3, cr.s4, cg.s4, cb.s4, cr.s5)));
    VSTORE(out, 3 * g + 1, ((realv)(cg.s5, cb.s5, cr.s6, cg.s6, cb.s6, cr.s7, cg.s7, cb.s7,
                                    cr.s8, cg.s8, cb.s8, cr.s9, cg.s9, cb.s9, cr.sa, cg.sa)));
    VSTORE(out, 3 * g + 2, ((realv)(cb.sa, cr.sb, cg.sb, cb.sb, cr.sc, cg.sc, cb.sc, cr.sd,
                                    cg.sd, cb.sd, cr.se, cg.se, cb.se, cr.sf, cg.sf, cb.sf)));
#else
    VSTORE(out, 3 * g, ((realv)(cr.s0, cg.s0, cb.s0, cr.s1, cg.s1, cb.s1, cr.s2, cg.s2)));
    VSTORE(out, 3 * g + 1, ((realv)(cb.s2, cr.s3, cg.s3, cb.s3, cr.s4, cg.s4, cb.s4, cr.s5)));
    VSTORE(out, 3 * g + 2, ((realv)(cg.s5, cb.s5, cr.s6, cg.s6, cb.s6, cr.s7, cg.s7, cb.s7)));
#endif
}
