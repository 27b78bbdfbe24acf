/* The light terms of the shading kernel (kernels/phong.cl): per light kind, what one light adds
 * to the diffuse and specular sums of a work-item's LANES pixels, and the one blocked loop
 * that sums them (SUM_LIGHTS; on AVX-512 software-pipelined: SUM_UNRANGED for point and
 * directional lights, SUM_RANGED_LIST for a tile list's ranged lights).
 *
 * Inputs: a `pixels` (position, unit normal and view, N.V, the reflected view, the exponent),
 * the light tables (layout.h rows: PL_* point, DL_* directional, RL_* ranged lights), the
 * tile lists (tile_lookup). Output: `sums` (diffuse and specular rgb), added to by every light.
 * The variant's flags (MODEL_*, HAS_DIFFUSE, HAS_SPECULAR, SHININESS_INT, HIGH_N,
 * ENERGY_CONSERVING, RANGE_LINEAR, RANGE_INVSQ, HAS_SPOT, LIGHT_BLOCK) are described in
 * kernels/phong.cl. No built-in is called on a light loop's path except where a comment says
 * so (kernels/common.h: PoCL 3.0 calls them out of line).
 */
#ifndef PYPHONGCL_LIGHTING_H
#define PYPHONGCL_LIGHTING_H

/* x^n for base x in [0, 1] */
#if defined(SHININESS_INT)
/* n is a compile-time integer 0..4096: binary powering, fully unrolled by the #if chain.
 * Exact up to one rounding per multiply (<= 13 squarings + 12 products). */
INLINE realv spec_pow(realv x, realv unused) {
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
INLINE realv spec_pow(realv x, realv n) {
    realv p = exp2(n * log2(x));
    return WHERE(x > R(0), p, WHERE(n > R(0), R(0), R(1)));
}
#else
INLINE realv spec_pow(realv x, realv n) { return pow_poly(x, n); }
#endif

/* ---- the light loops' helpers: static inline functions over small structs (after inlining
 * the structs live in registers; they take no kernel locals, unlike macros) ---------------- */

/* row `row` (layout.h PL_*, DL_*, RL_*) of light k in planar light arrays of `count` lights */
#define LROW(lights, count, row, k) ((lights)[(row) * (count) + (k)])

/* bound builds whose attenuation has a ramp (kernels/bound.h eb_spot, eb_linear; shadowed
 * lights have every falloff term) add its error per light */
#if defined(ERROR_BOUND) && (defined(HAS_SPOT) || defined(RANGE_LINEAR) || defined(HAS_SHADOWS))
#define EB_ATT
#endif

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
#if defined(EB_ATT)
    realv pn;           /* |P|, camera-relative (bound.h: the positions' rounding) */
#endif
} pixels;

/* sums over lights: diffuse sum Ik * max(N.L, 0), specular sum Ik * S_k (times N.L if
 * energy conserving), rgb each */
typedef struct {
    realv dr, dg, db, sr, sg, sb;
#if defined(ERROR_BOUND)
    realv kmax;                  /* the largest kappa of a light with a specular term (bound.h) */
#endif
#if defined(ERROR_BOUND) && defined(HIGH_N)
    realv ebr, ebg, ebb;         /* the complement's error sums (bound.h) */
#endif
#if defined(EB_ATT)
    realv ear, eag, eab;         /* the attenuation's error times the light at att 1 */
#endif
} sums;

INLINE sums sums_zero(void) {
    sums s;
    s.dr = R(0); s.dg = R(0); s.db = R(0); s.sr = R(0); s.sg = R(0); s.sb = R(0);
#if defined(ERROR_BOUND)
    s.kmax = R(1);
#endif
#if defined(ERROR_BOUND) && defined(HIGH_N)
    s.ebr = R(0); s.ebg = R(0); s.ebb = R(0);
#endif
#if defined(EB_ATT)
    s.ear = R(0); s.eag = R(0); s.eab = R(0);
#endif
    return s;
}
INLINE void sums_add(sums *total, const sums *b) {
    total->dr += b->dr; total->dg += b->dg; total->db += b->db;
    total->sr += b->sr; total->sg += b->sg; total->sb += b->sb;
#if defined(ERROR_BOUND)
    total->kmax = WHERE(total->kmax > b->kmax, total->kmax, b->kmax);
#endif
#if defined(ERROR_BOUND) && defined(HIGH_N)
    total->ebr += b->ebr; total->ebg += b->ebg; total->ebb += b->ebb;
#endif
#if defined(EB_ATT)
    total->ear += b->ear; total->eag += b->eag; total->eab += b->eab;
#endif
}

#if defined(ERROR_BOUND)
#include "bound.h"
#else
#define EB_LIGHT(b, q, ir, ig, ib, s, peak, sdot)
#endif
#if defined(ERROR_BOUND) && defined(HIGH_N)
#define EB_PEAK(lit, w) WHERE((lit), (w), R(0))   /* the weight S = 1 would give */
#else
#define EB_PEAK(lit, w) R(0)
#endif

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
INLINE int block_end(int k0, int count) {
    return (count - k0 < BLOCK_LEN) ? count : k0 + BLOCK_LEN;
}

