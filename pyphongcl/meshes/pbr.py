"""glTF's metallic-roughness materials as Phong parameters: `pbr_to_phong`.

The metallic-roughness model mapped as in the glTF 2.0 spec (Appendix B) with Blinn-Phong for
the lobe; b = baseColorFactor (RGB, linear), m = metallicFactor, r = roughnessFactor (both
clamped to [0, 1]):
    diffuse   = b * (1 - m)                       (glTF c_diff = lerp(b, 0, m))
    specular  = 0.04 * (1 - m) + b * m            (glTF F0 = lerp(0.04, b, m))
    shininess = clamp(2 / alpha^2 - 2, 1, 1e4), alpha = r^2
                (the Blinn-Phong exponent of a Beckmann lobe of roughness alpha, Walter et
                al. 2007; r = 0 gives 1e4)
    ambient   = PBR_AMBIENT_FRACTION * diffuse    (0: glTF has no ambient term)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

#: the mapping's constants (see the module docstring)
PBR_AMBIENT_FRACTION = 0.0
PBR_DIELECTRIC_F0 = 0.04
PBR_SHININESS_RANGE = (1.0, 1.0e4)


def pbr_to_phong(base_color: ArrayLike = (1.0, 1.0, 1.0), metallic: float = 1.0,
                 roughness: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(ambient, diffuse, specular, shininess) of the glTF metallic-roughness mapping
    (module docstring). base_color: linear RGB; metallic, roughness: clamped to [0, 1]."""
    b = np.asarray(base_color, np.float64)[:3]
    m = min(max(float(metallic), 0.0), 1.0)
    r = min(max(float(roughness), 0.0), 1.0)
    diffuse = b * (1.0 - m)
    specular = PBR_DIELECTRIC_F0 * (1.0 - m) + b * m
    lo, hi = PBR_SHININESS_RANGE
    alpha2 = r ** 4  # alpha = r^2
    n = hi if alpha2 == 0.0 else 2.0 / alpha2 - 2.0
    shininess = min(max(n, lo), hi)
    return PBR_AMBIENT_FRACTION * diffuse, diffuse, specular, shininess
