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
#include "gbuffer.h"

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
 * or 1e20 are still normalised correctly). `bad` marks pixels with a non-finite value.
 * One pixel a work-item (GPUs); kernels/gbuffer16.cl planarize16 is the same for CPUs. */
__kernel void planarize(__global const in_real *src, const int channels, const int npix,
                        const int plane, const in_real ox, const in_real oy, const in_real oz,
                        const int scale_pow2, const int count_zero, __global const int *ids,
                        __global real *dst, const int dst_offset, __global uchar *bad, __global int *counters)
{
    GROUP_COUNTERS_SCRATCH(scratch);
    int n_nonfinite = 0, n_negative = 0, any_positive = 0, max_bits = -1;
    planarize_one(src, channels, get_global_id(0), npix, plane, ox, oy, oz, scale_pow2,
                  count_zero, ids, dst + dst_offset, bad, &n_nonfinite, &n_negative,
                  &any_positive, &max_bits);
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
