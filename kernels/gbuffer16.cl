/* The G-buffer upload's planarize for CPU devices (pyphongcl/passes/upload.py picks it where the
 * device's auto target is cpu): kernels/gbuffer.cl planarize, 16 pixels a work-item. A file of its
 * own: a GPU build needs no 16-lane registers (gfx906 spills them), and every kernel a file
 * holds is built. Types (kernels/real.h) and counters (kernels/gbuffer.cl's header) as there. */
#include "real.h"
#include "layout.h"
#include "group_counters.h"
#include "gbuffer.h"

/* ---- planarize16: planarize for CPU devices, 16 pixels a work-item in explicit vectors ----
 * PoCL does not vectorise planarize's work-item loop (scalar code, a barrier after it: 7-9 ns
 * a pixel), so as the shading kernels do this one holds 16 pixels in float16 / double16.
 * Channels 3 (de-interleaved from three vector loads) or 1. Lane for lane the same values,
 * marks and counters as planarize_one; a work-item whose pixels run past npix (the last) or
 * with a lane that needs ldexp (scale_down's rare case) runs planarize_one for each pixel.
 * Masks are int16 (-1 / 0) whatever the types. */
#if defined(INPUT_FLOAT64)
typedef double16 in_v;
#define IN_MASK(m) __builtin_convertvector((m), int16)   /* long16 comparison -> int16 */
#define IN_EXPV(x) convert_int16_exp(as_long16(x))
static inline int16 convert_int16_exp(long16 b) {
    return __builtin_convertvector((b >> IN_SHIFT) & (2 * IN_BIAS + 1), int16);
}
#define IN_POW2V(e) as_double16(__builtin_convertvector(e, long16) << IN_SHIFT)
#else
typedef float16 in_v;
#define IN_MASK(m) (m)
#define IN_EXPV(x) ((as_int16(x) >> IN_SHIFT) & (2 * IN_BIAS + 1))
#define IN_POW2V(e) as_float16((e) << IN_SHIFT)
#endif
#if defined(PRECISION_FLOAT64)
typedef double16 real_v;
#define REAL_MASK(m) __builtin_convertvector((m), int16)
#define REAL_FINITEV(x) REAL_MASK((as_long16(x) & 0x7ff0000000000000L) != 0x7ff0000000000000L)
#else
typedef float16 real_v;
#define REAL_MASK(m) (m)
#define REAL_FINITEV(x) ((as_int16(x) & 0x7f800000) != 0x7f800000)
#endif
#define TO_REAL(x) __builtin_convertvector((x), real_v)
#define IN_ABS(x) ((x) < (in_real)0 ? -(x) : (x))   /* vector ternaries: IR selects */

static inline int lanes_sum(int16 m) {   /* of -1 / 0 lanes: how many are set */
    int8 a = m.lo + m.hi; int4 b = a.lo + a.hi; int2 c = b.lo + b.hi;
    return -(c.x + c.y);
}
static inline int lanes_max(int16 m) {
    int8 a = m.lo > m.hi ? m.lo : m.hi; int4 b = a.lo > a.hi ? a.lo : a.hi;
    int2 c = b.lo > b.hi ? b.lo : b.hi;
    return c.x > c.y ? c.x : c.y;
}

