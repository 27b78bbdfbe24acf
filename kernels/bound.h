/* The per-pixel error bound computed with the frame (ERROR_BOUND; pyphongcl/passes/bound.py):
 * what each pixel's |image - float64 reference| can be at most, in any channel, from the terms
 * this pixel actually sums. Off, nothing here is compiled (the variant's options are those of
 * the plain mode).
 *
 * The figures are the mode's ModeError row (pyphongcl/precision.py MODE_ERRORS, the figures
 * every kernel test asserts; tests/test_bound.py checks this copy against it):
 *   err <= atol + rtol * value + sum over lights of the exponent term
 *          classic base: n * (n_rtol kappa_k + EB_KAPPA2 (kappa_k^2 - 1)) * I_k * ks * S_k
 *          HIGH_N:       sqrt(n) * sqrt_n_rtol * kappa_k * I_k * ks * [lit_k]
 *        + the blocked summation's own error, (min(K, B) + K / B + 1) u * value
 *        + the store's rounding (half: 2^-11 value)
 * with kappa_k = max(1, 1 / |L + V|) the Blinn-Phong condition of light k at this pixel (1 for
 * Phong), I_k its intensity (times its attenuation; per channel, the largest channel's
 * bound taken), u the unit
 * roundoff of real, K the lights looped over and B = LIGHT_BLOCK. The values are the kernel's
 * own, so each is inflated where it stands for the true one: value by (1 + 2 rtol), S_k by
 * (1 + 2 n n_rtol kappa_k) (its relative error is n n_rtol kappa_k). The fast row follows
 * the build's rsqrt as precision.mode_error does (RSQRT_KIND 1, 4, 5: FAST_ACCURATE_RSQRT).
 * With spot cones or a linear falloff (EB_ATT, kernels/lighting.h) each pixel adds
 *        + sum over lights of dA_k * I_k * (N.L_k + S_k) * max(kd, c(n) ks)
 * with dA_k the absolute error of light k's attenuation (eb_spot, eb_linear below): those
 * two are ramps whose slope multiplies an absolute error of their input, which rtol (a
 * relative figure) does not cover near the ramp's ends.
 */
#ifndef PYPHONGCL_BOUND_H
#define PYPHONGCL_BOUND_H

#if defined(PRECISION_FLOAT64)
#define EB_ATOL RC(1e-14)
#define EB_RTOL RC(1e-12)
#define EB_N_RTOL RC(1e-15)
#define EB_SQRT_N_RTOL RC(5e-12)
#define EB_U RC(1.1102230246251565e-16)
#elif defined(PRECISION_FAST)
#define EB_ATOL RC(1e-5)
#define EB_RTOL RC(1e-4)
#if RSQRT_KIND == 1 || RSQRT_KIND == 4 || RSQRT_KIND == 5
#define EB_N_RTOL RC(2e-6)   /* an accurate rsqrt (precision.py FAST_ACCURATE_RSQRT) */
#else
#define EB_N_RTOL RC(2e-5)
#endif
#define EB_SQRT_N_RTOL RC(1e-5)
#define EB_U RC(5.9604645e-8)
#else
#define EB_ATOL RC(1e-6)
#define EB_RTOL RC(1e-5)
#define EB_N_RTOL RC(1e-6)
#define EB_SQRT_N_RTOL RC(1e-6)
#define EB_U RC(5.9604645e-8)
#endif

/* Blinn-Phong's classic base: the relative error of N.H is n_rtol * kappa (the test figures,
 * measured over random geometry up to kappa 5) plus EB_KAPPA2 * (kappa^2 - 1): |L + V|^2 = 2 + 2 L.V cancels, so L.V's absolute error (its roundings,
 * ~4u, and the light loop's rsqrt error r in L) is 2 (4u + r) kappa^2 relative in |L + V|^2,
 * (4u + r) kappa^2 in N.H (a per-pixel exponent of 89 at kappa 17 exceeded the kappa-only
 * figure by 2.5% on the gpu target). r: float32 1.53 ulp (1.8e-7), fast 2.9e-7 (accurate
 * kinds) or 2.5e-6 (the bit trick), float64 ~2 ulp; each EB_KAPPA2 rounds 4u + r up. */
