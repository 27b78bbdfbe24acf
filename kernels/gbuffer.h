/* The per-pixel work of the G-buffer upload (kernels/gbuffer.cl planarize, one pixel a
 * work-item; kernels/gbuffer16.cl planarize16, sixteen): the bit tests and the exact scaling of
 * the input values, and planarize_one, which does one pixel. Types from kernels/real.h. */
#ifndef PYPHONGCL_GBUFFER_H
#define PYPHONGCL_GBUFFER_H

#include "real.h"

/* Bits of the input and output reals. PoCL calls isfinite, ilogb, ldexp and fmax out of line
 * (a call per value, and a loop with calls is not vectorised): on the bits the planarize loop
 * has none (960x600 normals, float64 in: 8.6 -> see the performance page). */
#if defined(INPUT_FLOAT64)
typedef long in_bits;
#define IN_BITS(x) as_long(x)
#define IN_REAL(b) as_double(b)
#define IN_SHIFT 52
#define IN_BIAS 1023L
#else
typedef int in_bits;
#define IN_BITS(x) as_int(x)
#define IN_REAL(b) as_float(b)
#define IN_SHIFT 23
#define IN_BIAS 127
#endif
#define IN_EXP(x) ((IN_BITS(x) >> IN_SHIFT) & (2 * IN_BIAS + 1))   /* biased; all ones: inf/NaN */
#if defined(PRECISION_FLOAT64)
#define REAL_FINITE(x) ((as_long(x) & 0x7ff0000000000000L) != 0x7ff0000000000000L)
#else
#define REAL_FINITE(x) ((as_int(x) & 0x7f800000) != 0x7f800000)
#endif

/* w / 2^ilogb(m), exactly as ldexp(w, -ilogb(m)) (m > 0 finite, the largest |w| of the pixel):
 * a product with the power of two itself where 2^-e is a normal number (the result is then
 * the correctly rounded one ldexp gives), else (m subnormal, or m >= 2^IN_BIAS) ldexp */
static inline in_real scale_down(in_real w, in_real m)
{
    const in_bits b = IN_EXP(m);
    if (b >= 1 && b <= 2 * IN_BIAS - 1)
        return w * IN_REAL((in_bits)(2 * IN_BIAS - b) << IN_SHIFT);
    return ldexp(w, -ilogb(m));
}

/* pixel i of planarize (C channels): its planes' values written, `bad` marked, and its
 * contributions to the counters added to *n_nonfinite, *n_negative, *any_positive and
 * *max_bits (a max) */
static inline void planarize_one(__global const in_real *src, const int C, const int i,
                                 const int npix, const int plane, const in_real ox,
                                 const in_real oy, const in_real oz, const int scale_pow2,
                                 const int count_zero, __global const int *ids,
                                 __global real *dst, __global uchar *bad, int *n_nonfinite,
                                 int *n_negative, int *any_positive, int *max_bits)
{
    real v[3] = {0, 0, 0};
    const int valid = i < npix && ids[i] >= 0;
    if (i < npix) {
        const in_real origin[3] = {ox, oy, oz};
        in_real w[3] = {0, 0, 0};
        int finite = 1, negative = 0, positive = 0;
        for (int c = 0; c < C; ++c) {
            in_real x = src[i * C + c];
            finite &= IN_EXP(x) != 2 * IN_BIAS + 1;
            negative |= x < 0;
            positive |= x > 0;
            w[c] = x - origin[c];
        }
        /* scaled in the input type, before the rounding to real: a float64 normal of
         * length 1e300 still becomes a finite float32 direction */
        if (scale_pow2 && finite) {
            in_real m = 0;
            for (int c = 0; c < C; ++c) {
                const in_real a = w[c] < 0 ? -w[c] : w[c];
                m = a > m ? a : m;
            }
            if (m > 0)
                for (int c = 0; c < C; ++c) w[c] = scale_down(w[c], m);
        }
        /* a finite input beyond the real range becomes inf here: counted as non-finite */
        for (int c = 0; c < C; ++c) {
            v[c] = (real)w[c];
            finite &= REAL_FINITE(v[c]);
        }
        if (!finite) {
            bad[i] = 1;
            for (int c = 0; c < C; ++c) v[c] = 0;
        }
        if (valid) {
            *n_nonfinite += !finite;
            int neg = negative;
            if (count_zero) {   /* a zero vector (the camera at the point, a zero view) */
                int zero = 1;
                for (int c = 0; c < C; ++c) zero &= v[c] == 0;
                neg = finite && zero;
            }
            *n_negative += neg;
            *any_positive |= positive;
            if (finite)
                for (int c = 0; c < C; ++c) {   /* |v| as float32, its bits */
                    const int bits = as_int((float)v[c]) & 0x7fffffff;
                    *max_bits = bits > *max_bits ? bits : *max_bits;
                }
        }
    }
    if (i < plane)
        for (int c = 0; c < C; ++c) dst[c * plane + i] = v[c];
}

#endif
