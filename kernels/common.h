/* The numerics shared by the shading kernels (kernels/phong.cl, encode.cl): vector loads and
 * stores of LANES pixels, masks (WHERE, ANY), reciprocal square roots, log2/exp2 polynomials
 * and x^n; no kernel of its own. Types come from kernels/real.h.
 *
 * The host (pyphongcl/variants.py) defines exactly one PRECISION_* macro and the kernel's
 * feature flags; build options for each mode are pinned there, nothing here adds any.
 *
 * Layout: every work-item shades LANES consecutive pixels held in explicit vector registers
 * (float16 / double8 = one 512-bit register), reading a planar G-buffer. PoCL's work-group
 * vectoriser never vectorises a kernel with a light loop, so the width is written out here.
 *
 * No built-in function is called inside a light loop: PoCL 3.0 (the PyPI build) does not inline
 * built-ins, and pow/exp2/log2 are out-of-line scalar calls on every PoCL. Helpers below use
 * only operators, vector ternaries and as_type reinterpretation, all of which lower to plain
 * LLVM IR.
 */
#ifndef PYPHONGCL_COMMON_H
#define PYPHONGCL_COMMON_H

#include "real.h"
#include "pow_poly.h"

#if (defined(PRECISION_FLOAT64) + defined(PRECISION_FLOAT32) + defined(PRECISION_FAST)) != 1
#error "exactly one PRECISION_* macro must be defined by the host"
#endif

/* What the light loops call: on the cpu target always inlined. `static inline` is only a
 * hint, and LLVM 15 (Debian's PoCL 3.1) kept ranged_light out of line in every tiled variant
 * and add_light in some (1530 and 246 call sites in the 5088 shade kernels the tests build):
 * a call passes the pixels' vectors and the light sums through memory every light. GPU
 * compilers inline these anyway, and forcing it there cost NVPTX registers (sm_90: 64 -> 72
 * in the table_ranged variants, below the 32 warps .ci/registers holds). */
#if defined(TARGET_GPU)
#define INLINE static inline
#else
#define INLINE static inline __attribute__((always_inline))
#endif

#if defined(TARGET_GPU)
/* gpu target (pyphongcl/variants.py): one pixel per work-item, scalars (real.h: LANES 1). A
 * GPU runs many work-items per SIMD unit and needs few registers each; LANES-wide vectors per
 * work-item spill there. NB: a scalar comparison is 1/0 (a vector one -1/0): masks are only
 * used through WHERE (a ternary), `&` of two masks and ANY, which all work for both. */
#define VLOAD(ptr, g) ((ptr)[g])
#define VSTORE(ptr, g, v) ((ptr)[g] = (v))
#define INT_MASK(m) (m)
#define ANY(m) (m)
/* unranged point and directional lights are read by every work-item at the same index: the
 * constant cache broadcasts them (the host keeps each launch's unranged table within
 * CL_DEVICE_MAX_CONSTANT_BUFFER_SIZE). Ranged lights stay __global: their count is unbounded
 * and the tiled loop reads them through per-tile lists. */
#define LIGHT_MEM __constant
#elif defined(PRECISION_FLOAT64)
#define VLOAD(ptr, g) (((__global const double8 *)(ptr))[g])
#define VSTORE(ptr, g, v) (((__global double8 *)(ptr))[g] = (v))
#define INT_MASK(m) convert_long8(m)   /* int8 comparison mask -> mask for double8 selects */
#else
#define VLOAD(ptr, g) (((__global const float16 *)(ptr))[g])
#define VSTORE(ptr, g, v) (((__global float16 *)(ptr))[g] = (v))
#define INT_MASK(m) (m)
#endif
#if !defined(TARGET_GPU)
/* ANY(m): 1 if any lane of the realv comparison mask m (an intv: -1 or 0 per lane; an idv
 * mask goes through INT_MASK first) is set. Not the
 * any() built-in, which PoCL 3.0 calls out of line (a call per light in a loop that tests
 * it): AVX's movmsk of the OR of the two halves, elsewhere an OR tree over the halves. */
#if defined(__AVX__) && LANES == 16
#define ANY(m) (__builtin_ia32_movmskps256(as_float8((m).lo | (m).hi)) != 0)
#elif LANES == 16
static inline int any_lane(int16 m) {
    const int8 a = m.lo | m.hi;
    const int4 b = a.lo | a.hi;
    const int2 c = b.lo | b.hi;
    return (c.x | c.y) < 0;
}
#define ANY(m) any_lane(m)
#else
static inline int any_lane(long8 m) {
    const long4 a = m.lo | m.hi;
    const long2 b = a.lo | a.hi;
    return (b.x | b.y) < 0;
}
#define ANY(m) any_lane(m)
#endif
#define LIGHT_MEM __global
#endif
/* Everything below is written over realv / intv / uintv and the AS_* reinterpretations: a
 * different lane count changes only the typedefs of kernels/real.h. All helpers are `static inline`
 * (OpenCL C 1.2 follows C99: a plain `inline` definition provides no external one, and some
 * implementations then fail to link a call that was not inlined). */
