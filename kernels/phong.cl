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
 *   out           interleaved rgb per pixel: real, or the OUTPUT_* format (kernels/output.h)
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
 *   they did before ranges existed. Output: OUTPUT_HALF | OUTPUT_SRGB8 | OUTPUT_LINEAR8
 *   (kernels/output.h; none for float), stored by the epilogue; never with accumulate.
 */
#include "layout.h"
#include "common.h"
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

/* per-tile list stride: capacity + LIST_PAD (layout.h; kernels/cull.cl writes up to
 * LIST_PAD - 1 padding entries and a scratch slot past the capacity) */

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

/* ---- the light loops' helpers: static inline functions over small structs --------------- *
 * They replaced macros that captured the kernel's locals (ADD_LIGHT, RANGED_LIGHT, ATT_*,
 * BLOCKS_BEGIN/END, FIELD). After inlining the structs live in registers. PoCL 3.0, AVX-512,
 * 1024x1024, 256 lights, compared with the macro version (DEVELOPERS.md): point-light loops
 * compile to the same machine code; ranged loops to the same instructions in another order
 * (brute force) or fewer (tiled: 93 instead of 98 in the Phong fast loop, the intensity row
 * passed as one pointer); timed A/B within noise (pair medians 0.97..1.02). */

/* row `row` (layout.h PL_*, DL_*, RL_*) of light k in planar light arrays of `count` lights */
#define LROW(lights, count, row, k) ((lights)[(row) * (count) + (k)])

/* one work-item's LANES pixels, as the light loops read them */
typedef struct {
    realv px, py, pz;   /* position (camera-relative) */
    realv nx, ny, nz;   /* unit normal, 0 = unlit */
    realv vx, vy, vz;   /* unit vector toward the viewer */
    realv ndv;          /* N.V */
#if defined(MODEL_PHONG)
    realv rx, ry, rz;   /* V reflected about N, 2 (N.V) N - V (spec_dot) */
#endif
    realv n;            /* exponent (unused with SHININESS_INT) */
} pixels;

/* sums over lights: diffuse sum Ik * max(N.L, 0), specular sum Ik * S_k (times N.L if
 * energy conserving), rgb each */
typedef struct { realv dr, dg, db, sr, sg, sb; } sums;

static inline sums sums_zero(void) {
    sums s;
    s.dr = R(0); s.dg = R(0); s.db = R(0); s.sr = R(0); s.sg = R(0); s.sb = R(0);
    return s;
}
static inline void sums_add(sums *total, const sums *b) {
    total->dr += b->dr; total->dg += b->dg; total->db += b->db;
    total->sr += b->sr; total->sg += b->sg; total->sb += b->sb;
}

/* Blocked summation: lights are summed in blocks of LIGHT_BLOCK, each block's sum then
 * added to the total. The float32 rounding error of a sum of K positive terms drops from
 * ~K ulp (one long chain) to ~(LIGHT_BLOCK + K / LIGHT_BLOCK) ulp, at the cost of six
 * additions per block. LIGHT_BLOCK = 0 (the host's choice) means one block. Each loop reads
 *   for (k0 = 0; k0 < count; k0 += BLOCK_LEN) { b = 0; for k in [k0, block_end): ...;
 *                                               total += b; } */
#if LIGHT_BLOCK > 0
#define BLOCK_LEN LIGHT_BLOCK
#else
#define BLOCK_LEN 0x40000000
#endif
static inline int block_end(int k0, int count) {
    return (count - k0 < BLOCK_LEN) ? count : k0 + BLOCK_LEN;
}

/* The specular dot product of a light direction (x, y, z), what spec_base reads: Phong
 * (x, y, z).Rv with Rv = 2 (N.V) N - V (pixels.rx, ry, rz), since for unit L
 * R.V = (2 (N.L) N - L).V = L.(2 (N.V) N - V): one dot product per light instead of L.V and
 * then 2 (N.L)(N.V) - L.V; Blinn-Phong (x, y, z).V. (V = 0: N.V reads -2, so Rv = -4 N and
 * R.V = -4 N.L, as 2 (N.L)(N.V) - L.V gave: base 0 for every lit light.) */
