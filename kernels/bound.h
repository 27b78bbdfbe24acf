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

#if defined(MODEL_PHONG) && !defined(HIGH_N)
/* Phong's classic base: kappa = 1, so the exponent term's sum is the specular sums
 * themselves (pixel_bound reads them): nothing per light */
#define EB_LIGHT(b, q, ir, ig, ib, s, peak, sdot)
#else
/* What light k of intensity (ir, ig, ib) adds to the exponent term's sums, per channel: its
 * specular weight s as summed (attenuation included) times the relative error per unit of n,
 * n_rtol kappa + EB_KAPPA2 (kappa^2 - 1) (Blinn-Phong; Phong: n_rtol); HIGH_N: the weight S = 1
 * would give where it is lit (peak) times kappa (before sqrt(n) * sqrt_n_rtol). sdot =
 * spec_dot(L); kmax keeps the largest kappa (S_k's inflation, pixel_bound). */
#if defined(HIGH_N)
#define EB_W(s, peak, kappa) ((peak) * (kappa))
#else
#define EB_W(s, peak, kappa) ((s) * ((kappa) * (EB_N_RTOL + EB_KAPPA2 * (kappa)) - EB_KAPPA2))
#endif
#if defined(MODEL_PHONG)
#define EB_KAPPA(sdot) ((realv)(R(1)))
#else
#define EB_KAPPA(sdot) eb_kappa(sdot)
#endif
#define EB_LIGHT(b, q, ir, ig, ib, s, peak, sdot) do {                              \
        const realv kappa_ = EB_KAPPA(sdot);                                        \
        const realv w_ = EB_W((s), (peak), kappa_);                                 \
        (b)->ebr += (ir) * w_; (b)->ebg += (ig) * w_; (b)->ebb += (ib) * w_;        \
        (b)->kmax = WHERE((b)->kmax > kappa_, (b)->kmax, kappa_);                   \
    } while (0)
#endif

#endif /* PYPHONGCL_BOUND_H */