/* Vector ternary with a vector condition is an element-wise select in OpenCL C (6.3.i); clang
 * lowers it to an IR select, unlike the select() built-in, which PoCL 3.0 calls out of line. */
#define WHERE(cond, a, b) ((cond) ? (a) : (b))
#define POS(x) WHERE((x) > R(0), (x), R(0))   /* max(x, 0); NaN -> 0 (comparison is false) */

/* ---- reciprocal square root ------------------------------------------------------------- *
 * Error figures are exhaustive over [1, 4) in float32 (both exponent parities: every input's
 * relative error equals one of these), measured on the device (tests/test_pow_poly.py).
 * On x86 AVX-512 (PoCL on such CPUs defines __AVX512F__) the hardware estimate vrsqrt14ps
 * (rel. error <= 2^-14) is refined by Newton steps y' = y (1.5 - 0.5 x y^2):
 *   fast:    1 step,  max 1.96 ulp (1.32e-7 rel.), 5 operations
 *   float32: 1 step in correction form (rsqrt_hw2), max 0.85 ulp (8.93e-8 rel.); IEEE
 *            1/sqrt(x) is 1.49 ulp (two roundings)
 * On x86 with AVX but not AVX-512 (e.g. AMD Zen 2/3), the 8-lane estimate vrsqrtps on each
 * half (Intel documents rel. error <= 1.5 * 2^-12; Zen 3 measured 2.6e-4), the last step in
 * correction form y' = y + y (0.5 - 0.5 x y^2) (one rounding of a small correction):
 *   fast:    1 step,  2.91e-7 rel. for any seed within Intel's bound (`python -m
 *            bench.fit_pow --rsqrt` simulates it; Zen 3: 1.67e-7), 4 operations + the estimate
 *   float32: 2 steps, max 1.00 ulp (7.5e-8 rel.): more accurate than IEEE 1/sqrt(x)
 * Elsewhere: fast uses a bit-trick seed and two Newton steps (2.46e-6 rel.); float32 uses the
 * IEEE 1/sqrt(x). x = +0 gives +inf or NaN (hardware) or a huge finite value (bit trick):
 * callers mask the result by their own tests (N.L > 0 fails on NaN; N.L is clamped to 1). */
/* AVX512_CPU: the cpu target's AVX-512 paths, where a realv (float16, or double8 for
 * float64) is one zmm register: vrsqrt14ps here, exp2_poly's vscalefps, lighting.h's
 * software-pipelined loops (SUM_UNRANGED, SUM_RANGED_LIST). PYPHONGCL_PORTABLE (tests only)
 * selects the portable paths on an AVX or AVX-512 CPU too. */
#if defined(__AVX512F__) && !defined(PYPHONGCL_PORTABLE) && \
    ((LANES == 16 && !defined(PRECISION_FLOAT64)) || (LANES == 8 && defined(PRECISION_FLOAT64)))
#define AVX512_CPU
#endif
#if defined(AVX512_CPU) && !defined(PRECISION_FLOAT64)
#define RSQRT_SEED(x) __builtin_ia32_rsqrt14ps512_mask((x), (realv)(0.0f), (ushort)0xffff)
static inline realv rsqrt_hw1(realv x) {
    const realv hx = RC(0.5) * x, y = RSQRT_SEED(x);
    return y * (RC(1.5) - hx * y * y);
}
/* float32: one Newton step in correction form, y + (y e) (-1/2) with e = x y^2 - 1, instead
 * of two in product form. |e| <= 2^-13, so the step's truncation, -3/8 e^2 < 6e-9 relative, is
 * a tenth of an ulp; what decides is rounding: e is exact but for that of y^2, and the final
 * FMA adds a small correction to y with one rounding, where the product form's last factor
 * (1.5 - ...) is rounded near 1 (steps of 2^-24 below, 2^-23 above: the old form's -0.2 ulp
 * bias). Every float in [1, 4): max 0.85 ulp (8.93e-8 rel.), mean bias -7.6e-10 rel.; two
 * product-form steps gave 1.53 ulp, -1.3e-8; IEEE 1/sqrt(x) gives 1.49 ulp. 4 operations,
 * 4 deep, instead of 7, 6 deep: float32 kernels 1.11-1.22x (performance page). fast keeps
 * rsqrt_hw1, one operation shallower (this form there: Phong n = 32 0.98x, Blinn-Phong 0.94x). */
