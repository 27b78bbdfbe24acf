/* The image store of the shading kernel (kernels/phong.cl) and of kernels/encode.cl, per
 * output format (pyphongcl/variants.py `output`, one define; "float" defines none):
 *   (none)          real, as computed (float32, or float64 for PRECISION_FLOAT64)
 *   OUTPUT_HALF     float16, linear: vstore_half (round to nearest even, from the real value)
 *   OUTPUT_SRGB8    uint8, sRGB-encoded: the bytes of pyphongcl.io.write_image's PNG
 *   OUTPUT_LINEAR8  uint8, round(clamp(x, 0, 1) * 255): pyphongcl.to_rgb8
 * The 8-bit encodings are exact: x (a float64 image rounded to float32 first) clamped to
 * [0, 1] (NaN 0, +inf 1, as the host's to_rgb8), then one lookup in the bucket table of
 * kernels/encode_tables.h (pyphongcl/encoding.py: equal to the host's float64 formula for
 * every float32 in [0, 1]).
 * No pow: PoCL calls pow out of line, one scalar call per value.
 * The encoded stores take the interleaved vectors o0, o1, o2 of LANES pixels (the encoding is
 * per component, so the interleaving does not matter) and never accumulate: a frame split
 * across launches is shaded in float and encoded afterwards by kernels/encode.cl. */
#ifndef PYPHONGCL_OUTPUT_H
#define PYPHONGCL_OUTPUT_H

#if defined(OUTPUT_HALF) || defined(OUTPUT_SRGB8) || defined(OUTPUT_LINEAR8) \
    || defined(OUTPUT_FLOAT32)
#define OUTPUT_ENCODED
#endif

#if defined(OUTPUT_FLOAT32)
/* float32 from the real value (round to nearest even): a float64 kernel re-shading tiles of
 * a float32 image in place (precision="auto", pyphongcl/passes/bound.py) */
#if LANES == 8
#define STORE_F32(v, i, p) vstore8(convert_float8(v), (i), (p))
#else
#define STORE_F32(v, i, p) ((p)[i] = (float)(v))
#endif
#define STORE_ENCODED(out, g, o0, o1, o2) do {                              \
        __global float *fp_ = (__global float *)(out);                      \
        STORE_F32((o0), 3 * (g), fp_); STORE_F32((o1), 3 * (g) + 1, fp_);   \
        STORE_F32((o2), 3 * (g) + 2, fp_);                                  \
    } while (0)
#endif

#if defined(OUTPUT_HALF)
#if LANES == 16
#define VSTORE_HALF(v, i, p) vstore_half16((v), (i), (p))
#elif LANES == 8
#define VSTORE_HALF(v, i, p) vstore_half8((v), (i), (p))
#else
#define VSTORE_HALF(v, i, p) vstore_half((v), (i), (p))
#endif
/* vector j (0..2) of work-item g's interleaved pixels: halves 3 g + j of LANES each */
#define STORE_ENCODED(out, g, o0, o1, o2) do {                              \
        __global half *hp_ = (__global half *)(out);                        \
        VSTORE_HALF((o0), 3 * (g), hp_); VSTORE_HALF((o1), 3 * (g) + 1, hp_); \
        VSTORE_HALF((o2), 3 * (g) + 2, hp_);                                \
    } while (0)
#endif

#if defined(OUTPUT_SRGB8) || defined(OUTPUT_LINEAR8)
#include "encode_tables.h"
#if LANES == 16
typedef float16 encf;
typedef uint16 encu;
typedef uchar16 encb;
#define ENC_FLOAT(x) (x)
#define ENC_AS_UINT(x) as_uint16(x)
#define ENC_BYTES(x) convert_uchar16(x)
#define ENC_LOOKUP(i) ((encu)(ENC_TABLE[i.s0], ENC_TABLE[i.s1], ENC_TABLE[i.s2], ENC_TABLE[i.s3], \
    ENC_TABLE[i.s4], ENC_TABLE[i.s5], ENC_TABLE[i.s6], ENC_TABLE[i.s7], ENC_TABLE[i.s8],          \
    ENC_TABLE[i.s9], ENC_TABLE[i.sa], ENC_TABLE[i.sb], ENC_TABLE[i.sc], ENC_TABLE[i.sd],          \
    ENC_TABLE[i.se], ENC_TABLE[i.sf]))
#elif LANES == 8
typedef float8 encf;
typedef uint8 encu;
typedef uchar8 encb;
#define ENC_FLOAT(x) convert_float8(x)   /* double8 -> float8, round to nearest even */
#define ENC_AS_UINT(x) as_uint8(x)
#define ENC_BYTES(x) convert_uchar8(x)
#define ENC_LOOKUP(i) ((encu)(ENC_TABLE[i.s0], ENC_TABLE[i.s1], ENC_TABLE[i.s2], ENC_TABLE[i.s3], \
    ENC_TABLE[i.s4], ENC_TABLE[i.s5], ENC_TABLE[i.s6], ENC_TABLE[i.s7]))
#else
typedef float encf;
typedef uint encu;
typedef uchar encb;
#define ENC_FLOAT(x) ((float)(x))
#define ENC_AS_UINT(x) as_uint(x)
#define ENC_BYTES(x) ((uchar)(x))
#define ENC_LOOKUP(i) (ENC_TABLE[i])
#endif

/* 8-bit level of LANES values: clamp to [ENC_X_MIN, 1] (NaN fails the first test; values
 * below ENC_X_MIN = 2^e_min, the start of bucket 0, are level 0 as it is), then the table:
 * bucket keys 0 (ENC_X_MIN) .. ENC_ENTRIES - 1 (1.0's own bucket). */
static inline encb encode8(realv v) {
    encf x = ENC_FLOAT(v);
    x = x > ENC_X_MIN ? x : ENC_X_MIN;
    x = x < 1.0f ? x : 1.0f;
    const encu u = ENC_AS_UINT(x);
    const encu key = (u >> ENC_SHIFT) - (uint)ENC_KEY_MIN;
    const encu e = ENC_LOOKUP(key);
    const encu up = (u & 0xffffu) >= (e & 0x1ffffu) ? (encu)(1u) : (encu)(0u);
    return ENC_BYTES((e >> (ENC_SHIFT + 1)) + up);
}
#define STORE_ENCODED(out, g, o0, o1, o2) do {                              \
        __global encb *bp_ = (__global encb *)(out);                        \
        bp_[3 * (g)] = encode8(o0); bp_[3 * (g) + 1] = encode8(o1);         \
        bp_[3 * (g) + 2] = encode8(o2);                                     \
    } while (0)
#endif

#endif
