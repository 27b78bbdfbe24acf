"""The NumPy float32 baseline: the same Phong/Blinn-Phong formula as kernels/phong.cl, written
the straightforward vectorised way (arrays of (H*W, 3) float32, a Python loop over the lights).

It is what "just use NumPy" would give, and the yardstick of the benchmark's speed-up column.
One material (constants ka, kd, ks, n) and point lights only, like the benchmark's `n32` scene:

    I = Ia*ka + sum_k Ik * (kd * max(N.L, 0) + ks * S_k),   S_k = 0 where N.L <= 0
    Phong S = clamp(R.V, 0, 1)^n with R.V = 2 (N.L)(N.V) - L.V
    Blinn S = clamp(N.H, 0, 1)^n with N.H = (N.L + N.V) / sqrt(2 + 2 L.V)
"""

from __future__ import annotations

import numpy as np

F32 = np.float32


def _normalise(v):
    """Rows of v scaled to unit length; zero rows stay zero (float32)."""
    length = np.sqrt(np.einsum("ij,ij->i", v, v))
    inv = np.divide(F32(1), length, out=np.zeros_like(length), where=length > 0)
    return v * inv[:, None]


def shade(position, normal, camera_position, material, light_position, light_intensity,
          model="phong", ambient_light=(0.0, 0.0, 0.0), valid=None,
          background=(0.0, 0.0, 0.0)):
    """(H, W, 3) float32 image. position, normal (H, W, 3); material a pyphongcl Material;
    light_position, light_intensity (K, 3); valid (H, W) bool or None (all shaded)."""
    h, w = position.shape[:2]
    P = np.asarray(position, F32).reshape(-1, 3)
    N = _normalise(np.asarray(normal, F32).reshape(-1, 3))
    V = _normalise(np.asarray(camera_position, F32)[None, :] - P)
    ndv = np.einsum("ij,ij->i", N, V)
    n = F32(material.shininess)
    lp = np.asarray(light_position, F32)
    li = np.asarray(light_intensity, F32)
    dsum = np.zeros_like(P)
    ssum = np.zeros_like(P)
    for k in range(len(lp)):
        u = lp[k] - P
        inv = F32(1) / np.sqrt(np.einsum("ij,ij->i", u, u))
        ndl = np.einsum("ij,ij->i", N, u) * inv
        ldv = np.einsum("ij,ij->i", u, V) * inv
        lit = ndl > 0
        dsum += np.where(lit, ndl, F32(0))[:, None] * li[k]
        if model == "phong":
            base = F32(2) * ndl * ndv - ldv
        else:
            base = (ndl + ndv) / np.sqrt(np.maximum(F32(2) + F32(2) * ldv, F32(0)))
        base = np.clip(base, F32(0), F32(1))
        s = np.where(lit, np.power(base, n), F32(0))
        ssum += s[:, None] * li[k]
    img = (np.asarray(ambient_light, F32) * np.asarray(material.ambient, F32)
           + np.asarray(material.diffuse, F32) * dsum
           + np.asarray(material.specular, F32) * ssum)
    if valid is not None:
        img[~np.asarray(valid).reshape(-1)] = np.asarray(background, F32)
    return img.reshape(h, w, 3)