__kernel void planarize16(__global const in_real *src, const int channels, const int npix,
                          const int plane, const in_real ox, const in_real oy,
                          const in_real oz, const int scale_pow2, const int count_zero,
                          __global const int *ids, __global real *dst, const int dst_offset,
                          __global uchar *bad, __global int *counters)
{
    GROUP_COUNTERS_SCRATCH(scratch);
    const int g = get_global_id(0), p0 = 16 * g;
    int n_nonfinite = 0, n_negative = 0, any_positive = 0, max_bits = -1;
    __global real *d = dst + dst_offset;
    int scalar = p0 + 16 > npix;
    if (!scalar) {
        in_v x, y = 0, z = 0;
        if (channels == 3) {
            const in_v a = vload16(0, src + 3 * p0), b = vload16(1, src + 3 * p0),
                       c = vload16(2, src + 3 * p0);
            x = (in_v)(a.s0, a.s3, a.s6, a.s9, a.sc, a.sf, b.s2, b.s5, b.s8, b.sb, b.se, c.s1,
                       c.s4, c.s7, c.sa, c.sd);
            y = (in_v)(a.s1, a.s4, a.s7, a.sa, a.sd, b.s0, b.s3, b.s6, b.s9, b.sc, b.sf, c.s2,
                       c.s5, c.s8, c.sb, c.se);
            z = (in_v)(a.s2, a.s5, a.s8, a.sb, a.se, b.s1, b.s4, b.s7, b.sa, b.sd, c.s0, c.s3,
                       c.s6, c.s9, c.sc, c.sf);
        } else {
            x = vload16(0, src + p0);
        }
        const int bias = (int)IN_BIAS, all = 2 * bias + 1;
        int16 finite = (IN_EXPV(x) != all) & (IN_EXPV(y) != all) & (IN_EXPV(z) != all);
        const int16 negative = IN_MASK(x < (in_real)0) | IN_MASK(y < (in_real)0)
                               | IN_MASK(z < (in_real)0);
        const int16 positive = IN_MASK(x > (in_real)0) | IN_MASK(y > (in_real)0)
                               | IN_MASK(z > (in_real)0);
        in_v wx = x - ox, wy = y - oy, wz = z - oz;   /* 0 - 0 in the unused channels */
        if (scale_pow2) {
            const in_v ax = IN_ABS(wx), ay = IN_ABS(wy), az = IN_ABS(wz);
            in_v m = ax > ay ? ax : ay;
            m = m > az ? m : az;
            const int16 e = IN_EXPV(m);
            const int16 scale = finite & IN_MASK(m > (in_real)0);
            /* as scale_down: the power of two itself where 2^-e is normal, else ldexp */
            if (any(scale & ((e < 1) | (e > 2 * bias - 1))))
                scalar = 1;
            const in_v s = IN_POW2V(2 * bias - e);
#if defined(INPUT_FLOAT64)
            const long16 sl = __builtin_convertvector(scale, long16);
#else
            const int16 sl = scale;
#endif
            wx = sl ? wx * s : wx; wy = sl ? wy * s : wy; wz = sl ? wz * s : wz;
        }
        if (!scalar) {
            real_v vx = TO_REAL(wx), vy = TO_REAL(wy), vz = TO_REAL(wz);
            finite &= REAL_FINITEV(vx) & REAL_FINITEV(vy) & REAL_FINITEV(vz);
#if defined(PRECISION_FLOAT64)
            const long16 fl = __builtin_convertvector(finite, long16);
#else
            const int16 fl = finite;
#endif
            vx = fl ? vx : (real)0; vy = fl ? vy : (real)0; vz = fl ? vz : (real)0;
            /* finite + 1, finite == 0: not ~finite, which Oclgrind 21.10 evaluates wrong in the
             * float64 build (254 for ~(-1) & 1) */
            vstore16(vload16(0, bad + p0) | __builtin_convertvector(finite + 1, uchar16), 0,
                     bad + p0);
            const int16 valid = vload16(0, ids + p0) >= 0;
            n_nonfinite = lanes_sum(valid & (finite == 0));
            int16 neg = negative;
            if (count_zero)
                neg = finite & REAL_MASK(vx == (real)0) & REAL_MASK(vy == (real)0)
                      & REAL_MASK(vz == (real)0);
            n_negative = lanes_sum(valid & neg);
            any_positive = lanes_sum(valid & positive) > 0;
            int16 bits = as_int16(__builtin_convertvector(vx, float16)) & 0x7fffffff;
            if (channels == 3) {
                const int16 by = as_int16(__builtin_convertvector(vy, float16)) & 0x7fffffff;
                const int16 bz = as_int16(__builtin_convertvector(vz, float16)) & 0x7fffffff;
                bits = bits > by ? bits : by;
                bits = bits > bz ? bits : bz;
            }
            max_bits = lanes_max((valid & finite) ? bits : (int16)(-1));
            vstore16(vx, 0, d + p0);
            if (channels == 3) {
                vstore16(vy, 0, d + plane + p0);
                vstore16(vz, 0, d + 2 * plane + p0);
            }
        }
    }
    if (scalar)
        for (int i = p0; i < p0 + 16; ++i)
            planarize_one(src, channels, i, npix, plane, ox, oy, oz, scale_pow2, count_zero,
                          ids, d, bad, &n_nonfinite, &n_negative, &any_positive, &max_bits);
    /* every work-item, in range or not, reaches the group's barrier */
    group_counters(scratch, n_nonfinite, n_negative, any_positive, max_bits, counters);
}