#if defined(PRECISION_FLOAT64)
#define EB_KAPPA2 RC(1e-15)
#elif defined(PRECISION_FAST) && (RSQRT_KIND == 1 || RSQRT_KIND == 4 || RSQRT_KIND == 5)
#define EB_KAPPA2 RC(6e-7)
#elif defined(PRECISION_FAST)
#define EB_KAPPA2 RC(3e-6)
#else
#define EB_KAPPA2 RC(5e-7)
#endif

/* ---- the attenuation's error (EB_ATT) ---------------------------------------------------
 * The spot cone t = clamp((cos_t - cos_outer) * spot_scale), spot = t^2 (3 - 2t), and the
 * linear falloff clamp(b - d a) are ramps of slope up to 1.5 spot_scale (2^100 for a hard
 * edge) and a = 1 / (range - falloff_start) in their inputs cos_t = -L.axis and d = |L|,
 * whose errors are absolute: the light loop's RSQRT (relative error EB_RSQRT; the bit
 * trick's 2.46e-6 at slope 6 is 1.5e-5 of the light, above fast's rtol wherever att is below
 * 0.15) and the rounding of the camera-relative
 * positions to real: L = light - P moves by |dL| <= u (|light| + |P|) <= u (2 |P| + d) at
 * distance d = |L|. Both ramps are monotone, so the true value lies between the ramp at the
 * input's two ends, [x - dx, x + dx]: the error is at most their difference (0 where the
 * whole interval is clamped: deep inside a hard-edged cone nothing is added). The roundings
 * of t itself (relative) stay in rtol.
 *   d cos_t <= c0 + s x / (1 - x),  c0 = EB_RSQRT |cos_t| + 10 u,  x = |dL| / d
 *              = u (2 |P| / d + 1): |grad cos_t| = sin_t / |L|, |L| >= d - |dL| on the way,
 *              sin_t <= 1.25 - cos_t^2 (sqrt(y) <= y + 1/4) plus its change on the way,
 *              2 (c0 + 2 x), at most 1; x / (1 - x) <= x + 2 x^2 for x <= 1/2, else cos_t
 *              may be anything: 2. 10 u rounds up the dot product's, |L|^2's, the axis' and
 *              cos_outer's roundings.
 *   d d     <= d (EB_RSQRT + 8 u) + 2 u |P|               (and b's rounding, u b)
 * |P|: pixels.pn. RSQRT_KIND's figures are those tests/test_pow_poly.py asserts on the device
 * (kernels/common.h); 0 is IEEE 1/sqrt, two roundings (1.5 ulp: correctly rounded sqrt and
 * division, spec.py correct_div_sqrt, as float32's figures assume). */
#if defined(PRECISION_FLOAT64)
#define EB_RSQRT RC(3.4e-16)
#elif RSQRT_KIND == 0
#define EB_RSQRT RC(1.8e-7)
#elif RSQRT_KIND == 1
#define EB_RSQRT RC(1.33e-7)
#elif RSQRT_KIND == 3
#define EB_RSQRT RC(2.47e-6)
#elif RSQRT_KIND == 4
#define EB_RSQRT RC(2.4e-7)
#elif RSQRT_KIND == 5
#define EB_RSQRT RC(2.92e-7)
#elif RSQRT_KIND == 6
#define EB_RSQRT RC(7.5e-8)
#elif RSQRT_KIND == 7
#define EB_RSQRT RC(8.94e-8)
#endif