static inline realv spec_dot(const pixels *q, realv x, realv y, realv z) {
#if defined(MODEL_PHONG)
    return x * q->rx + y * q->ry + z * q->rz;
#else
    return x * q->vx + y * q->vy + z * q->vz;
#endif
}

/* The specular base before clamping from sdot = spec_dot(L) of unit L: Phong R.V = sdot,
 * Blinn-Phong N.H (|L+V|^2 = 2 + 2 L.V clamped at 0: rounding can make it slightly negative
 * near L = -V) */
static inline realv spec_base(realv ndl, realv sdot, realv ndv) {
#if defined(MODEL_PHONG)
    return sdot;
#else
    return (ndl + ndv) * RSQRT(POS(R(2) + R(2) * sdot));
#endif
}
#if defined(ENERGY_CONSERVING)
#define SPEC_WEIGHT(s, dif) ((s) * (dif))
#else
#define SPEC_WEIGHT(s, dif) (s)
#endif

#if defined(HIGH_N)
/* High exponents (HIGH_N: the host sets it where the scene's largest n exceeds
 * variants.HIGH_N_MIN). S = (1 - d)^n with the complement d computed without cancellation:
 *   Phong:        d = 1 - R.V = |R - V|^2 / 2,  R = 2 (N.L) N - L
 *   Blinn-Phong:  d = 1 - N.H = |N - H|^2 / 2,  H = (L + V) / |L + V|
 * (N, V, L, R, H unit vectors). Its error is about theta * eps (theta the angle between R and V,
 * or N and H) instead of the eps of 1 - R.V near 1, so the error of n * d, and of S, grows as
 * sqrt(n) * eps instead of n * eps: S matters only where n theta^2 is O(1).
 * Precision note: d's error scales with the accuracy of L's normalisation (RSQRT) too. */
static inline realv spec_complement(const pixels *q, realv ndl, realv lx, realv ly, realv lz) {
#if defined(MODEL_PHONG)
    const realv t = R(2) * ndl;
    const realv wx = t * q->nx - lx - q->vx, wy = t * q->ny - ly - q->vy;
    const realv wz = t * q->nz - lz - q->vz;
#else
    /* |L + V| = 0 (L = -V): 0 * inf = NaN, and spec_pow_1m maps NaN to S = 0 (n > 0) */
    const realv hx = lx + q->vx, hy = ly + q->vy, hz = lz + q->vz;
    const realv ih = RSQRT(hx * hx + hy * hy + hz * hz);
    const realv wx = q->nx - hx * ih, wy = q->ny - hy * ih, wz = q->nz - hz * ih;
#endif
    return RC(0.5) * (wx * wx + wy * wy + wz * wz);
}

/* (1 - d)^n, d >= 0: 0 where 1 - d < FLT_MIN (R.V <= 0, or NaN) for n > 0, 1 for n = 0 */
static inline realv spec_pow_1m(realv d, realv n) {
    const realv x = R(1) - d;
#if defined(PRECISION_FLOAT64)
    /* log1p: accurate near x = 1 (OpenCL: 2 ulp), built-in as in the float64 spec_pow */
    const realv p = exp2(n * (log1p(-d) * RC(1.44269504088896340736)));
    return WHERE(x > R(0), p, WHERE(n > R(0), R(0), R(1)));
#else
    const realv p = exp2_poly(n * log2_1m(x, d));
    return WHERE(x >= FLT_MIN, p, WHERE(n > R(0), R(0), R(1)));
#endif
}
#endif

/* S before the lit mask, for unit L = (lx, ly, lz) with N.L = ndl, sdot = spec_dot(L). The
 * base is clamped to [0, 1]: rounding can push R.V or N.H above 1, and S must never exceed 1.
 * HIGH_N reads L's components (spec_complement); elsewhere they are unused and compiled away
 * (and sdot is unused with HIGH_N). */
