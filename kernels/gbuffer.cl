/* G-buffer preparation: interleaved (pixels, C) inputs -> the planar layout phong.cl reads.
 *
 * Runs once per upload (pyphongcl/shader.py, Shader.upload), never per frame. Types
 * (kernels/real.h): the planes are `real` (double with PRECISION_FLOAT64, else float), the
 * interleaved input `in_real` (double with INPUT_FLOAT64, else float).
 *
 * counters (int[4], zeroed by the host):
 *   [0] non-finite values on valid pixels   [1] negative values on valid pixels; with
 *       count_zero (position, view): zero vectors on valid pixels instead
 *   [2] planarize: 1 if any value on a valid pixel is > 0;
 *       resolve_ids: 1 if any real (unpadded) pixel is background
 *   [3] resolve_ids: max material id; planarize: the bits of the largest |value| on a valid
 *       pixel, as a float32 rounded to nearest (non-negative floats order as their bits)
 * Each kernel reduces them over its work-group and adds them with atomics (group_counters.h):
 * no plain access to a counter races with another work-item's.
 */
#include "real.h"
#include "layout.h"
#include "group_counters.h"

/* material ids: copy (or 0 where no id buffer is given), pad with -1, track the max id */
__kernel void resolve_ids(__global const int *src, const int has_src, const int npix,
                          const int plane, __global int *ids, __global int *counters)
{
    GROUP_COUNTERS_SCRATCH(scratch);
    const int i = get_global_id(0);
    int id = -1;
    if (i < npix) id = has_src ? src[i] : 0;
    if (i < plane) ids[i] = id;
    /* every work-item, in range or not, reaches the group's barrier */
    group_counters(scratch, 0, 0, id < 0 && i < npix, id, counters);
}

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

/* C channels per pixel -> C planes, minus `origin` (positions only, else 0). scale_pow2: divide
 * each pixel's vector by a power of two, exactly, so that its largest component is in [1, 2):
 * |v|^2 can then neither under- nor overflow in the shading kernel (normals of length 1e-20
 * or 1e20 are still normalised correctly). `bad` marks pixels with a non-finite value. */
__kernel void planarize(__global const in_real *src, const int channels, const int npix,
                        const int plane, const in_real ox, const in_real oy, const in_real oz,
                        const int scale_pow2, const int count_zero, __global const int *ids,
                        __global real *dst, const int dst_offset, __global uchar *bad, __global int *counters)
{
    GROUP_COUNTERS_SCRATCH(scratch);
    const int i = get_global_id(0);
    real v[3] = {0, 0, 0};
    const int valid = i < npix && ids[i] >= 0;
    int n_nonfinite = 0, n_negative = 0, any_positive = 0, max_bits = -1;
    if (i < npix) {
        const in_real origin[3] = {ox, oy, oz};
        in_real w[3] = {0, 0, 0};
        int finite = 1, negative = 0, positive = 0;
        for (int c = 0; c < channels; ++c) {
            in_real x = src[i * channels + c];
            finite &= IN_EXP(x) != 2 * IN_BIAS + 1;
            negative |= x < 0;
            positive |= x > 0;
            w[c] = x - origin[c];
        }
        /* scaled in the input type, before the rounding to real: a float64 normal of
         * length 1e300 still becomes a finite float32 direction */
        if (scale_pow2 && finite) {
            in_real m = 0;
            for (int c = 0; c < channels; ++c) {
                const in_real a = w[c] < 0 ? -w[c] : w[c];
                m = a > m ? a : m;
            }
            if (m > 0)
                for (int c = 0; c < channels; ++c) w[c] = scale_down(w[c], m);
        }
        /* a finite input beyond the real range becomes inf here: counted as non-finite */
        for (int c = 0; c < channels; ++c) {
            v[c] = (real)w[c];
            finite &= REAL_FINITE(v[c]);
        }
        if (!finite) {
            bad[i] = 1;
            for (int c = 0; c < channels; ++c) v[c] = 0;
        }
        if (valid) {
            n_nonfinite = !finite;
            n_negative = negative;
            if (count_zero) {   /* a zero vector (the camera at the point, a zero view) */
                int zero = 1;
                for (int c = 0; c < channels; ++c) zero &= v[c] == 0;
                n_negative = finite && zero;
            }
            any_positive = positive;
            if (finite)
                for (int c = 0; c < channels; ++c) {   /* |v| as float32, its bits */
                    const int bits = as_int((float)v[c]) & 0x7fffffff;
                    max_bits = bits > max_bits ? bits : max_bits;
                }
        }
    }
    if (i < plane)
        for (int c = 0; c < channels; ++c) dst[dst_offset + c * plane + i] = v[c];
    /* every work-item, in range or not, reaches the group's barrier */
    group_counters(scratch, n_nonfinite, n_negative, any_positive, max_bits, counters);
}

/* pixels marked bad become background (GBuffer nonfinite="background") */
__kernel void apply_bad(__global const uchar *bad, const int npix, __global int *ids)
{
    const int i = get_global_id(0);
    if (i < npix && bad[i]) ids[i] = -1;
}

/* positions times a power of two s, in place (the device frame's scale, pyphongcl/passes/
 * upload.py frame_scale): exact for every normal real value, so done after the rounding */
__kernel void scale_planes(__global real *dst, const int n, const real s)
{
    const int i = get_global_id(0);
    if (i < n) dst[i] *= s;
}