/* |x| without a built-in (the light loop's path, kernels/common.h) */
INLINE realv eb_abs(realv x) { return WHERE(x < R(0), -x, x); }
INLINE realv eb_clamp01(realv x) { return POS(WHERE(x < R(1), x, R(1))); }

/* The spot factor's error, of cos_t = ct (computed) with the light's cos_outer co and
 * spot_scale sc, |P| = pn and inv = 1/d: smoothstep's rise over the input's interval, at
 * most its steepest slope there, 6 t (1 - t), times the interval's width in t */
INLINE realv eb_spot(realv ct, real co, real sc, realv pn, realv inv) {
    const realv x = EB_U * (R(2) * pn * inv + R(1));
    const realv c0 = EB_RSQRT * eb_abs(ct) + R(10) * EB_U;
    realv sn = RC(1.25) - ct * ct + R(2) * (c0 + R(2) * x);
    sn = WHERE(sn < R(1), sn, R(1));
    const realv dc = c0 + WHERE(x < RC(0.5), sn * (x + R(2) * x * x), R(2));
    const realv lo = eb_clamp01((ct - dc - co) * sc), hi = eb_clamp01((ct + dc - co) * sc);
    const realv m = WHERE(hi < RC(0.5), hi * (R(1) - hi),
                          WHERE(lo > RC(0.5), lo * (R(1) - lo), RC(0.25)));
    return R(6) * m * (hi - lo);
}

/* The linear falloff's error, of t = b - d a (computed, unclamped) at distance d: the
 * clamp's rise over t's interval (no error for the neutral a = 0, b = 1 of other lights) */
INLINE realv eb_linear(realv t, realv d, real a, real b, realv pn) {
    const realv dt = a * (d * (EB_RSQRT + R(8) * EB_U) + R(2) * EB_U * pn)
                     + (a != R(0) ? EB_U * b : R(0));
    return eb_clamp01(t + dt) - eb_clamp01(t - dt);
}

/* What light k adds to the exponent term. Its error per unit of n is the light's specular
 * weight s_k (attenuation included) times f(kappa_k) = n_rtol kappa_k + EB_KAPPA2 (kappa_k^2 - 1)
 * (Blinn-Phong; Phong: kappa = 1, f = n_rtol). f increases with kappa, so the sum over lights
 * is at most f(kmax) times the specular sums themselves, kmax the largest kappa of a light that
 * adds a specular term (s > 0): pixel_bound reads sr, sg, sb, and per light only kmax is kept
 * (one max: the rsqrt is spec_base's, the compiler shares it). Unmasked, the lights behind the
 * surface (L near -V, kappa large, s = 0) would inflate every pixel's bound for nothing.
 * HIGH_N: the complement's error is sqrt(n) sqrt_n_rtol kappa_k on the weight S = 1 would give
 * where it is lit (peak), summed per channel; kmax masked by peak > 0.
 * kappa is capped at 2^60 in pixel_bound (L = -V: 1/0; nothing is promised there). */
#if defined(MODEL_PHONG)
#define EB_KMAX(b, mask, sdot)
#else
#define EB_KMAX(b, mask, sdot) do {                                                 \
        const realv kappa_ = WHERE((mask) > R(0), RSQRT(POS(R(2) + R(2) * (sdot))), R(0)); \
        (b)->kmax = WHERE(kappa_ > (b)->kmax, kappa_, (b)->kmax);                   \
    } while (0)
#endif
#if defined(HIGH_N)
#define EB_LIGHT(b, q, ir, ig, ib, s, peak, sdot) do {                              \
        (b)->ebr += (ir) * (peak); (b)->ebg += (ig) * (peak); (b)->ebb += (ib) * (peak); \
        EB_KMAX(b, peak, sdot);                                                     \
    } while (0)
#else
#define EB_LIGHT(b, q, ir, ig, ib, s, peak, sdot) EB_KMAX(b, s, sdot)
#endif

#endif /* PYPHONGCL_BOUND_H */