static inline realv spec_s(const pixels *q, realv ndl, realv sdot, realv lx, realv ly, realv lz) {
#if defined(HIGH_N)
    return spec_pow_1m(spec_complement(q, ndl, lx, ly, lz), q->n);
#else
    realv base = POS(spec_base(ndl, sdot, q->ndv));
    base = WHERE(base < R(1), base, R(1));
    return spec_pow(base, q->n);
#endif
}

/* Accumulate one light of intensity (ir, ig, ib) given N.L and sdot = spec_dot(L) (L unit
 * length) into the block sums. NaN from degenerate geometry (L = 0) fails the N.L > 0 test
 * and is masked to an exact 0. N.L is clamped to 1: a light closer than float precision can
 * resolve (|L|^2 flushed to 0 while L is not) gives an inf or huge N.L; clamped, its
 * contribution stays within Ik*(kd + ks). The specular base is clamped to [0, 1]: rounding can push R.V or N.H above 1,
 * and S must never exceed 1. */
static inline void add_light(sums *b, const pixels *q, real ir, real ig, real ib, realv ndl,
                             realv sdot, realv lx, realv ly, realv lz) {
#if defined(__AVX512F__)
    /* AVX-512: N.L > 0 is a mask register, the zero select a masked min */
    const realv dif = WHERE(ndl > R(0), WHERE(ndl < R(1), ndl, R(1)), R(0));
#else
    /* elsewhere a max then a min (AVX2: not compare, blend, compare, and) */
    const realv pos = POS(ndl);                        /* NaN -> 0 */
    const realv dif = WHERE(pos < R(1), pos, R(1));
#endif
#if defined(HAS_DIFFUSE)
    b->dr += ir * dif; b->dg += ig * dif; b->db += ib * dif;
#endif
#if defined(HAS_SPECULAR)
    const realv s = WHERE(ndl > R(0), SPEC_WEIGHT(spec_s(q, ndl, sdot, lx, ly, lz), dif), R(0));
    b->sr += ir * s; b->sg += ig * s; b->sb += ib * s;
#endif
}

/* The same with an attenuation att (distance falloff x spot cone) and a range mask inr; the
 * intensity rgb at in[0], in[stride], in[2 * stride] (a pointer: 5 fewer instructions per
 * light in PoCL 3.0's tiled loop than three values).
 * att multiplies inside the lit select, so a NaN att (d = 0 * inf at a light exactly on the
 * point, where N.L is NaN and lit is false anyway) never reaches the sums. In energy-
 * conserving mode the specular weight is the unattenuated N.L times att. */
static inline void add_light_att_dot(sums *b, const pixels *q, __global const real *in,
                                     int stride, realv ndl, realv sdot, realv lx, realv ly,
                                     realv lz, intv inr, realv att) {
    /* the range mask as a select on att, not an AND of two masks: for a mask AND of float16
     * compares AVX2 packs both to bytes and back (11 instructions a light in the tiled loop) */
    const realv atr = WHERE(inr, att, R(0));
    const intv lit = ndl > R(0);
    const realv cl = WHERE(ndl < R(1), ndl, R(1));
#if defined(HAS_DIFFUSE)
    const realv difa = WHERE(lit, cl * atr, R(0));
    b->dr += in[0] * difa; b->dg += in[stride] * difa; b->db += in[2 * stride] * difa;
#endif
#if defined(HAS_SPECULAR)
    const realv s = WHERE(lit, SPEC_WEIGHT(spec_s(q, ndl, sdot, lx, ly, lz), cl) * atr, R(0));
    b->sr += in[0] * s; b->sg += in[stride] * s; b->sb += in[2 * stride] * s;
#endif
}

/* add_light_att_dot given L.V = ldv instead of spec_dot(L) (kernels/shadow.h) */
static inline void add_light_att(sums *b, const pixels *q, __global const real *in, int stride,
                                 realv ndl, realv ldv, realv lx, realv ly, realv lz, intv inr,
                                 realv att) {
#if defined(MODEL_PHONG)
    const realv sdot = R(2) * ndl * q->ndv - ldv;
#else
    const realv sdot = ldv;
#endif
    add_light_att_dot(b, q, in, stride, ndl, sdot, lx, ly, lz, inr, att);
}

