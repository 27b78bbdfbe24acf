/* The error-bound plane's reduction (pyphongcl/passes/bound.py): per tile of tile_w x tile_h
 * pixels the largest pixel bound, and the frame's largest in frame_max[0].
 *
 * Inputs: the (height, width) float32 plane the shading kernel wrote (ERROR_BOUND,
 * kernels/bound.h; row-major, width pixels a row), at float `offset` of the image buffer. Outputs: tile_max (tiles_y x tiles_x,
 * row-major), frame_max[0] as the bits of a non-negative float (the host zeroes it first).
 * One work-item per tile.
 */
__kernel void tile_max(__global const float *image, int offset, int width, int height, int tile_w,
                       int tile_h, int tiles_x, int n_tiles, __global float *tile_max,
                       __global int *frame_max)
{
    const int t = get_global_id(0);
    if (t >= n_tiles) return;
    __global const float *bound = image + offset;   /* the plane follows the image */
    const int x0 = (t % tiles_x) * tile_w, y0 = (t / tiles_x) * tile_h;
    const int x1 = min(x0 + tile_w, width), y1 = min(y0 + tile_h, height);
    float m = 0.0f;
    for (int y = y0; y < y1; ++y)
        for (int x = x0; x < x1; ++x) {
            const float b = bound[y * width + x];
            /* NaN (never expected) counts as unbounded */
            m = (b > m) ? b : ((b == b) ? m : INFINITY);
        }
    tile_max[t] = m;
    /* non-negative floats order as their bits do */
    atomic_max(frame_max, as_int(m));
}
