/* Triangle setup shared by the two rasterisers (raster/visibility.cl: the G-buffer pass;
 * raster/shadow_depth.cl: the shadow maps' depth pass).
 *
 * Inputs: `tri`, the uploaded corners, 9 floats per triangle (x, y, z of corners 0, 1, 2),
 * camera- or scene-relative and scaled by a power of two on the host (pyphongcl/passes/
 * raster_scene.py). Both passes map a corner to 2D homogeneous image coordinates h and cover a
 * sample centre q = (px, py, 1) iff sign(D) E_k(q) >= 0 for the three edge functions
 * E_k(q) = (h_i x h_j) . q of the edges opposite corner k, D = det(h0, h1, h2) (Olano & Greer
 * 1997, "Triangle scan conversion using 2D homogeneous coordinates"): no clipping is needed.
 *
 * Fill rule (both passes): a centre exactly on an edge (E == 0) belongs to the triangle whose
 * normalised edge gradient (a, b) has a > 0 || (a == 0 && b > 0), the top-left rule. Two
 * triangles sharing an edge hold exactly negated coefficients (edge_coef) and evaluate them
 * with negation-symmetric arithmetic, so a centre on a shared edge is covered exactly once.
 * That needs FP_CONTRACT OFF in every file that includes this header (set here) and the same
 * association on both sides: do not re-associate the edge evaluations. */
#ifndef RASTER_TRIANGLE_H
#define RASTER_TRIANGLE_H
#pragma OPENCL FP_CONTRACT OFF

/* PoCL (x86, AVX) compiles the OpenCL builtins fma, fabs, fmin, fmax, ceil, floor to
 * out-of-line calls, which the per-triangle setup cannot afford; clang's own builtins are single
 * instructions with the same IEEE results (fma correctly rounded; fmin/fmax the IEEE minNum /
 * maxNum of the OpenCL ones). Elsewhere (Oclgrind, which lacks llvm.fma; GPU compilers) the
 * OpenCL builtins. */
#if defined(__AVX__)
#define TRI_FMA(a, b, c) __builtin_fmaf(a, b, c)
#define TRI_FABS(x) __builtin_fabsf(x)
#define TRI_FMIN(a, b) __builtin_fminf(a, b)
#define TRI_FMAX(a, b) __builtin_fmaxf(a, b)
#define TRI_CEIL(x) __builtin_ceilf(x)
#define TRI_FLOOR(x) __builtin_floorf(x)
#else
#define TRI_FMA(a, b, c) fma(a, b, c)
#define TRI_FABS(x) fabs(x)
#define TRI_FMIN(a, b) fmin(a, b)
#define TRI_FMAX(a, b) fmax(a, b)
#define TRI_CEIL(x) ceil(x)
#define TRI_FLOOR(x) floor(x)
#endif

/* a*d - b*c with one rounding error's worth of accuracy (Kahan's algorithm with fma; Jeannerod,
 * Louvet & Muller 2013): the plain form loses all digits when the products nearly cancel, as
 * they do for a short edge far from the image origin (|h| ~ z W, |h_i x h_j| ~ z^2 W L). */
static float det2(float a, float b, float c, float d)
{
    const float w = b * c;
    const float e = TRI_FMA(-b, c, w);   /* w - b*c, exactly */
    const float f = TRI_FMA(a, d, -w);
    return f + e;
}

static int lex_less(float3 p, float3 q)
{
    return p.x < q.x || (p.x == q.x && (p.y < q.y || (p.y == q.y && p.z < q.z)));
}

/* a x b with plain products */
static float3 cross3(float3 a, float3 b)
{
    return (float3)(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}

/* a x b, each component by det2 */
static float3 cross3_accurate(float3 a, float3 b)
{
    return (float3)(det2(a.y, a.z, b.y, b.z), det2(a.z, a.x, b.z, b.x),
                    det2(a.x, a.y, b.x, b.y));
}

/* The edge coefficients p x q, computed from the same ordered pair whichever way round the edge
 * is given: the two triangles on an edge get bit-identical coefficients, one of them negated
 * (exactly), which is all the fill rule needs. `accurate` (a constant at each call):
 *   1  det2 per component (the visibility pass: a short edge far from the image origin keeps
 *      its digits);
 *   0  plain products (the shadow pass: PoCL 3.0 calls fma out of line, which its setup
 *      cannot afford; texel coordinates are centred on the map to halve the loss). */
static inline float3 edge_coef(float3 p, float3 q, const int accurate)
{
    const int swap = !lex_less(p, q);
    const float3 a = swap ? q : p, b = swap ? p : q;
    const float3 c = accurate ? cross3_accurate(a, b) : cross3(a, b);
    return swap ? -c : c;
}

static float dot3(float3 a, float3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

/* corner i (0..2) of triangle t: 9 floats per triangle */
static float3 corner(__global const float *tri, const uint t, const int i)
{
    return (float3)(tri[9 * t + 3 * i], tri[9 * t + 3 * i + 1], tri[9 * t + 3 * i + 2]);
}

/* finite (not inf, not NaN) from the bits: no built-in call on PoCL */
static int is_finite_bits(float x) { return (as_uint(x) & 0x7fffffffu) < 0x7f800000u; }

#endif