/* The blocked light sum, the one loop of every light kind: `stmt` adds light k into the block
 * sums `b`, for k in [0, count); each block's b is then added to *total. SUM_BLOCKS is the
 * same loop with `stmt` given a whole block [k0, k1). */
#define SUM_BLOCKS(total, count, k0, k1, stmt)                                             \
    for (int k0 = 0; k0 < (count); k0 += BLOCK_LEN) {                                      \
        const int k1 = block_end(k0, (count));                                             \
        sums b = sums_zero();                                                              \
        stmt;                                                                              \
        sums_add((total), &b);                                                             \
    }
#define SUM_LIGHTS(total, count, k, stmt)                                                  \
    SUM_BLOCKS(total, count, k0_, k1_, for (int k = k0_; k < k1_; ++k) { stmt; })

/* The specular dot product of a light direction (x, y, z), what spec_base reads: Phong
 * (x, y, z).Rv with Rv = 2 (N.V) N - V (pixels.rx, ry, rz), since for unit L
 * R.V = (2 (N.L) N - L).V = L.(2 (N.V) N - V): one dot product per light instead of L.V and
 * then 2 (N.L)(N.V) - L.V; Blinn-Phong (x, y, z).V. (V = 0: N.V reads -2, so Rv = -4 N and
 * R.V = -4 N.L, as 2 (N.L)(N.V) - L.V gave: base 0 for every lit light.) */
INLINE realv spec_dot(const pixels *q, realv x, realv y, realv z) {
#if defined(MODEL_PHONG)
    return x * q->rx + y * q->ry + z * q->rz;
#else
    return x * q->vx + y * q->vy + z * q->vz;
#endif
}

/* The specular base before clamping from sdot = spec_dot(L) of unit L: Phong R.V = sdot,
 * Blinn-Phong N.H (|L+V|^2 = 2 + 2 L.V clamped at 0: rounding can make it slightly negative
 * near L = -V) */