/* unranged point light k */
static inline void point_light(sums *b, const pixels *q, LIGHT_MEM const real *pl, int count,
                               int k) {
    const real lx = LROW(pl, count, PL_POS, k), ly = LROW(pl, count, PL_POS + 1, k);
    const real lz = LROW(pl, count, PL_POS + 2, k);
    const realv ux = lx - q->px, uy = ly - q->py, uz = lz - q->pz;   /* unnormalised L */
    const realv inv = RSQRT(ux * ux + uy * uy + uz * uz);
    const realv ndl = (q->nx * ux + q->ny * uy + q->nz * uz) * inv;
    const realv sdot = spec_dot(q, ux, uy, uz) * inv;
    add_light(b, q, LROW(pl, count, PL_INTENSITY, k), LROW(pl, count, PL_INTENSITY + 1, k),
              LROW(pl, count, PL_INTENSITY + 2, k), ndl, sdot, ux * inv, uy * inv, uz * inv);
}

/* directional light k */
static inline void dir_light(sums *b, const pixels *q, LIGHT_MEM const real *dl, int count,
                             int k) {
    const real lx = LROW(dl, count, DL_DIR, k), ly = LROW(dl, count, DL_DIR + 1, k);
    const real lz = LROW(dl, count, DL_DIR + 2, k);
    const realv ndl = q->nx * lx + q->ny * ly + q->nz * lz;
    const realv sdot = spec_dot(q, (realv)(lx), (realv)(ly), (realv)(lz));
    add_light(b, q, LROW(dl, count, DL_INTENSITY, k), LROW(dl, count, DL_INTENSITY + 1, k),
              LROW(dl, count, DL_INTENSITY + 2, k), ndl, sdot, (realv)(lx), (realv)(ly),
              (realv)(lz));
}

#if defined(HAS_RANGED)
/* Attenuation of ranged light k at L = u (unnormalised), d^2 = |u|^2, inv = rsqrt(d^2):
 *   linear:  clamp(b - d a, 0, 1), d = d^2 * rsqrt(d^2)
 *   inverse-square:  saturate(1 - d^2 (d^2 / r^4))^2 * (d^2 > d_min^2 ? rsqrt(d^2)^2 :
 *                    1/d_min^2); d^2 (d^2 c4) cannot overflow to inf*0 for c4 = 0
 *                    (precision: rsqrt(d^2)^2 carries twice the rsqrt error, fast: 5e-6)
 *   spot:  t = clamp((cos_t - cos_o) * scale, 0, 1), t^2 (3 - 2t)
 * Only the falloff terms the variant compiles in (RANGE_LINEAR, RANGE_INVSQ, HAS_SPOT). */
static inline realv ranged_att(__global const real *rl, int count, int k, realv ux, realv uy,
                               realv uz, realv d2, realv inv) {
    realv att = (realv)(R(1));
#if defined(RANGE_LINEAR)
    {
        realv t = LROW(rl, count, RL_LIN_B, k) - (d2 * inv) * LROW(rl, count, RL_LIN_A, k);
        t = WHERE(t < R(1), t, R(1));
        att = POS(t);
    }
#endif
#if defined(RANGE_INVSQ)
    {
        const realv w = POS(R(1) - d2 * (d2 * LROW(rl, count, RL_INV_R4, k)));
        realv q = WHERE(d2 > LROW(rl, count, RL_DMIN2, k), inv * inv,
                        (realv)(LROW(rl, count, RL_INV_DMIN2, k)));
        q = (LROW(rl, count, RL_INVSQ, k) != R(0)) ? q : (realv)(R(1));
        att *= w * w * q;
    }
#endif
#if defined(HAS_SPOT)
    {
        const realv ct = -(ux * LROW(rl, count, RL_AXIS, k) + uy * LROW(rl, count, RL_AXIS + 1, k)
                           + uz * LROW(rl, count, RL_AXIS + 2, k)) * inv;
        realv t = (ct - LROW(rl, count, RL_COS_OUTER, k)) * LROW(rl, count, RL_SPOT_SCALE, k);
        t = POS(WHERE(t < R(1), t, R(1)));
        att *= t * t * (R(3) - R(2) * t);
    }
#endif
    return att;
}