static inline realv rsqrt_hw2(realv x) {
    const realv y = RSQRT_SEED(x);
    const realv e = x * (y * y) - RC(1.0);
    return (y * e) * RC(-0.5) + y;
}
#if defined(PRECISION_FAST)
#define RSQRT(x) rsqrt_hw1(x)
#define RSQRT_KIND 1
#else
#define RSQRT(x) rsqrt_hw2(x)
#define RSQRT_KIND 7
#endif
#elif defined(__AVX__) && LANES == 16 && !defined(PRECISION_FLOAT64) && !defined(PYPHONGCL_PORTABLE)
#define RSQRT_SEED(x) ((realv)(__builtin_ia32_rsqrtps256((x).lo), __builtin_ia32_rsqrtps256((x).hi)))
static inline realv rsqrt_avx1(realv x) {
    const realv hx = RC(0.5) * x, y = RSQRT_SEED(x);
    return y + y * (RC(0.5) - hx * y * y);
}
static inline realv rsqrt_avx2(realv x) {
    const realv hx = RC(0.5) * x;
    realv y = RSQRT_SEED(x);
    y = y * (RC(1.5) - hx * y * y);
    return y + y * (RC(0.5) - hx * y * y);
}
#if defined(PRECISION_FAST)
#define RSQRT(x) rsqrt_avx1(x)
#define RSQRT_KIND 5
#else
#define RSQRT(x) rsqrt_avx2(x)
#define RSQRT_KIND 6
#endif
/* per pixel, every float mode: the 1.00-ulp form (PoCL 3.0 calls sqrt out of line, and the
 * division is slow on Zen 3) */
#define RSQRT_PIXEL(x) rsqrt_avx2(x)
#elif defined(PRECISION_FAST) && defined(TARGET_GPU)
/* gpu target: the built-in rsqrt (one hardware instruction and a fix-up on GPUs; OpenCL's
 * full profile bounds it at 2 ulp, so the fast tolerance holds on any conforming device) */
#define RSQRT(x) rsqrt(x)
#define RSQRT_KIND 4
#elif defined(PRECISION_FAST)
/* Bit-trick seed (Lomont's constant 0x5f375a86) + two Newton steps, whose error is one-sided
 * (-4.73e-6 .. +1.4e-7); the final factor 1.0000023 centres it: max rel. error 2.46e-6
 * (`python -m bench.fit_pow --rsqrt` re-derives it). Centred, a base of 1 (H = N) is as often
 * rounded up (then clamped to 1) as down. */
static inline realv rsqrt_fast(realv x) {
    realv y = AS_REALV((intv)0x5f375a86 - (AS_INTV(x) >> 1));
    realv hx = RC(0.5) * x;
    y = y * (RC(1.5) - hx * y * y);
    y = y * (RC(1.5) - hx * y * y);
    return y * RC(1.0000023);
}
#define RSQRT(x) rsqrt_fast(x)
#define RSQRT_KIND 3
#else
/* IEEE: sqrt and division, correctly rounded with -cl-fp32-correctly-rounded-divide-sqrt (the
 * host adds it where the device offers it): two roundings, rel. error <= 1.5 ulp. */
#define RSQRT(x) (R(1) / sqrt(x))
#define RSQRT_KIND 0
#endif
/* Once per pixel (outside light loops) every mode normalises with IEEE sqrt and division
 * (on AVX without AVX-512: the 1.00-ulp rsqrt_avx2 above, more accurate still): N and V then
 * carry no more than float rounding into each light. */
#if !defined(RSQRT_PIXEL)
#define RSQRT_PIXEL(x) (R(1) / sqrt(x))
#endif

/* ---- polynomials for log2/exp2: coefficients by bench/fit_pow.py, Horner form ----------- */
#if defined(PRECISION_FAST)
/* bounds: see pow_poly.h (FAST_/F32_LOG2_REL_ERR, _EXP2_REL_ERR) */
#define LOG2_Q(u) (FAST_LOG2_Q(u))
#define EXP2_P(f) (FAST_EXP2_P(f))
#elif defined(PRECISION_FLOAT32)
#define LOG2_Q(u) (F32_LOG2_Q(u))
#define EXP2_P(f) (F32_EXP2_P(f))
#endif

/* ---- int <-> float without convert_* built-ins (exact for |i| < 2^22) ------------------------
 * Magic-number trick: adding 1.5 * 2^23 puts an integer-valued float's value in the low
 * mantissa bits. Valid only without reassociation (-cl-unsafe-math-optimizations would fold
 * (y + C) - C to y): no precision mode passes that option. */
#if !defined(PRECISION_FLOAT64)
#define MAGIC_F 12582912.0f          /* 1.5 * 2^23 */
#define MAGIC_I 0x4B400000           /* as_int(MAGIC_F) */

