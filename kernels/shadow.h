/* Shadowed lights (HAS_SHADOWS): what one shadowed light adds to the light sums (shadow_light,
 * summed by kernels/phong.cl's shade in its own loop after the unshadowed lights): its diffuse
 * and specular times its visibility in [0, 1] from its shadow map. Host: pyphongcl/shadows.py
 * (the conventions, the packing) and pyphongcl/passes/shading.py. Variants without
 * HAS_SHADOWS compile none of this. Inputs (tables, kernels/phong.cl's scene and buffers):
 *
 *   shadow_lights   SHADOW_LIGHTS rows (layout.h SL_*) of n_shadow lights: a point flag
 *                   (0: directional, pos = the to-light unit vector), the RANGED_LIGHTS
 *                   rows from SL_RANGED (neutral for directional and unranged lights), the
 *                   map's first face and face count, texels per face, the PCF size n, the
 *                   depth bias and the normal offset (texels)
 *   shadow_faces    SHADOW_FACES rows (SF_*) of n_shadow_faces faces: clip = M (p, 1) for p
 *                   in the device frame (row-major 4x4), and the device-frame size of one
 *                   texel at clip w = 1
 *   shadow_faces_i  SHADOW_FACES_I (SFI_*): each face's first texel in shadow_depth
 *   shadow_depth    float texels, each face in SHADOW_BLOCK x SHADOW_BLOCK blocks (one cache
 *                   line each), blocks row by row from the top (NDC y = +1): texel (i, j) at
 *                   ((j / B) * ceil(W / B) + i / B) B^2 + (j % B) B + i % B
 *
 * Visibility of a point p with unit normal N for a light with N.L = c (cos theta):
 *   face: among the light's faces whose frustum holds p (w > 0, |x|, |y| <= w, 0 <= z <= w),
 *         the one where p lies farthest from the edges (largest 1 - max(|x|, |y|) / w); no
 *         face: visibility 1 (outside every frustum, nothing is known to occlude it)
 *   normal offset: p' = p + N * o * t * w * (1 + (n - 1) / 2) * sin(theta), t the face's
 *         texel size at w = 1, o the offset in texels: the receiver is moved off its own
 *         surface by more than the depth its PCF footprint spans (clip' = clip + delta M N)
 *   texel coordinates  s = (x'/w' + 1) W / 2, r = (1 - y'/w') H / 2 (texel centres at
 *         i + 0.5); receiver depth z = z'/w' - bias
 *   PCF: the n x n texels from floor(s + 0.5 - n/2), floor(r + 0.5 - n/2) on (clamped to
 *         the face), each lit where z <= depth; visibility = lit taps / n^2
 * pyphongcl.reference.shadow_visibility is the same in float64.
 */
#ifndef PYPHONGCL_SHADOW_H
#define PYPHONGCL_SHADOW_H

/* floor(x) as an integer vector, without built-ins (PoCL calls them out of line). x is
 * clamped by the caller to a few thousand: x + 1.5 * 2^23 (2^52) rounds to an integer whose
 * low mantissa bits hold round(x). */
#if LANES == 1
INLINE intv shadow_floor(realv x) { return (intv)floor(x); }
#else
#if defined(PRECISION_FLOAT64)
#define SHADOW_MAGIC RC(6755399441055744.0)
#else
#define SHADOW_MAGIC RC(12582912.0)
#endif
INLINE intv shadow_floor(realv x) {
    const realv big = x + SHADOW_MAGIC;
    const intv r = AS_INTV(big) - AS_INTV((realv)(SHADOW_MAGIC));
    return WHERE(big - SHADOW_MAGIC > x, r - 1, r);
}
#endif

#if defined(__AVX2__) && LANES == 16 && !defined(PRECISION_FLOAT64)
INLINE realv shadow_gather(__global const float *t, intv at) {
    const float8 all = as_float8((int8)(-1));
    return (float16)(__builtin_ia32_gatherd_ps256((float8)(0.0f), t, at.lo, all, 4),
                     __builtin_ia32_gatherd_ps256((float8)(0.0f), t, at.hi, all, 4));
}
#else
#define shadow_gather(t, at) GATHER(t, at)
#endif

INLINE intv shadow_clampi(intv i, int hi) {
    i = WHERE(i < 0, (intv)(0), i);
    return WHERE(i > hi, (intv)(hi), i);
}