/* One ranged light k. The range test d^2 <= r^2 is on d^2 itself (no rsqrt error): beyond the
 * range exactly 0. masked (a compile-time constant at each call): lane_off is added to d^2
 * before the test (TILED: NaN on the lanes outside the current tile segment, so the test
 * fails and they get exactly nothing from this list; not +inf, which would pass inf <= r^2 =
 * inf for an unbounded spot); unmasked, d^2 is tested as it is (no addition).
 * A light that no lane has both in range and in front (N.u > 0, the sign of N.L before the
 * rsqrt) is skipped: every lane would add an exact 0 (not lit: N.L <= 0 or NaN; out of range:
 * att selected to 0), so the sums are the same bits. Most of a tile list's lights miss most
 * of its 16-pixel rows (ISPC's scene: 30% of the pairs; the shading kernel 1.24x faster). */
static inline void ranged_light(sums *b, const pixels *q, __global const real *rl, int count,
                                int k, const int masked, realv lane_off) {
    const realv ux = LROW(rl, count, RL_POS, k) - q->px;
    const realv uy = LROW(rl, count, RL_POS + 1, k) - q->py;
    const realv uz = LROW(rl, count, RL_POS + 2, k) - q->pz;
    const realv d2 = ux * ux + uy * uy + uz * uz;
    const realv nu = q->nx * ux + q->ny * uy + q->nz * uz;   /* N.L |L| */
    const intv inr = (masked ? d2 + lane_off : d2) <= LROW(rl, count, RL_R2, k);
    if (!ANY(WHERE(inr, nu, R(-1)) > R(0)))
        return;
    const realv inv = RSQRT(d2);
    const realv ndl = nu * inv;
    const realv sdot = spec_dot(q, ux, uy, uz) * inv;
    const realv att = ranged_att(rl, count, k, ux, uy, uz, d2, inv);
    add_light_att_dot(b, q, rl + RL_INTENSITY * count + k, count, ndl, sdot, ux * inv,
                      uy * inv, uz * inv, inr, att);
}
#endif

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

