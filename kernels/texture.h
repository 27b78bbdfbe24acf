/* Base-colour textures: bilinear filtering with repeat wrap (kernels/raster.cl's
 * raster_resolve_textured; host: pyphongcl/passes/raster.py, pyphongcl/meshes.py).
 *
 * Texels: every texture of a scene packed in one buffer, TEXEL_CHANNELS (linear RGB, already
 * sRGB-decoded by the host) floats per texel, rows from the top of the image. Texture m starts
 * at texel tex_i[TXI_OFFSET * n + m] and has tex_i[TXI_WIDTH * n + m] x tex_i[TXI_HEIGHT * n + m]
 * texels (n materials; width 0: untextured); tex_f[(TXF_KD + c) * n + m] is the factor it is
 * multiplied by (the material's diffuse colour), the whole diffuse colour where untextured.
 *
 * Texture coordinates (s, t) as trimesh holds them: s to the right, t upwards (t = 0 is the
 * bottom row of the image, as in OBJ; trimesh flips glTF's t on load). Texel (i, j) (row j from
 * the top) has its centre at s = (i + 0.5) / W, t = 1 - (j + 0.5) / H (the OpenGL / glTF
 * convention). Repeat wrap: only the fractional parts s - floor(s), t - floor(t) count; they are
 * exact in float32, so a coordinate far outside [0, 1] loses only what its own float32 value
 * lacks (the host also shifts each triangle's coordinates by whole periods towards 0). Bilinear
 * filtering between the four texels around the sample point, the neighbours wrapped around the
 * edges; no mipmaps (minified textures alias).
 */
#ifndef PYPHONGCL_TEXTURE_H
#define PYPHONGCL_TEXTURE_H

/* texel (i, j) of the texture at `offset` (width w), linear RGB */
static inline float3 tex_texel(__global const float *texels, const int offset, const int w,
                               const int i, const int j)
{
    const int at = TEXEL_CHANNELS * (offset + j * w + i);
    return (float3)(texels[at], texels[at + 1], texels[at + 2]);
}

/* floor(x) without the builtin (PoCL compiles the resolve to scalar code and builtins to
 * out-of-line calls); x finite. |x| >= 2^23 is an integer already; below, the conversion toward
 * zero is exact. */
static inline float tex_floor(const float x)
{
    if (!(x < 8388608.0f && x > -8388608.0f)) return x;
    const float t = (float)(int)x;
    return t > x ? t - 1.0f : t;
}

static inline int tex_finite(const float x) { return (as_uint(x) & 0x7fffffffu) < 0x7f800000u; }

/* index k in [-1, n] wrapped into [0, n) */
static inline int tex_wrap(const int k, const int n)
{
    return k < 0 ? k + n : (k >= n ? k - n : k);
}

/* the bilinear, repeat-wrapped sample at (s, t) of the w x h texture at `offset`; s and t
 * finite (the caller tests) */
static inline float3 tex_bilinear(__global const float *texels, const int offset, const int w,
                                  const int h, const float s, const float t)
{
    const float fs = s - tex_floor(s), ft = t - tex_floor(t);   /* exact; in [0, 1] */
    /* continuous texel coordinates, centres at integers: x in [-0.5, w - 0.5] */
    const float x = fs * (float)w - 0.5f;
    const float y = (1.0f - ft) * (float)h - 0.5f;
    const float x0 = tex_floor(x), y0 = tex_floor(y);
    const float ax = x - x0, ay = y - y0;               /* exact; in [0, 1) */
    const int i0 = tex_wrap((int)x0, w), j0 = tex_wrap((int)y0, h);
    const int i1 = tex_wrap(i0 + 1, w), j1 = tex_wrap(j0 + 1, h);
    const float3 top = (1.0f - ax) * tex_texel(texels, offset, w, i0, j0)
                       + ax * tex_texel(texels, offset, w, i1, j0);
    const float3 bottom = (1.0f - ax) * tex_texel(texels, offset, w, i0, j1)
                          + ax * tex_texel(texels, offset, w, i1, j1);
    return (1.0f - ay) * top + ay * bottom;
}

/* the diffuse colour of material m at texture coordinates (s, t): its kd, times its texture's
 * sample where it has one and (s, t) is finite (NaN: the triangle has no coordinates) */
static inline float3 tex_diffuse(__global const float *tex_f, __global const int *tex_i,
                                 const int n, __global const float *texels, const int m,
                                 const float s, const float t)
{
    const float3 kd = (float3)(tex_f[TXF_KD * n + m], tex_f[(TXF_KD + 1) * n + m],
                               tex_f[(TXF_KD + 2) * n + m]);
    const int w = tex_i[TXI_WIDTH * n + m];
    if (w <= 0 || !(tex_finite(s) && tex_finite(t))) return kd;
    return kd * tex_bilinear(texels, tex_i[TXI_OFFSET * n + m], w, tex_i[TXI_HEIGHT * n + m],
                             s, t);
}

#endif