INLINE realv spec_base(realv ndl, realv sdot, realv ndv) {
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
INLINE realv spec_complement(const pixels *q, realv ndl, realv lx, realv ly, realv lz) {
#if defined(MODEL_PHONG)
    const realv t = R(2) * ndl;
    const realv wx = t * q->nx - lx - q->vx, wy = t * q->ny - ly - q->vy;
    const realv wz = t * q->nz - lz - q->vz;
#else
    /* |L + V| = 0 (L = -V): 0 * inf = NaN, which spec_end (float64: spec_mid) maps to S = 0
     * (n > 0) */
    const realv hx = lx + q->vx, hy = ly + q->vy, hz = lz + q->vz;
    const realv ih = RSQRT(hx * hx + hy * hy + hz * hz);
    const realv wx = q->nx - hx * ih, wy = q->ny - hy * ih, wz = q->nz - hz * ih;
#endif
    return RC(0.5) * (wx * wx + wy * wy + wz * wz);
}

/* (1 - d)^n, d >= 0: 0 where 1 - d <= 0 (R.V <= 0, or NaN) for n > 0, 1 for n = 0. float64
 * only: the float modes take log2_1m and pow_poly_end as two steps (spec_mid, spec_end) */
#if defined(PRECISION_FLOAT64)
INLINE realv spec_pow_1m(realv d, realv n) {
    const realv x = R(1) - d;
    /* log1p: accurate near x = 1 (OpenCL: 2 ulp), built-in as in the float64 spec_pow */
    const realv p = exp2(n * (log1p(-d) * RC(1.44269504088896340736)));
    return WHERE(x > R(0), p, WHERE(n > R(0), R(0), R(1)));
}
#endif
#endif

/* ---- S = x^n in three steps -----------------------------------------------------------
 *   spec_argument  the power's base x from N.L and sdot = spec_dot(L), clamped to [0, 1]:
 *                  rounding can push R.V or N.H above 1, and S must never exceed 1. HIGH_N:
 *                  x = 1 - d with the complement d (spec_complement), from unit L's
 *                  components, which are otherwise unused and compiled away (as sdot is
 *                  with HIGH_N)
 *   spec_mid       y = n log2(x) where the power is the polynomial one (POLY_POW), else S
 *   spec_end       S from y: exp2(y) masked (POLY_POW), else y itself
 * spec_s is the three in a row; the unranged AVX-512 loops run them a loop step apart
 * (light_front / light_mid / light_back, SUM_UNRANGED). */
#if !defined(PRECISION_FLOAT64) && !defined(SHININESS_INT)
#define POLY_POW   /* x^n = exp2(n log2 x) by kernels/common.h's polynomials */
#endif
typedef struct {
    realv x;           /* the power's base */
#if defined(HIGH_N)
    realv d;           /* its complement 1 - x, computed without cancellation */
#endif
} spec_arg;

/* into *a (an out pointer, as point_dir's) */
INLINE void spec_argument(spec_arg *a, const pixels *q, realv ndl, realv sdot, realv lx,
                          realv ly, realv lz) {
#if defined(HIGH_N)
    a->d = spec_complement(q, ndl, lx, ly, lz);
    a->x = R(1) - a->d;
#else
    const realv base = POS(spec_base(ndl, sdot, q->ndv));
    a->x = WHERE(base < R(1), base, R(1));
    (void)lx; (void)ly; (void)lz;
#endif
}

INLINE realv spec_mid(const spec_arg *a, realv n) {
#if defined(POLY_POW) && defined(HIGH_N)
    return n * log2_1m(a->x, a->d);
#elif defined(POLY_POW)
    return n * log2_poly(a->x);
#elif defined(HIGH_N) && defined(PRECISION_FLOAT64)
    return spec_pow_1m(a->d, n);
#elif defined(HIGH_N)
#error "HIGH_N with SHININESS_INT in a float mode (pyphongcl/variants.py never builds it)"
#else
    return spec_pow(a->x, n);
#endif
}

INLINE realv spec_end(realv y, const spec_arg *a, realv n) {
#if defined(POLY_POW)
    return pow_poly_end(y, a->x, n);
#else
    (void)a; (void)n;
    return y;
#endif
}

/* S before the lit mask, for unit L = (lx, ly, lz) with N.L = ndl, sdot = spec_dot(L) */
INLINE realv spec_s(const pixels *q, realv ndl, realv sdot, realv lx, realv ly, realv lz) {
    spec_arg a;
    spec_argument(&a, q, ndl, sdot, lx, ly, lz);
    return spec_end(spec_mid(&a, q->n), &a, q->n);
}

/* An unranged light's terms as add_light reads them: N.L, spec_dot(L), unit L, and where its
 * intensity is: a pointer, read where the sums use it, not three values loaded with the
 * position. The AVX-512 loops carry a light_dir a step or more (SUM_UNRANGED), and there three
 * carried scalars were stored and reloaded every step (32 zmm registers were full): read at
 * use, Phong 1.03-1.12x, Blinn-Phong fast 0.976-0.984x, Blinn-Phong float32/float64
 * 0.995-0.997x, per-pixel n 1.085x (bench.ab, performance page). */
typedef struct {
    realv ndl, sdot, lx, ly, lz;
    LIGHT_MEM const real *in;   /* intensity rgb at in[0], in[stride], in[2 * stride] */
    int stride;
} light_dir;

/* ---- one unranged light in three stages -------------------------------------------------
 * add_light's work, split where the AVX-512 loop software-pipelines it (SUM_UNRANGED):
 *   light_front  N.L clamped to [0, 1] (dif), the diffuse sums, spec_argument
 *   light_mid    spec_mid
 *   light_back   spec_end, the lit mask, the specular sums
 * A light's three stages in a row are add_light. */
typedef struct {
    realv dif;         /* N.L clamped to [0, 1], NaN -> 0 */
    spec_arg a;        /* the power's argument */
    realv y;           /* spec_mid's result */
    realv sdot;        /* spec_dot(L), for EB_LIGHT (ERROR_BOUND builds) */
    LIGHT_MEM const real *in;   /* intensity rgb at in[0], in[stride], in[2 * stride] */
    int stride;
} light_stages;

INLINE void light_front(sums *b, light_stages *t, const pixels *q, const light_dir *d) {
    /* a max then a min, and the specular's zero select on dif > 0 (= N.L > 0, NaN false):
     * on AVX-512 too, where a masked min for dif and a second mask from N.L was one
     * instruction fewer but 10% slower a light on Zen 5 (bench.ab, Phong n = 32) */
    const realv pos = POS(d->ndl);                     /* NaN -> 0 */
    t->dif = WHERE(pos < R(1), pos, R(1));
#if defined(HAS_DIFFUSE)
    b->dr += d->in[0] * t->dif; b->dg += d->in[d->stride] * t->dif;
    b->db += d->in[2 * d->stride] * t->dif;
#endif
    spec_argument(&t->a, q, d->ndl, d->sdot, d->lx, d->ly, d->lz);
    t->sdot = d->sdot;
    t->in = d->in; t->stride = d->stride;
}

INLINE void light_mid(light_stages *t, const pixels *q) { t->y = spec_mid(&t->a, q->n); }

INLINE void light_back(sums *b, const light_stages *t, const pixels *q) {
#if defined(HAS_SPECULAR)
    const realv sp = spec_end(t->y, &t->a, q->n);
    const realv s = WHERE(t->dif > R(0), SPEC_WEIGHT(sp, t->dif), R(0));
    b->sr += t->in[0] * s; b->sg += t->in[t->stride] * s; b->sb += t->in[2 * t->stride] * s;
    EB_LIGHT(b, q, t->in[0], t->in[t->stride], t->in[2 * t->stride], s,
             EB_PEAK(t->dif > R(0), SPEC_WEIGHT(R(1), t->dif)), t->sdot);
#else
    (void)b; (void)t; (void)q;
#endif
}

/* Accumulate one unranged light (its light_dir: N.L, sdot = spec_dot(L), unit L, intensity)
 * into the block sums. NaN from degenerate geometry (L = 0) fails the N.L > 0 test and is
 * masked to an exact 0. N.L is clamped to 1: a light closer than float precision can resolve
 * (|L|^2 flushed to 0 while L is not) gives an inf or huge N.L; clamped, its contribution
 * stays within Ik*(kd + ks). */
INLINE void add_light(sums *b, const pixels *q, const light_dir *d) {
    light_stages t;
    light_front(b, &t, q, d);
    light_mid(&t, q);
    light_back(b, &t, q);
}

/* The same with an attenuation att (distance falloff x spot cone) and a range mask inr; the
 * intensity rgb at in[0], in[stride], in[2 * stride] (a pointer: 5 fewer instructions per
 * light in PoCL 3.0's tiled loop than three values). att_err: att's error (light_att; EB_ATT
 * only, else unused).
 * att multiplies inside the lit select, so a NaN att (d = 0 * inf at a light exactly on the
 * point, where N.L is NaN and lit is false anyway) never reaches the sums. In energy-
 * conserving mode the specular weight is the unattenuated N.L times att. */
INLINE void add_light_att_dot(sums *b, const pixels *q, __global const real *in,
                                     int stride, realv ndl, realv sdot, realv lx, realv ly,
                                     realv lz, intv inr, realv att, realv att_err) {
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
    EB_LIGHT(b, q, in[0], in[stride], in[2 * stride], s,
             EB_PEAK(lit, SPEC_WEIGHT(R(1), cl) * atr), sdot);
#endif
#if defined(EB_ATT)
    /* the light at att 1 as computed, N.L + S (HIGH_N: S <= 1, since the complement's error
     * is absolute), times att's error; masked after the product (att_err is NaN where L = 0) */
    realv w1 = R(0);
#if defined(HAS_DIFFUSE)
    w1 += cl;
#endif
#if defined(HAS_SPECULAR) && defined(HIGH_N)
    w1 += SPEC_WEIGHT(R(1), cl);
#elif defined(HAS_SPECULAR)
    w1 += SPEC_WEIGHT(spec_s(q, ndl, sdot, lx, ly, lz), cl);
#endif
    const realv ew = WHERE(lit, WHERE(inr, w1 * att_err, R(0)), R(0));
    b->ear += in[0] * ew; b->eag += in[stride] * ew; b->eab += in[2 * stride] * ew;
#endif
}

/* add_light_att_dot given L.V = ldv instead of spec_dot(L) (kernels/shadow.h) */
INLINE void add_light_att(sums *b, const pixels *q, __global const real *in, int stride,
                                 realv ndl, realv ldv, realv lx, realv ly, realv lz, intv inr,
                                 realv att, realv att_err) {
#if defined(MODEL_PHONG)
    const realv sdot = R(2) * ndl * q->ndv - ldv;
#else
    const realv sdot = ldv;
#endif
    add_light_att_dot(b, q, in, stride, ndl, sdot, lx, ly, lz, inr, att, att_err);
}

/* unranged point light k, into *d (an out pointer, not a returned struct: a struct return is
 * an sret pointer, noalias, whose inlining leaves llvm.experimental.noalias.scope.decl calls
 * that Oclgrind cannot run) */
INLINE void point_dir(light_dir *d, const pixels *q, LIGHT_MEM const real *pl, int count,
                      int k) {
    const real lx = LROW(pl, count, PL_POS, k), ly = LROW(pl, count, PL_POS + 1, k);
    const real lz = LROW(pl, count, PL_POS + 2, k);
    const realv ux = lx - q->px, uy = ly - q->py, uz = lz - q->pz;   /* unnormalised L */
    const realv inv = RSQRT(ux * ux + uy * uy + uz * uz);
    d->ndl = (q->nx * ux + q->ny * uy + q->nz * uz) * inv;
    d->sdot = spec_dot(q, ux, uy, uz) * inv;
    d->lx = ux * inv; d->ly = uy * inv; d->lz = uz * inv;
    d->in = pl + PL_INTENSITY * count + k; d->stride = count;
}

/* directional light k, into *d */
INLINE void directional_dir(light_dir *d, const pixels *q, LIGHT_MEM const real *dl,
                            int count, int k) {
    d->lx = (realv)(LROW(dl, count, DL_DIR, k));
    d->ly = (realv)(LROW(dl, count, DL_DIR + 1, k));
    d->lz = (realv)(LROW(dl, count, DL_DIR + 2, k));
    d->ndl = q->nx * d->lx + q->ny * d->ly + q->nz * d->lz;
    d->sdot = spec_dot(q, d->lx, d->ly, d->lz);
    d->in = dl + DL_INTENSITY * count + k; d->stride = count;
}

/* The unranged lights' loop: dir(&d, q, table, count, k), then add_light(&b, q, &d), for k
 * in [0, n) (SUM_LIGHTS), count the table's light count (n is 0 for a group without shaded
 * pixels). Four forms, all adding the lights to the block sums in the order k, k + 1, ...
 * with the same operations: the same bits.
 *
 * On AVX-512 CPUs a realv (float16, double8) is one register and a light's terms one
 * dependent chain: loads, L, rsqrt, N.L, the clamps, the power, the sums (~60 cycles with an
 * integer exponent, ~110 with the polynomial pow). Issued in program order, most of a light's
 * instructions wait in the scheduler for their chain, and the out-of-order window holds too
 * few lights to fill the FMA pipes (Zen 5, Phong fast n = 37.5 one light a step: ~32 cycles a
 * light where its 32 multiplies and FMAs need 16). So the loops are software-pipelined: each
 * step issues stages of different lights, whose inputs the step before computed.
 *   - Polynomial pow (POLY_POW): four stages, one light a step: light k's exp2 and specular
 *     sums (light_back), k + 1's log2 (light_mid), k + 2's clamps and diffuse sums
 *     (light_front), k + 3's loads, L and N.L (dir).
 *   - Elsewhere (integer exponents, float64): two lights a step, the next two lights' dir
 *     while this pair's light terms run; float64 with an integer exponent, whose chain holds
 *     a square root and a division, the next four lights' (the float modes ran 0.83-1.00x
 *     with four, the float64 built-in pow 0.97-1.01x).
 * Performance page: the bench.ab figures of each form against the one before, and the forms
 * tried and dropped (two lights a step with the four stages, more live registers: 0.88-0.98x;
 * light_front a step ahead of the pairs instead of dir: 0.93-0.95x against dir; the four
 * stages for integer exponents: 0.90-0.96x against the pairs).
 *
 * Elsewhere one light a step: on AVX2 a float16 is already two independent halves, and an
 * earlier two-light unroll ran 0.79-0.98x on Zen 3 (docs' performance page); the gpu target
 * holds one pixel a work-item; PYPHONGCL_PORTABLE test builds take this path too. */
#if defined(AVX512_CPU) && defined(POLY_POW)
/* in the loop, before light k: d0 holds light k - 1's dir, t1 light k - 2's front and t0
 * light k - 3's mid; blocks of fewer than three lights take add_light */
#define SUM_UNRANGED(total, q, n, dir, table, count)                                       \
    SUM_BLOCKS(total, n, k0_, k1_, {                                                       \
        int k = k0_;                                                                       \
        light_dir d0;                                                                      \
        if (k + 2 < k1_) {                                                                 \
            light_stages t0;                                                               \
            light_stages t1;                                                               \
            light_stages t2;                                                               \
            dir(&d0, q, table, count, k);                                                  \
            light_front(&b, &t0, q, &d0);                                                  \
            dir(&d0, q, table, count, k + 1);                                              \
            light_front(&b, &t1, q, &d0);                                                  \
            light_mid(&t0, q);                                                             \
            dir(&d0, q, table, count, k + 2);                                              \
            for (k += 3; k < k1_; ++k) {                                                   \
                light_dir d1;                                                              \
                dir(&d1, q, table, count, k);                                              \
                light_back(&b, &t0, q);                                                    \
                light_mid(&t1, q);                                                         \
                light_front(&b, &t2, q, &d0);                                              \
                t0 = t1;                                                                   \
                t1 = t2;                                                                   \
                d0 = d1;                                                                   \
            }                                                                              \
            light_back(&b, &t0, q);                                                        \
            light_mid(&t1, q);                                                             \
            light_front(&b, &t2, q, &d0);                                                  \
            light_back(&b, &t1, q);                                                        \
            light_mid(&t2, q);                                                             \
            light_back(&b, &t2, q);                                                        \
        } else {                                                                           \
            for (; k < k1_; ++k) {                                                         \
                dir(&d0, q, table, count, k);                                              \
                add_light(&b, q, &d0);                                                     \
            }                                                                              \
        }                                                                                  \
    })
#elif defined(AVX512_CPU) && defined(PRECISION_FLOAT64) && defined(SHININESS_INT)
/* in the loop, before lights k and k + 1: d0..d3 hold lights k - 4 .. k - 1's dir. This loop
 * and the next are written out, not one macro with the look-ahead as a parameter: with the
 * carried dirs in an array LLVM schedules the same instructions otherwise, and this loop
 * ran 0.96-0.98x (the next one at parity only with its next pair in loop locals;
 * performance page) */
#define SUM_UNRANGED(total, q, n, dir, table, count)                                       \
    SUM_BLOCKS(total, n, k0_, k1_, {                                                       \
        int k = k0_;                                                                       \
        light_dir d0;                                                                      \
        light_dir d1;                                                                      \
        light_dir d2;                                                                      \
        light_dir d3;                                                                      \
        if (k + 3 < k1_) {                                                                 \
            dir(&d0, q, table, count, k);                                                  \
            dir(&d1, q, table, count, k + 1);                                              \
            dir(&d2, q, table, count, k + 2);                                              \
            dir(&d3, q, table, count, k + 3);                                              \
            for (k += 4; k + 1 < k1_; k += 2) {                                            \
                light_dir d4;                                                              \
                light_dir d5;                                                              \
                dir(&d4, q, table, count, k);                                              \
                dir(&d5, q, table, count, k + 1);                                          \
                add_light(&b, q, &d0);                                                     \
                add_light(&b, q, &d1);                                                     \
                d0 = d2; d1 = d3; d2 = d4; d3 = d5;                                        \
            }                                                                              \
            add_light(&b, q, &d0);                                                         \
            add_light(&b, q, &d1);                                                         \
            add_light(&b, q, &d2);                                                         \
            add_light(&b, q, &d3);                                                         \
        }                                                                                  \
        for (; k < k1_; ++k) {                                                             \
            dir(&d0, q, table, count, k);                                                  \
            add_light(&b, q, &d0);                                                         \
        }                                                                                  \
    })
#elif defined(AVX512_CPU)
/* in the loop, before lights k and k + 1: d0 and d1 hold lights k - 2 and k - 1's dir */
#define SUM_UNRANGED(total, q, n, dir, table, count)                                       \
    SUM_BLOCKS(total, n, k0_, k1_, {                                                       \
        int k = k0_;                                                                       \
        light_dir d0;   /* one declaration a line: a comma would split SUM_BLOCKS' argument */ \
        light_dir d1;                                                                      \
        if (k + 1 < k1_) {                                                                 \
            dir(&d0, q, table, count, k);                                                  \
            dir(&d1, q, table, count, k + 1);                                              \
            for (k += 2; k + 1 < k1_; k += 2) {                                            \
                light_dir d2;                                                              \
                light_dir d3;                                                              \
                dir(&d2, q, table, count, k);                                              \
                dir(&d3, q, table, count, k + 1);                                          \
                add_light(&b, q, &d0);                                                     \
                add_light(&b, q, &d1);                                                     \
                d0 = d2;                                                                   \
                d1 = d3;                                                                   \
            }                                                                              \
            add_light(&b, q, &d0);                                                         \
            add_light(&b, q, &d1);                                                         \
        }                                                                                  \
        if (k < k1_) {                                                                     \
            dir(&d0, q, table, count, k);                                                  \
            add_light(&b, q, &d0);                                                         \
        }                                                                                  \
    })
#else
#define SUM_UNRANGED(total, q, n, dir, table, count)                                       \
    SUM_LIGHTS(total, n, k, {                                                              \
        light_dir d0;                                                                      \
        dir(&d0, q, table, count, k);                                                      \
        add_light(&b, q, &d0);                                                             \
    })
#endif

/* Attenuation of ranged light k at L = u (unnormalised), d^2 = |u|^2, inv = rsqrt(d^2):
 *   linear:  clamp(b - d a, 0, 1), d = d^2 * rsqrt(d^2)
 *   inverse-square:  saturate(1 - d^2 (d^2 / r^4))^2 * (d^2 > d_min^2 ? rsqrt(d^2)^2 :
 *                    1/d_min^2); d^2 (d^2 c4) cannot overflow to inf*0 for c4 = 0
 *                    (precision: rsqrt(d^2)^2 carries twice the rsqrt error, fast: 5e-6)
 *   spot:  t = clamp((cos_t - cos_o) * scale, 0, 1), t^2 (3 - 2t)
 * linear, invsq, spot: compile-time constants, which terms are computed (ranged_att: those the
 * variant compiles in, RANGE_LINEAR, RANGE_INVSQ, HAS_SPOT; kernels/shadow.h: all three).
 * EB_ATT: *att_err gets att's absolute error (kernels/bound.h; the ramps' errors, the rest of
 * att relative); otherwise it is left as it is. */
INLINE realv light_att(const pixels *q, __global const real *rl, int count, int k,
                              realv ux, realv uy, realv uz, realv d2, realv inv,
                              const int linear, const int invsq, const int spot,
                              realv *att_err) {
    realv att = (realv)(R(1));
#if defined(EB_ATT)
    realv ea = R(0);
#endif
    if (linear) {
        realv t = LROW(rl, count, RL_LIN_B, k) - (d2 * inv) * LROW(rl, count, RL_LIN_A, k);
#if defined(EB_ATT)
        ea = eb_linear(t, d2 * inv, LROW(rl, count, RL_LIN_A, k), LROW(rl, count, RL_LIN_B, k),
                       q->pn);
#endif
        t = WHERE(t < R(1), t, R(1));
        att = POS(t);
    }
    if (invsq) {
        const realv w = POS(R(1) - d2 * (d2 * LROW(rl, count, RL_INV_R4, k)));
        realv iq = WHERE(d2 > LROW(rl, count, RL_DMIN2, k), inv * inv,
                         (realv)(LROW(rl, count, RL_INV_DMIN2, k)));
        iq = (LROW(rl, count, RL_INVSQ, k) != R(0)) ? iq : (realv)(R(1));
        att *= w * w * iq;
#if defined(EB_ATT)
        ea *= w * w * iq;
#endif
    }
    if (spot) {
        const realv ct = -(ux * LROW(rl, count, RL_AXIS, k) + uy * LROW(rl, count, RL_AXIS + 1, k)
                           + uz * LROW(rl, count, RL_AXIS + 2, k)) * inv;
        realv t = (ct - LROW(rl, count, RL_COS_OUTER, k)) * LROW(rl, count, RL_SPOT_SCALE, k);
        t = POS(WHERE(t < R(1), t, R(1)));
        const realv sp = t * t * (R(3) - R(2) * t);
#if defined(EB_ATT)
        /* (att + ea)(sp + es) - att sp: the product of the two ramps' errors */
        const realv es = eb_spot(ct, LROW(rl, count, RL_COS_OUTER, k),
                                 LROW(rl, count, RL_SPOT_SCALE, k), q->pn, inv);
        ea = ea * (sp + es) + att * es;
#endif
        att *= sp;
    }
#if defined(EB_ATT)
    *att_err = ea;
#else
    (void)q; (void)att_err;
#endif
    return att;
}
#if defined(RANGE_LINEAR)
#define ATT_LINEAR 1
#else
#define ATT_LINEAR 0
#endif
#if defined(RANGE_INVSQ)
#define ATT_INVSQ 1
#else
#define ATT_INVSQ 0
#endif
#if defined(HAS_SPOT)
#define ATT_SPOT 1
#else
#define ATT_SPOT 0
#endif
/* the terms this variant compiles in */
INLINE realv ranged_att(const pixels *q, __global const real *rl, int count, int k,
                               realv ux, realv uy, realv uz, realv d2, realv inv,
                               realv *att_err) {
    return light_att(q, rl, count, k, ux, uy, uz, d2, inv, ATT_LINEAR, ATT_INVSQ, ATT_SPOT,
                     att_err);
}

/* Ranged light k's first half: its unnormalised L = u, d^2, N.L |L|, the range mask and the
 * skip test (reach). The range test d^2 <= r^2 is on d^2 itself (no rsqrt error): beyond
 * the range exactly 0. masked (a compile-time constant at each call): lane_off is added to
 * d^2 before the test (TILED: NaN on the lanes outside the current tile segment, so the
 * test fails and they get exactly nothing from this list; not +inf, which would pass inf <=
 * r^2 = inf for an unbounded spot); unmasked, d^2 is tested as it is (no addition). A light
 * that no lane has both in range and in front (N.u > 0, the sign of N.L before the rsqrt)
 * is skipped: every lane would add an exact 0 (not lit: N.L <= 0 or NaN; out of range: att
 * selected to 0), so the sums are the same bits. Most of a tile list's lights miss most of
 * its 16-pixel rows (ISPC's scene: 30% of the pairs). */
typedef struct {
    realv ux, uy, uz, d2, nu;
    intv inr;
    int reach;
    __global const real *l;   /* the light's rows: l[row * count] */
} ranged_geom;

INLINE void ranged_geometry(ranged_geom *g, const pixels *q, __global const real *rl,
                            int count, int k, const int masked, realv lane_off) {
    g->l = rl + k;
    g->ux = LROW(g->l, count, RL_POS, 0) - q->px;
    g->uy = LROW(g->l, count, RL_POS + 1, 0) - q->py;
    g->uz = LROW(g->l, count, RL_POS + 2, 0) - q->pz;
    g->d2 = g->ux * g->ux + g->uy * g->uy + g->uz * g->uz;
    g->nu = q->nx * g->ux + q->ny * g->uy + q->nz * g->uz;   /* N.L |L| */
    g->inr = (masked ? g->d2 + lane_off : g->d2) <= LROW(g->l, count, RL_R2, 0);
    g->reach = ANY(WHERE(g->inr, g->nu, R(-1)) > R(0));
}

/* ranged_light's second half, for a light that reaches */
INLINE void ranged_terms(sums *b, const pixels *q, int count, const ranged_geom *g) {
    const realv inv = RSQRT(g->d2);
    const realv ndl = g->nu * inv;
    const realv sdot = spec_dot(q, g->ux, g->uy, g->uz) * inv;
    realv att_err = R(0);   /* EB_ATT only */
    const realv att = ranged_att(q, g->l, count, 0, g->ux, g->uy, g->uz, g->d2, inv, &att_err);
    add_light_att_dot(b, q, g->l + RL_INTENSITY * count, count, ndl, sdot, g->ux * inv,
                      g->uy * inv, g->uz * inv, g->inr, att, att_err);
}

/* One ranged light k: ranged_geometry, then ranged_terms where it reaches */
INLINE void ranged_light(sums *b, const pixels *q, __global const real *rl, int count,
                                int k, const int masked, realv lane_off) {
    ranged_geom g;
    ranged_geometry(&g, q, rl, count, k, masked, lane_off);
    if (g.reach)
        ranged_terms(b, q, count, &g);
}

/* A tile list's ranged lights list[0 .. nl), unmasked: ranged_light of each (the tiled hot
 * path). On AVX-512 CPUs software-pipelined: light k + 1's geometry and skip test issue
 * before light k's terms, so the skip branch is decided a light early and the next light's
 * loads overlap this one's chain (the same operations in the same order: the same bits).
 * bench.ab, Zen 5: ISPC's scene's shading kernel 1.043-1.058x, the culled room with 1024
 * lights 1.103x. Tried (performance page): two lights ahead 0.96-0.99x against one; the four
 * stages of SUM_UNRANGED over the lights that reach 0.92x; an inner loop finding the next
 * light that reaches 0.80x. */
#if defined(AVX512_CPU)
#define SUM_RANGED_LIST(total, q, rl, list, nl, count)                                     \
    SUM_BLOCKS(total, nl, k0_, k1_, {                                                      \
        ranged_geom g0;                                                                    \
        ranged_geometry(&g0, q, rl, count, (list)[k0_], 0, (realv)(R(0)));                 \
        for (int k = k0_ + 1; k < k1_; ++k) {                                              \
            ranged_geom g1;                                                                \
            ranged_geometry(&g1, q, rl, count, (list)[k], 0, (realv)(R(0)));               \
            if (g0.reach)                                                                  \
                ranged_terms(&b, q, count, &g0);                                           \
            g0 = g1;                                                                       \
        }                                                                                  \
        if (g0.reach)                                                                      \
            ranged_terms(&b, q, count, &g0);                                               \
    })
#else
#define SUM_RANGED_LIST(total, q, rl, list, nl, count)                                     \
    SUM_LIGHTS(total, nl, k, ranged_light(&b, q, rl, count, (list)[k], 0, (realv)(R(0))))
#endif

/* The first ranged light in [k, k1) that some lane has in range and in front (ranged_light's
 * skip test, unmasked), k1 if none. A loop of this test alone keeps its few values in
 * registers; in ranged_light's own loop the compiler reloads the lit path's values on every
 * skipped light too. Brute force over many ranged lights skips most of them (ISPC's scene:
 * 97% of light-pixel pairs). */
INLINE int next_reaching(const pixels *q, __global const real *rl, int count, int k,
                                int k1) {
    for (; k < k1; ++k) {
        ranged_geom g;
        ranged_geometry(&g, q, rl, count, k, 0, (realv)(R(0)));
        if (g.reach)
            break;
    }
    return k;
}

/* ranged lights [k0, k1), unmasked (the untiled loop): only those next_reaching finds */
INLINE void ranged_span(sums *b, const pixels *q, __global const real *rl, int count,
                               int k0, int k1) {
    for (int k = next_reaching(q, rl, count, k0, k1); k < k1;
         k = next_reaching(q, rl, count, k + 1, k1))
        ranged_light(b, q, rl, count, k, 0, (realv)(R(0)));
}

/* ---- the tile lists (TILED) ----------------------------------------------------------------
 * The ranged lights a tile loops over: its list where the list holds them all, else (an
 * overflowed tile, count > capacity) every ranged light: brute force, never a drop. */
typedef struct {
    int count;                  /* lights to loop over */
    int use_list;               /* 1: light k is list[k]; 0: light k is k */
    __global const int *list;   /* the tile's list (entries at tile * (capacity + LIST_PAD)) */
} tile_span;

INLINE tile_span tile_span_of(int cnt, int capacity, int n_ranged,
                                     __global const int *list) {
    tile_span s;
    s.use_list = cnt <= capacity;
    s.count = s.use_list ? cnt : n_ranged;
    s.list = list;
    return s;
}

/* tile t of the culling pass's lists (kernels/cull.cl tile_lights) */
INLINE tile_span tile_lookup(__global const int *tile_count, __global const int *tile_list,
                                    int t, int capacity, int n_ranged) {
    return tile_span_of(tile_count[t], capacity, n_ranged,
                        tile_list + t * (capacity + LIST_PAD));
}

#endif /* PYPHONGCL_LIGHTING_H */
