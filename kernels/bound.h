/* The per-pixel error bound computed with the frame (ERROR_BOUND; pyphongcl/passes/bound.py):
 * what each pixel's |image - float64 reference| can be at most, in any channel, from the terms
 * this pixel actually sums. Off, nothing here is compiled (the variant's options are those of
 * the plain mode).
 *
 * The figures are the mode's ModeError row (pyphongcl/precision.py MODE_ERRORS, the figures
 * every kernel test asserts; tests/test_bound.py checks this copy against it):
 *   err <= atol + rtol * value + sum over lights of the exponent term
 *          classic base: n * n_rtol * kappa_k * Imax_k * ks * S_k
 *          HIGH_N:       sqrt(n) * sqrt_n_rtol * kappa_k * Imax_k * ks * [lit_k]
 *        + the blocked summation's own error, (min(K, B) + K / B + 1) u * value
 *        + the store's rounding (half: 2^-11 value)
 * with kappa_k = max(1, 1 / |L + V|) the Blinn-Phong condition of light k at this pixel (1 for
 * Phong), Imax_k the largest of its rgb intensities (times its attenuation), u the unit
 * roundoff of real, K the lights looped over and B = LIGHT_BLOCK. The values are the kernel's
 * own, so each is inflated where it stands for the true one: value by (1 + 2 rtol), S_k by
 * (1 + 2 n n_rtol kappa_k) (its relative error is n n_rtol kappa_k). The fast row follows
 * the build's rsqrt as precision.mode_error does (RSQRT_KIND 1, 4, 5: FAST_ACCURATE_RSQRT).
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

/* the Blinn-Phong condition max(1, 1/|L + V|) from sdot = L.V (the same rsqrt as spec_base:
 * the compiler shares it), capped at 2^60 (L = -V: 1/0; the bound is then ~2^60 times the
 * term, nothing is promised, and 0 * kappa stays 0) */
static inline realv eb_kappa(realv sdot) {
    const realv k = RSQRT(POS(R(2) + R(2) * sdot));
    const realv c = WHERE(k > R(1), k, R(1));
    return WHERE(c < RC(1.152921504606846976e18), c, RC(1.152921504606846976e18));
}

/* the largest of a light's rgb intensities (no built-in on the light loop's path) */
static inline real eb_max3(real r, real g, real b) {
    const real m = r > g ? r : g;
    return m > b ? m : b;
}

#if defined(MODEL_PHONG) && !defined(HIGH_N)
/* Phong's classic base: kappa = 1, so the exponent term's sum is the specular sums
 * themselves (pixel_bound reads them): nothing per light */
#define EB_LIGHT(b, q, imax, s, peak, sdot)
#else
/* What light k adds to the exponent term's sum (before n * n_rtol or sqrt(n) * sqrt_n_rtol and
 * ks): imax its largest intensity, s its specular weight as summed (attenuation included),
 * peak the weight S = 1 would give where it is lit (HIGH_N), sdot = spec_dot(L); eb_kmax keeps
 * the largest kappa (S_k's inflation, pixel_bound). */
#if defined(HIGH_N)
#define EB_WEIGHT(s, peak) (peak)
#else
#define EB_WEIGHT(s, peak) (s)
#endif
#if defined(MODEL_PHONG)
#define EB_LIGHT(b, q, imax, s, peak, sdot) ((b)->eb += (imax) * EB_WEIGHT((s), (peak)))
#else
#define EB_LIGHT(b, q, imax, s, peak, sdot) do {                                   \
        const realv kappa_ = eb_kappa(sdot);                                        \
        (b)->eb += (imax) * (EB_WEIGHT((s), (peak)) * kappa_);                     \
        (b)->kmax = WHERE((b)->kmax > kappa_, (b)->kmax, kappa_);                  \
    } while (0)
#endif
#endif

#endif /* PYPHONGCL_BOUND_H */