__kernel void shade(const int n_groups, const int plane,
                    __global const real *position, __global const real *normal,
                    __global const real *view, __global const int *material_id,
                    __global const real *pixel_material, __global const real *material_table,
                    const int n_materials, __global const real *ambient_light,
                    LIGHT_MEM const real *point_lights, const int n_point,
                    LIGHT_MEM const real *dir_lights, const int n_dir,
                    __global const real *uniforms, __global real *out,
                    __global const real *ranged_lights, const int n_ranged,
                    __global int *tile_count, __global const int *tile_list,
                    const int tile_capacity, const int width, const int npix,
                    const int tile_w, const int tile_h, const int tiles_x,
                    const int accumulate, __global const real *spheres, const int n_spheres,
                    const int height, __global int *tile_valid,
                    __global const real *shadow_lights, const int n_shadow,
                    __global const real *shadow_faces, const int n_shadow_faces,
                    __global const int *shadow_faces_i, __global const float *shadow_depth)
{
#if defined(TILE_LOCAL)
    /* gpu target, tiled: one work-group per tile (tile_w x tile_h work-items, one pixel
     * each); every work-item reaches the barriers below, those outside the image too */
    __local int box[6], n_hit, n_valid;      /* the tile's box, list length, valid pixels */
    __local int list[TILE_LIST_LOCAL];       /* the tile's light list */
    const int lid = get_local_id(0), tile = get_group_id(0);
    const int x = (tile % tiles_x) * tile_w + lid % tile_w;
    const int y = (tile / tiles_x) * tile_h + lid / tile_w;
    const int inside = x < width && y < height;
    const int g = inside ? y * width + x : 0;
#else
    const int g = get_global_id(0);
    if (g >= n_groups) return;
#endif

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
#if defined(VIEW_ZERO)
    /* V = 0 (the camera at the point, or a zero view vector; the upload's check sets
     * VIEW_ZERO where a valid pixel has one): no view direction, no specular. The classic
     * base then reads N.V = -2 (R.V = -4 N.L and N.L + N.V < 0 for every lit light, so POS
     * gives base 0) and HIGH_N reads V = NaN (spec_pow_1m maps NaN to 0): S = 0 (1 for n = 0,
     * as 0^0); nothing is added to the light loops (diffuse and the attenuations never read
     * V). */
    const intv has_view = (vx != R(0)) | (vy != R(0)) | (vz != R(0));
#if defined(HIGH_N)
    vx = WHERE(has_view, vx, (realv)(R(NAN)));
    vy = WHERE(has_view, vy, (realv)(R(NAN)));
    vz = WHERE(has_view, vz, (realv)(R(NAN)));
#endif
#endif

#if defined(NEEDS_ID)
    const idv id = ID_LOAD(material_id, g);
#endif
    materials mat;
    mat.table = material_table; mat.n_materials = n_materials;
    mat.pixel = pixel_material; mat.plane = plane; mat.g = g;
#if defined(NEEDS_ID)
    mat.mid = WHERE(id >= 0, id, 0);
#endif

    pixels q;
    q.px = px; q.py = py; q.pz = pz;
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
#if defined(HAS_SPECULAR) && !defined(SHININESS_INT)
    q.n = field(&mat, N_SRC, MAT_N, OFF_N);
#else
    q.n = (realv)(R(0));
#endif
    const realv n = q.n;

    sums total = sums_zero();

    /* A group of LANES pixels that are all background skips the light loops (its colour is
     * the background either way): a sky costs a load and a store per pixel, no lights. */
#if defined(HAS_BACKGROUND)
    const int any_shaded = ANY(INT_MASK(id >= 0));
    const int n_point_used = any_shaded ? n_point : 0, n_dir_used = any_shaded ? n_dir : 0;
#else
    const int n_point_used = n_point, n_dir_used = n_dir;
#endif

#if defined(HAS_POINT)
    for (int k0 = 0; k0 < n_point_used; k0 += BLOCK_LEN) {
        const int k1 = block_end(k0, n_point_used);
        sums b = sums_zero();
        for (int k = k0; k < k1; ++k)
            point_light(&b, &q, point_lights, n_point, k);
        sums_add(&total, &b);
    }
#endif
#if defined(HAS_RANGED)
#if defined(HAS_BACKGROUND)
    const int ranged_used = any_shaded;
#else
    const int ranged_used = 1;
#endif
#if defined(TILE_LOCAL)
    /* The tile's light list, built in local memory by all its work-items (Andersson 2009,
     * "Parallel graphics in Frostbite"; Harada et al. 2012, Forward+): the box of the tile's
     * valid pixels by local atomics on order-preserving integer images of the coordinates,
     * then each work-item tests every lsize-th light's bounding sphere against it (the
     * sphere-box test of kernels/cull.cl, on the host's inflated spheres). A tile with more
     * than tile_capacity (<= TILE_LIST_LOCAL) lights keeps its true count and is shaded with every ranged light
     * (brute force, never a drop); the counts go to tile_count for CullingStats. */
    {
        const int lsize = tile_w * tile_h;
        if (lid == 0) {
            box[0] = box[1] = box[2] = INT_MAX;
            box[3] = box[4] = box[5] = INT_MIN;
            n_hit = 0; n_valid = 0;
        }
        barrier(CLK_LOCAL_MEM_FENCE);
#if defined(NEEDS_ID)
        const int valid = inside && id >= 0;
#else
        const int valid = inside;
#endif
        if (valid) {
            atomic_inc(&n_valid);
            atomic_min(&box[0], ordered_int((float)px)); atomic_max(&box[3], ordered_int((float)px));
            atomic_min(&box[1], ordered_int((float)py)); atomic_max(&box[4], ordered_int((float)py));
            atomic_min(&box[2], ordered_int((float)pz)); atomic_max(&box[5], ordered_int((float)pz));
        }
        barrier(CLK_LOCAL_MEM_FENCE);
        if (n_valid > 0) {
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
                    const int at = atomic_inc(&n_hit);
                    if (at < tile_capacity) list[at] = k;
                }
            }
        }
        barrier(CLK_LOCAL_MEM_FENCE);
        const int cnt = n_hit;
        if (lid == 0) {
            tile_count[tile] = cnt;
            tile_valid[tile] = n_valid;
        }
        const int use_list = cnt <= tile_capacity;   /* else overflowed: every ranged light */
        const int count = use_list ? cnt : n_ranged;
        if (ranged_used && valid) {
            for (int k0 = 0; k0 < count; k0 += BLOCK_LEN) {
                const int k1 = block_end(k0, count);
                sums b = sums_zero();
                for (int k = k0; k < k1; ++k)
                    ranged_light(&b, &q, ranged_lights, n_ranged, use_list ? list[k] : k, 0,
                                 R(0));
                sums_add(&total, &b);
            }
        }
    }
