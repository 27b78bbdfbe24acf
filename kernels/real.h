/* The precision vocabulary of every kernel file: the real type, its vectors and its literals,
 * from one define.
 *
 *   PRECISION_FLOAT64   real = double (and the cl_khr_fp64 pragma); otherwise real = float
 *   TARGET_GPU          LANES = 1 (one pixel per work-item, scalars), unless the file asks for
 *                       vectors (REAL_VECTORS, kernels/cull.cl); otherwise LANES = 8 (double)
 *                       or 16 (float): one 512-bit register
 *   INPUT_FLOAT64       (kernels/gbuffer.cl only) its input is double: the pragma, and in_real
 *
 * Defined here: real, realv (LANES reals), intv (the comparison-mask type of realv), uintv,
 * intr (the integer of real's width, a lane of intv), AS_REALV / AS_INTV / AS_UINTV
 * (reinterpretation), R(x) (an integer or float-typed constant cast to real) and RC(x) (a
 * decimal floating literal of type real: float builds paste the f suffix, since a double
 * constant in a float kernel is a warning on devices without cl_khr_fp64 and an error with
 * -Werror; tests/test_export.py checks this with clang). Never RC(1): write RC(1.0) or R(1).
 * The shading kernels' mode check (exactly one PRECISION_*) is in kernels/common.h.
 */
#ifndef PYPHONGCL_REAL_H
#define PYPHONGCL_REAL_H

#if defined(PRECISION_FLOAT64) || defined(INPUT_FLOAT64)
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#endif

#if defined(INPUT_FLOAT64)
typedef double in_real;
#else
typedef float in_real;
#endif

#if defined(TARGET_GPU) && !defined(REAL_VECTORS)
#define LANES 1
#elif defined(PRECISION_FLOAT64)
#define LANES 8
#else
#define LANES 16
#endif

#if defined(PRECISION_FLOAT64)
typedef double real;
typedef long intr;
#define RC(x) (x)
#else
typedef float real;
typedef int intr;
#define RC(x) (x##f)
#endif
#define R(x) ((real)(x))

#if LANES == 1
typedef real realv;
typedef int intv;              /* scalar comparisons give int, whatever the operand type */
#if !defined(PRECISION_FLOAT64)   /* (float64 scalars need no bit tricks: no AS_*) */
typedef uint uintv;
#define AS_REALV(x) as_float(x)
#define AS_INTV(x) as_int(x)
#define AS_UINTV(x) as_uint(x)
#endif
#elif defined(PRECISION_FLOAT64)
typedef double8 realv;
typedef long8 intv;
typedef ulong8 uintv;
#define AS_REALV(x) as_double8(x)
#define AS_INTV(x) as_long8(x)
#define AS_UINTV(x) as_ulong8(x)
#else
typedef float16 realv;
typedef int16 intv;
typedef uint16 uintv;
#define AS_REALV(x) as_float16(x)
#define AS_INTV(x) as_int16(x)
#define AS_UINTV(x) as_uint16(x)
#endif

#endif /* PYPHONGCL_REAL_H */