/* log2(x) for x in [0, 1], x normal or 0 (subnormals are flushed by -cl-denorms-are-zero).
 * Range reduction x = 2^e * m with m in [sqrt(1/2), sqrt(2)): subtracting the bits of sqrt(1/2)
 * before the shift moves the exponent boundary there, so no select is needed.
 * log2(m) = u * Q(u), u = m - 1 in [-0.2929, 0.4142]; Q is a least-squares fit on Chebyshev
 * nodes (bench/fit_pow.py) with max relative error LOG2_REL_ERR on that interval.
 * x = 0 gives e = -127, m = 1: log2 = -127 (finite; callers mask x == 0). */
static inline realv log2_poly(realv x) {
    intv bits = AS_INTV(x);
    intv e = (bits - (intv)0x3F3504F3) >> 23;           /* arithmetic shift: floor */
    realv m = AS_REALV(bits - AS_INTV(AS_UINTV(e) << 23));   /* e < 0: shift unsigned */
    realv u = m - R(1);
    realv ef = AS_REALV(e + (intv)MAGIC_I) - MAGIC_F; /* exact int -> float */
    return ef + u * LOG2_Q(u);
}

/* exp2(y) for y <= 0. y is clamped to [-127, 0] so that the exponent field cannot wrap;
 * results below FLT_MIN (2^-126) are flushed to exactly 0 (biased exponent 0, or FTZ). y = r + f with r = rint(y), f in [-0.5, 0.5]; 2^f = P(f), a least-
 * squares fit with max relative error EXP2_REL_ERR; 2^r is built in the exponent field. */
#if defined(AVX512_CPU)
/* AVX-512: the same r, f and product, in three instructions instead of eight: vrndscaleps
 * (imm 8: round to nearest even, as the magic-number addition does) and vscalefps (P(f) 2^r,
 * exact where the result is normal; below 2^-126 flushed to 0 by -cl-denorms-are-zero's FTZ,
 * and no exponent field to wrap, so no clamp). 4: the current rounding (MXCSR). */
static inline realv exp2_poly(realv y) {
    const realv r = __builtin_ia32_rndscaleps_mask(y, 8, y, (ushort)0xffff, 4);
    const realv f = y - r;
    return __builtin_ia32_scalefps512_mask(EXP2_P(f), r, r, (ushort)0xffff, 4);
}
#else
static inline realv exp2_poly(realv y) {
    y = WHERE(y > R(-127), y, R(-127));
    realv t = y + MAGIC_F;
    intv r = AS_INTV(t) - (intv)MAGIC_I;
    realv f = y - (t - MAGIC_F);
    realv scale = AS_REALV((r + (intv)127) << 23);
    return EXP2_P(f) * scale;
}
#endif

/* log2(x) for x = 1 - d, x in [0, 1] normal or 0 (HIGH_N, kernels/lighting.h spec_mid): as
 * log2_poly, except that where x lies in [sqrt(1/2), sqrt(2)) (e = 0) the reduced argument
 * u = x - 1 is taken as -d, exactly, instead of from the rounded x. Precision: the rounding of
 * 1 - d costs up to 2^-24 absolute in x, i.e. n * 2^-24 relative in x^n (0.06 at n = 1e6);
 * from d itself the relative error of log2 is LOG2_REL_ERR plus d's own relative error. */
static inline realv log2_1m(realv x, realv d) {
    intv bits = AS_INTV(x);
    intv e = (bits - (intv)0x3F3504F3) >> 23;
    realv m = AS_REALV(bits - AS_INTV(AS_UINTV(e) << 23));
    realv u = WHERE(e == (intv)0, -d, m - R(1));
    realv ef = AS_REALV(e + (intv)MAGIC_I) - MAGIC_F;
    return ef + u * LOG2_Q(u);
}

/* pow_poly's second half: exp2(y) for y = n log2(x), masked (kernels/lighting.h spec_end;
 * the AVX-512 loops run it a stage after the log2). A subnormal x counts as 0 whether or not
 * the device flushes denormals (-cl-denorms-are-zero is only a hint): log2_poly's range
 * reduction needs a normal x, and a flushing device sees 0 there anyway, so every device
 * computes the same. */
static inline realv pow_poly_end(realv y, realv x, realv n) {
    return WHERE(x >= FLT_MIN, exp2_poly(y), WHERE(n > R(0), R(0), R(1)));
}
/* x^n for x in [0, 1] and n >= 0, as exp2(n * log2(x)). x < FLT_MIN gives 0 (n > 0) or 1 (n = 0),
 * matching pow(0, n) (C99 F.9.4.4). Relative error <= ln2 * |n log2 x| * LOG2_REL_ERR +
 * EXP2_REL_ERR + the float32 rounding of n * log2 x (<= |n log2 x| * 2^-24 * ln 2). */
static inline realv pow_poly(realv x, realv n) { return pow_poly_end(n * log2_poly(x), x, n); }
#endif

#endif /* PYPHONGCL_COMMON_H */
