"""Materials: the Phong constants ka, kd, ks (linear RGB, 1.0 = 255) and the exponent n.

A material table is a list of Material; a G-buffer's material_id indexes it (-1 = background).
Energy-conserving normalisation factors for the specular lobe (used when
`energy_conserving=True`), both multiplying S * (N.L):

- Phong:       c(n) = (n + 2) / (2 pi)                               (Lewis 1994, "Making
  Shaders More Physically Plausible", Computer Graphics Forum 13(2))
- Blinn-Phong: c(n) = (n + 2)(n + 4) / (8 pi (2^(-n/2) + n))         (Giesen 2009, "Derivation
  of Phong and Blinn-Phong BRDF normalization factors"); the popular (n + 8) / (8 pi) is an
  approximation of it that over-reflects by up to ~7.5%.

Diffuse is kd / pi (Lambert).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Union

import numpy as np
from numpy.typing import ArrayLike

from ._validate import as_float_array, require_finite, rgb
from .layout import MATERIAL


def specular_normalisation(n: ArrayLike, model: str) -> np.ndarray:
    """c(n) of the energy-conserving specular lobe for `model` ("phong" or "blinn-phong")."""
    n = np.asarray(n, dtype=np.float64)
    if model == "phong":
        return (n + 2.0) / (2.0 * math.pi)
    return (n + 2.0) * (n + 4.0) / (8.0 * math.pi * (np.exp2(-0.5 * n) + n))


class Material:
    """One Phong material. Colours are (r, g, b) linear floats (uint8 and uint16 arrays mean
    value/255 and value/65535)."""

    ambient: np.ndarray
    diffuse: np.ndarray
    specular: np.ndarray
    shininess: float

    def __init__(self, ambient: ArrayLike = (0.0, 0.0, 0.0),
                 diffuse: ArrayLike = (0.8, 0.8, 0.8), specular: ArrayLike = (0.0, 0.0, 0.0),
                 shininess: float = 32.0) -> None:
        self.ambient = rgb("Material.ambient", ambient)
        self.diffuse = rgb("Material.diffuse", diffuse)
        self.specular = rgb("Material.specular", specular)
        n = as_float_array("Material.shininess", shininess)
        if n.shape != ():
            raise ValueError(f"Material.shininess: expected a scalar, got shape {n.shape}")
        require_finite("Material.shininess", n)
        if n < 0:
            raise ValueError(f"Material.shininess: must be >= 0, got {float(n)}")
        self.shininess = float(n)

    def __repr__(self) -> str:
        # plain floats: NumPy 2 prints its scalars as np.float64(0.8)
        def rgb3(c):
            return "(" + ", ".join(repr(float(v)) for v in c) + ")"
        return (f"Material(ambient={rgb3(self.ambient)}, diffuse={rgb3(self.diffuse)}, "
                f"specular={rgb3(self.specular)}, shininess={float(self.shininess)!r})")


#: what `materials` takes (Shader.shade, pp.reference.shade): None, one Material or a list of them
Materials = Union[Material, Sequence[Material], None]


def collect_materials(materials: Materials) -> list[Material]:
    """`materials` (None, one Material or a sequence) as a list of Material (possibly empty)."""
    if materials is None:
        return []
    if isinstance(materials, Material):
        return [materials]
    if not isinstance(materials, (list, tuple)):
        raise TypeError(f"materials: expected a Material or a list of them, got "
                        f"{type(materials).__name__}")
    for i, m in enumerate(materials):
        if not isinstance(m, Material):
            raise TypeError(f"materials[{i}]: expected a Material, got {type(m).__name__}")
    return list(materials)


def material_table(materials: Sequence[Material], model: str) -> np.ndarray:
    """The kernel's table, float64 (MATERIAL.size, M), rows by name (pyphongcl/layout.py
    MATERIAL). M >= 1."""
    if not materials:
        materials = [Material()]  # unused fields still need a valid address
    n = np.array([m.shininess for m in materials])
    return MATERIAL.pack(len(materials), ka=[m.ambient for m in materials],
                         kd=[m.diffuse for m in materials], ks=[m.specular for m in materials],
                         n=n, norm=specular_normalisation(n, model))
