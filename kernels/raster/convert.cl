/* float64 <-> float32 conversions of the raster passes, on devices with cl_khr_fp64 (the host
 * builds this program only there; without it the host does both jobs itself).
 *
 *   raster_corners  the float64 world corners a scene uploads once (pyphongcl/passes/
 *                   raster_scene.py) -> the float32 corners relative to an origin (the camera
 *                   for raster/visibility.cl, the scene's centre for raster/shadow_depth.cl),
 *                   scaled by a power of two. Inputs: world (n doubles), the origin, the scale;
 *                   output: tri (n floats).
 *   raster_widen    float32 planes -> float64 planes (the "float64" precision of a rasterised
 *                   G-buffer). Input: src (n floats); output: dst (n doubles).
 */
#pragma OPENCL FP_CONTRACT OFF
#pragma OPENCL EXTENSION cl_khr_fp64 : enable

__kernel void raster_widen(__global const float *src, const int n, __global double *dst)
{
    const int i = get_global_id(0);
    if (i < n) dst[i] = (double)src[i];
}

/* (world - origin) * 2^-scale_exp, rounded once, as the host would (exact subtraction order:
 * the difference in float64, the power-of-two scale exact, one rounding to float32) */
__kernel void raster_corners(__global const double *world, const int n, const double cx,
                             const double cy, const double cz, const double inv_scale,
                             __global float *tri)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    const int c = i % 3;
    const double o = c == 0 ? cx : (c == 1 ? cy : cz);
    tri[i] = (float)((world[i] - o) * inv_scale);
}