/* visibility of shadowed light k at the work-item's pixels (ndl: N.L, the lit lanes' > 0) */
INLINE realv shadow_visibility(const pixels *q, realv ndl, __global const real *sl,
                                      int count, int k, __global const real *sf, int n_faces,
                                      __global const int *sfi, __global const float *depth) {
    const int f0 = (int)LROW(sl, count, SL_FACE0, k), nf = (int)LROW(sl, count, SL_FACES, k);
    const int wi = (int)LROW(sl, count, SL_WIDTH, k), hi = (int)LROW(sl, count, SL_HEIGHT, k);
    const int n = (int)LROW(sl, count, SL_PCF, k);
    /* the chosen face: margin bm / bw (no division: compare m bw > bm w), its clip position,
     * the clip image of N, its texel size and first texel */
    realv bm = (realv)(R(-1)), bw = (realv)(R(1));
    realv cx = R(0), cy = R(0), cz = R(0), cw = R(1), mx = R(0), my = R(0), mz = R(0);
    realv mw = R(0), texel = R(0);
    intv off = (intv)(0);
    if (nf == 1) {   /* one face (spot and directional lights): no choice to make */
#define SHADOW_M(i) LROW(sf, n_faces, SF_M + (i), f0)
        cx = SHADOW_M(0) * q->px + SHADOW_M(1) * q->py + SHADOW_M(2) * q->pz + SHADOW_M(3);
        cy = SHADOW_M(4) * q->px + SHADOW_M(5) * q->py + SHADOW_M(6) * q->pz + SHADOW_M(7);
        cz = SHADOW_M(8) * q->px + SHADOW_M(9) * q->py + SHADOW_M(10) * q->pz + SHADOW_M(11);
        cw = SHADOW_M(12) * q->px + SHADOW_M(13) * q->py + SHADOW_M(14) * q->pz + SHADOW_M(15);
        const realv ax = WHERE(cx < R(0), -cx, cx), ay = WHERE(cy < R(0), -cy, cy);
        bm = WHERE((cw > R(0)) & (cz >= R(0)) & (cz <= cw), cw - WHERE(ax > ay, ax, ay),
                   (realv)(R(-1)));
        mx = SHADOW_M(0) * q->nx + SHADOW_M(1) * q->ny + SHADOW_M(2) * q->nz;
        my = SHADOW_M(4) * q->nx + SHADOW_M(5) * q->ny + SHADOW_M(6) * q->nz;
        mz = SHADOW_M(8) * q->nx + SHADOW_M(9) * q->ny + SHADOW_M(10) * q->nz;
        mw = SHADOW_M(12) * q->nx + SHADOW_M(13) * q->ny + SHADOW_M(14) * q->nz;
        texel = (realv)(LROW(sf, n_faces, SF_TEXEL, f0));
        off = (intv)(sfi[SFI_TEXEL0 * n_faces + f0]);
#undef SHADOW_M
    }
    for (int f = f0; nf > 1 && f < f0 + nf; ++f) {
#define SHADOW_M(i) LROW(sf, n_faces, SF_M + (i), f)
        const realv x = SHADOW_M(0) * q->px + SHADOW_M(1) * q->py + SHADOW_M(2) * q->pz + SHADOW_M(3);
        const realv y = SHADOW_M(4) * q->px + SHADOW_M(5) * q->py + SHADOW_M(6) * q->pz + SHADOW_M(7);
        const realv z = SHADOW_M(8) * q->px + SHADOW_M(9) * q->py + SHADOW_M(10) * q->pz + SHADOW_M(11);
        const realv w = SHADOW_M(12) * q->px + SHADOW_M(13) * q->py + SHADOW_M(14) * q->pz + SHADOW_M(15);
        const realv ax = WHERE(x < R(0), -x, x), ay = WHERE(y < R(0), -y, y);
        const realv m = w - WHERE(ax > ay, ax, ay);
        const intv better = (w > R(0)) & (m >= R(0)) & (z >= R(0)) & (z <= w) & (m * bw > bm * w);
        bm = WHERE(better, m, bm); bw = WHERE(better, w, bw);
        cx = WHERE(better, x, cx); cy = WHERE(better, y, cy);
        cz = WHERE(better, z, cz); cw = WHERE(better, w, cw);
        mx = WHERE(better, SHADOW_M(0) * q->nx + SHADOW_M(1) * q->ny + SHADOW_M(2) * q->nz, mx);
        my = WHERE(better, SHADOW_M(4) * q->nx + SHADOW_M(5) * q->ny + SHADOW_M(6) * q->nz, my);
        mz = WHERE(better, SHADOW_M(8) * q->nx + SHADOW_M(9) * q->ny + SHADOW_M(10) * q->nz, mz);
        mw = WHERE(better, SHADOW_M(12) * q->nx + SHADOW_M(13) * q->ny + SHADOW_M(14) * q->nz, mw);
        texel = WHERE(better, (realv)(LROW(sf, n_faces, SF_TEXEL, f)), texel);
        off = WHERE(better, (intv)(sfi[SFI_TEXEL0 * n_faces + f]), off);
#undef SHADOW_M
    }
    const intv have = bm >= R(0);
    /* normal offset (sin theta = sqrt(1 - c^2), 0 where c >= 1) */
    const realv c = WHERE(ndl < R(1), ndl, R(1));
    const realv s2 = R(1) - c * c;
    const realv sin_t = WHERE(s2 > R(0), s2 * RSQRT(s2), R(0));
    const realv delta = LROW(sl, count, SL_NORMAL_OFFSET, k) * (R(1) + R(n - 1) * RC(0.5))
                        * texel * cw * sin_t;
    const realv w2 = cw + delta * mw;
    const realv iw = R(1) / WHERE(w2 > R(0), w2, R(1));
    const real hw = RC(0.5) * (real)wi, hh = RC(0.5) * (real)hi;
    realv s = ((cx + delta * mx) * iw + R(1)) * hw;
    realv r = (R(1) - (cy + delta * my) * iw) * hh;
    const realv zr = (cz + delta * mz) * iw - LROW(sl, count, SL_BIAS, k);
    /* clamped (NaN too) before the integer conversion; the taps are clamped to the face */
    s = WHERE(s > R(-4), s, R(-4)); s = WHERE(s < (real)(wi + 4), s, (real)(wi + 4));
    r = WHERE(r > R(-4), r, R(-4)); r = WHERE(r < (real)(hi + 4), r, (real)(hi + 4));
    const real lo = RC(0.5) - RC(0.5) * (real)n;
    const intv i0 = shadow_floor(s + lo), j0 = shadow_floor(r + lo);
    realv lit = R(0);
    /* blocked texel index: a row part and a column part, (B = SHADOW_BLOCK a power of two) */
    const int wblocks = (wi + SHADOW_BLOCK - 1) / SHADOW_BLOCK;
    for (int dj = 0; dj < n; ++dj) {
        const intv j = shadow_clampi(j0 + dj, hi - 1);
        const intv row = off + (j / SHADOW_BLOCK) * (wblocks * SHADOW_BLOCK * SHADOW_BLOCK)
                         + (j & (SHADOW_BLOCK - 1)) * SHADOW_BLOCK;
        for (int di = 0; di < n; ++di) {
            const intv i = shadow_clampi(i0 + di, wi - 1);
            const intv at = row + (i / SHADOW_BLOCK) * (SHADOW_BLOCK * SHADOW_BLOCK)
                            + (i & (SHADOW_BLOCK - 1));
            const realv d = shadow_gather(depth, at);
            lit += WHERE(zr <= d, (realv)(R(1)), (realv)(R(0)));
        }
    }
    return WHERE(have, lit * (R(1) / (real)(n * n)), R(1));
}

