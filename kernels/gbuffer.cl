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
            finite &= isfinite(x);
            negative |= x < 0;
            positive |= x > 0;
            w[c] = x - origin[c];
        }
        /* scaled in the input type, before the rounding to real: a float64 normal of
         * length 1e300 still becomes a finite float32 direction */
        if (scale_pow2 && finite) {
            in_real m = fmax(fabs(w[0]), fmax(fabs(w[1]), fabs(w[2])));
            if (m > 0) {
                int e = ilogb(m);
                for (int c = 0; c < channels; ++c) w[c] = ldexp(w[c], -e);
            }
        }
        /* a finite input beyond the real range becomes inf here: counted as non-finite */
        for (int c = 0; c < channels; ++c) {
            v[c] = (real)w[c];
            finite &= isfinite(v[c]);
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
                for (int c = 0; c < channels; ++c)
                    max_bits = max(max_bits, as_int((float)fabs(v[c])));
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
