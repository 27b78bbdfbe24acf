"""Triangle scenes: the MeshScene the rasteriser consumes, and load_scene (trimesh) that fills it.

A MeshScene is a flat world-space triangle soup: every triangle carries its own three corner
positions and corner normals, and a material id into `materials`. Node transforms are applied
at load time, so the rasteriser needs no scene graph.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .materials import Material


@dataclass
class MeshScene:
    """triangles: (F, 3, 3) float64 corner positions (world space).
    normals: (F, 3, 3) float64 corner normals (smooth vertex normals where the mesh has
    them, else the face normal on all three corners); not necessarily unit length.
    material_ids: (F,) int32, each in [0, len(materials)).
    materials: list of pp.Material; material_names: one name per material (for reports)."""

    triangles: np.ndarray
    normals: np.ndarray
    material_ids: np.ndarray
    materials: list = field(default_factory=list)
    material_names: list = field(default_factory=list)

    def __post_init__(self):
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
        self.triangles, self.normals = tri, nrm
        self.material_ids = ids.astype(np.int32)

    @property
    def triangle_count(self):
        return int(self.triangles.shape[0])

    def bounds(self):
        """(min, max) corners of the axis-aligned box around all vertices."""
        flat = self.triangles.reshape(-1, 3)
        return flat.min(axis=0), flat.max(axis=0)
