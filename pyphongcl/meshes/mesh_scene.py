"""MeshScene: the flat world-space triangle soup the rasteriser consumes (corner positions,
corner normals, material ids, materials, texture coordinates and textures), checked when made."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..materials import Material
from .textures import Texture


@dataclass(repr=False)
class MeshScene:
    """triangles: (F, 3, 3) float64 corner positions (world space).
    normals: (F, 3, 3) float64 corner normals (load_scene: the mesh's vertex normals where it
    has them, else crease-angle smoothing, pyphongcl.meshes.smoothing); not necessarily unit
    length.
    material_ids: (F,) int32, each in [0, len(materials)).
    materials: list of pp.Material; material_names: one name per material (for reports).
    uvs: (F, 3, 2) float64 texture coordinates per corner (t upwards: see
    pyphongcl.meshes.textures), NaN for a triangle without coordinates; None where no
    material has a texture.
    textures: one Texture or None per material (the material's base-colour texture, which
    multiplies its diffuse colour); empty: none. The arrays and textures are not to be
    changed in place once rasterised (assign new ones: the rasteriser notices)."""

    triangles: np.ndarray
    normals: np.ndarray
    material_ids: np.ndarray
    materials: list[Material] = field(default_factory=list)
    material_names: list[str] = field(default_factory=list)
    uvs: np.ndarray | None = None
    textures: list[Texture | None] = field(default_factory=list)

    def __post_init__(self) -> None:
        tri = np.asarray(self.triangles, np.float64)
        nrm = np.asarray(self.normals, np.float64)
        ids = np.asarray(self.material_ids)
        if tri.ndim != 3 or tri.shape[1:] != (3, 3):
            raise ValueError(f"MeshScene.triangles: expected shape (F, 3, 3), got {tri.shape}")
        if nrm.shape != tri.shape:
            raise ValueError(f"MeshScene.normals: expected shape {tri.shape}, got {nrm.shape}")
        if ids.shape != (tri.shape[0],) or not np.issubdtype(ids.dtype, np.integer):
            raise ValueError(f"MeshScene.material_ids: expected ({tri.shape[0]},) integers, "
                             f"got {ids.dtype} {ids.shape}")
        if not np.all(np.isfinite(tri)):
            raise ValueError("MeshScene.triangles: NaN or Inf in vertex positions")
        if not np.all(np.isfinite(nrm)):
            raise ValueError("MeshScene.normals: NaN or Inf in normals")
        if len(ids) and (ids.min() < 0 or ids.max() >= len(self.materials)):
            raise ValueError(f"MeshScene.material_ids: values must lie in [0, "
                             f"{len(self.materials)}), got [{ids.min()}, {ids.max()}]")
        for i, m in enumerate(self.materials):
            if not isinstance(m, Material):
                raise TypeError(f"MeshScene.materials[{i}]: expected a pp.Material, "
                                f"got {type(m).__name__}")
        if not self.material_names:
            self.material_names = [f"material{i}" for i in range(len(self.materials))]
        textures: list[Texture | None] = (list(self.textures) if self.textures
                                          else [None] * len(self.materials))
        if len(textures) != len(self.materials):
            raise ValueError(f"MeshScene.textures: expected one entry (a Texture or None) per "
                             f"material, {len(self.materials)}, got {len(textures)}")
        for i, t in enumerate(textures):
            if t is not None and not isinstance(t, Texture):
                raise TypeError(f"MeshScene.textures[{i}]: expected a pyphongcl Texture or "
                                f"None, got {type(t).__name__}")
        uvs = self.uvs
        if uvs is not None:
            uvs = np.asarray(uvs, np.float64)
            if uvs.shape != (tri.shape[0], 3, 2):
                raise ValueError(f"MeshScene.uvs: expected shape ({tri.shape[0]}, 3, 2), got "
                                 f"{uvs.shape}")
            if np.any(np.isinf(uvs)):
                raise ValueError("MeshScene.uvs: infinite texture coordinates (NaN marks a "
                                 "triangle without any)")
        elif any(t is not None for t in textures):
            raise ValueError("MeshScene.uvs: textured materials need texture coordinates")
        self.triangles, self.normals, self.uvs, self.textures = tri, nrm, uvs, textures
        self.material_ids = ids.astype(np.int32)

    def __repr__(self) -> str:
        names = ", ".join(repr(str(n)) for n in self.material_names[:8])
        more = f", +{len(self.material_names) - 8} more" if len(self.material_names) > 8 else ""
        textured = sum(t is not None for t in self.textures)
        return (f"MeshScene({self.triangle_count} triangles, {len(self.materials)} "
                f"material{'' if len(self.materials) == 1 else 's'} [{names}{more}]"
                + (f", {textured} textured" if textured else "") + ")")

    @property
    def triangle_count(self) -> int:
        return int(self.triangles.shape[0])

    @property
    def has_textures(self) -> bool:
        """True if some material has a texture (and the scene texture coordinates)."""
        return self.uvs is not None and any(t is not None for t in self.textures)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) corners of the axis-aligned box around all vertices."""
        flat = self.triangles.reshape(-1, 3)
        return flat.min(axis=0), flat.max(axis=0)