/* shadowed light k: its RANGED_LIGHTS rows (from SL_RANGED) attenuate it as a ranged light
 * with every falloff term (a few lights: the neutral coefficients of the terms a light lacks
 * cost nothing that matters); its map's visibility multiplies that */
INLINE void shadow_light(sums *b, const pixels *q, __global const real *sl, int count,
                                int k, __global const real *sf, int n_faces,
                                __global const int *sfi, __global const float *depth) {
    __global const real *rl = sl + SL_RANGED * count;   /* RL_* rows of the same lights */
    const real lx = LROW(rl, count, RL_POS, k), ly = LROW(rl, count, RL_POS + 1, k);
    const real lz = LROW(rl, count, RL_POS + 2, k);
    realv ux, uy, uz, d2, inv;
    if (LROW(sl, count, SL_POINT, k) != R(0)) {
        ux = lx - q->px; uy = ly - q->py; uz = lz - q->pz;
        d2 = ux * ux + uy * uy + uz * uz;
        inv = RSQRT(d2);
    } else {   /* directional: pos is the unit vector toward the light */
        ux = (realv)(lx); uy = (realv)(ly); uz = (realv)(lz);
        d2 = (realv)(R(0)); inv = (realv)(R(1));
    }
    const realv ndl = (q->nx * ux + q->ny * uy + q->nz * uz) * inv;
    const realv ldv = (ux * q->vx + uy * q->vy + uz * q->vz) * inv;
    const intv inr = d2 <= LROW(rl, count, RL_R2, k);
    realv att_err = R(0);   /* EB_ATT only (kernels/bound.h) */
    realv att = light_att(q, rl, count, k, ux, uy, uz, d2, inv, 1, 1, 1, &att_err);
    /* the map only where the light reaches (lit, in range, inside the cone: most pixels
     * are outside a spot light's cone) */
    if (ANY((ndl > R(0)) & inr & (att > R(0)))) {
        const realv vis = shadow_visibility(q, ndl, sl, count, k, sf, n_faces, sfi, depth);
        att *= vis;
        att_err *= vis;
    }
    add_light_att(b, q, rl + RL_INTENSITY * count + k, count, ndl, ldv, ux * inv, uy * inv,
                  uz * inv, inr, att, att_err);
}

#endif
