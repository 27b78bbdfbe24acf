/* Encode a float image into an output format (kernels/output.h): the end of a frame whose
 * lights were split across launches (they add into a float image; the encoding comes after
 * the sum). image and out are the shading kernel's interleaved rgb, plane pixels; one
 * work-item per LANES pixels, as in kernels/phong.cl. Built with the frame's Variant options
 * (pyphongcl/variants.py: precision, target and one OUTPUT_* define). */
#include "common.h"
#include "output.h"

#if !defined(OUTPUT_ENCODED)
#error "encode.cl needs an OUTPUT_* define other than float"
#endif

__kernel void encode(const int n_groups, __global const real *image, __global real *out)
{
    const int g = get_global_id(0);
    if (g >= n_groups) return;
    const realv o0 = VLOAD(image, 3 * g), o1 = VLOAD(image, 3 * g + 1);
    const realv o2 = VLOAD(image, 3 * g + 2);
    STORE_ENCODED(out, g, o0, o1, o2);
}