#elif defined(TILED) && LANES == 1
    /* gpu target: this pixel's tile, its list (or every ranged light where it overflowed) */
    if (ranged_used && n_ranged > 0 && g < npix) {
        const int y = g / width, x = g - y * width;
        const int t = (y / tile_h) * tiles_x + x / tile_w;
        const int cnt = tile_count[t];
        const int use_list = cnt <= tile_capacity;   /* else overflowed: every ranged light */
        const int count = use_list ? cnt : n_ranged;
        __global const int *lst = tile_list + t * (tile_capacity + LIST_PAD);
        for (int k0 = 0; k0 < count; k0 += BLOCK_LEN) {
            const int k1 = block_end(k0, count);
            sums b = sums_zero();
            for (int k = k0; k < k1; ++k)
                ranged_light(&b, &q, ranged_lights, n_ranged, use_list ? lst[k] : k, 0, R(0));
            sums_add(&total, &b);
        }
    }
#elif defined(TILED)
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
    /* n_ranged = 0: a launch of a split frame without ranged lights (no lists were built) */
    for (int l0 = 0; ranged_used && n_ranged > 0 && l0 < LANES && p0 + l0 < npix; ) {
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
            for (int k0 = 0; k0 < count; k0 += BLOCK_LEN) {
                const int k1 = block_end(k0, count);
                sums b = sums_zero();
                /* light lst[k] passed as its pointer: its rows are then at fixed offsets
                 * (232 instead of 244 instructions a light, PoCL 3.0 AVX2) */
                for (int k = k0; k < k1; ++k)
                    ranged_light(&b, &q, ranged_lights + lst[k], n_ranged, 0, 0, lane_off);
                sums_add(&total, &b);
            }
        } else {
            for (int k0 = 0; k0 < count; k0 += BLOCK_LEN) {
                const int k1 = block_end(k0, count);
                sums b = sums_zero();
                for (int k = k0; k < k1; ++k)
                    ranged_light(&b, &q, ranged_lights, n_ranged, use_list ? lst[k] : k, 1,
                                 lane_off);
                sums_add(&total, &b);
            }
        }
        l0 = l1;
    }
#else
    const int n_ranged_used = ranged_used ? n_ranged : 0;
    for (int k0 = 0; k0 < n_ranged_used; k0 += BLOCK_LEN) {
        const int k1 = block_end(k0, n_ranged_used);
        sums b = sums_zero();
        for (int k = k0; k < k1; ++k)
            ranged_light(&b, &q, ranged_lights, n_ranged, k, 0, (realv)(R(0)));
        sums_add(&total, &b);
    }
#endif
#endif
#if defined(HAS_DIRECTIONAL)
    for (int k0 = 0; k0 < n_dir_used; k0 += BLOCK_LEN) {
        const int k1 = block_end(k0, n_dir_used);
        sums b = sums_zero();
        for (int k = k0; k < k1; ++k)
            dir_light(&b, &q, dir_lights, n_dir, k);
        sums_add(&total, &b);
    }
#endif
#if defined(HAS_SHADOWS)
    /* shadowed lights (kernels/shadow.h): a loop of their own, each light times its visibility */
#if defined(HAS_BACKGROUND)
    const int n_shadow_used = any_shaded ? n_shadow : 0;
#else
    const int n_shadow_used = n_shadow;
#endif
    shadow_lights_add(&total, &q, shadow_lights, n_shadow_used, shadow_faces, n_shadow_faces,
                      shadow_faces_i, shadow_depth);
#endif
    const realv dr = total.dr, dg = total.dg, db = total.db;
    const realv sr = total.sr, sg = total.sg, sb = total.sb;

    /* ---- combine with the material ---- */
#if defined(AMBIENT_PER_PIXEL)
    const realv iar = VLOAD(ambient_light, g), iag = VLOAD(ambient_light + plane, g);
    const realv iab = VLOAD(ambient_light + 2 * plane, g);
#else
    const realv iar = (realv)(uniforms[U_AMBIENT]), iag = (realv)(uniforms[U_AMBIENT + 1]);
    const realv iab = (realv)(uniforms[U_AMBIENT + 2]);
#endif
    /* accumulate (a later launch of a frame whose lights are split across launches, see
     * pyphongcl/passes/shading.py): only this launch's lights, added to out; the first launch
     * wrote the ambient term and the background */
    realv cr = R(0), cg = R(0), cb = R(0);
    if (!accumulate) {
        cr = iar * field(&mat, KA_SRC, MAT_KA + 0, OFF_KA);
        cg = iag * field(&mat, KA_SRC, MAT_KA + 1, OFF_KA + 1);
        cb = iab * field(&mat, KA_SRC, MAT_KA + 2, OFF_KA + 2);
    }
#if defined(HAS_DIFFUSE)
#if defined(ENERGY_CONSERVING)
    const real dscale = RC(0.318309886183790671538);   /* Lambert BRDF kd / pi */
#else
    const real dscale = R(1);
#endif
    cr += dscale * field(&mat, KD_SRC, MAT_KD + 0, OFF_KD) * dr;
    cg += dscale * field(&mat, KD_SRC, MAT_KD + 1, OFF_KD + 1) * dg;
    cb += dscale * field(&mat, KD_SRC, MAT_KD + 2, OFF_KD + 2) * db;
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
    const realv sscale = field(&mat, N_SRC, MAT_NORM, 0);
#else
    const real sscale = R(1);
#endif
    cr += sscale * field(&mat, KS_SRC, MAT_KS + 0, OFF_KS) * sr;
    cg += sscale * field(&mat, KS_SRC, MAT_KS + 1, OFF_KS + 1) * sg;
    cb += sscale * field(&mat, KS_SRC, MAT_KS + 2, OFF_KS + 2) * sb;
#endif
#if defined(HAS_BACKGROUND)
    const intv shaded = INT_MASK(id >= 0);
    const real bgr = accumulate ? R(0) : uniforms[U_BACKGROUND + 0];
    const real bgg = accumulate ? R(0) : uniforms[U_BACKGROUND + 1];
    const real bgb = accumulate ? R(0) : uniforms[U_BACKGROUND + 2];
    cr = WHERE(shaded, cr, (realv)(bgr));
    cg = WHERE(shaded, cg, (realv)(bgg));
    cb = WHERE(shaded, cb, (realv)(bgb));
#endif

    /* interleave rgb for LANES pixels into 3 vectors: out is (pixels, 3), row-major */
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
#if defined(TILE_LOCAL)
    if (!inside) return;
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
