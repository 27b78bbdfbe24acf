"""Every geometry node of a trimesh scene at its world transform: each geometry's model-space
corners, corner normals, texture coordinates and per-face materials, then the world-space
corners and unit normals of each node that instances it.

Every geometry node of the scene graph is instanced with its world transform M
(`scene.graph[node]`, parents included); a geometry used by several nodes appears once per
node; nodes holding no triangles (points, paths) are skipped. Only the affine part of M is
used (x' = A x + t).

Normals
~~~~~~~
- A normal n transforms with the inverse transpose: n' = sign(det A) * cof(A) n, where
  cof(A) = det(A) A^-T (computed from cross products, so it exists even for singular A); the
  result is normalised to unit length. For a mirroring transform (det A < 0) the corner order
  of each triangle is reversed as well, so the winding (counter-clockwise = front) and the
  normals stay consistent: the geometric normal (p1 - p0) x (p2 - p0) of a stored triangle
  points to the same side as its corner normals.
- Smooth normals: a geometry "has vertex normals" when trimesh holds them in its cache,
  `'vertex_normals' in mesh._cache`, right after loading. trimesh fills that cache only from
  normals stored in the file (OBJ `vn`, PLY nx/ny/nz, glTF NORMAL) or assigned by the caller;
  the lazily computed (angle-weighted) normals appear there only after something read
  `mesh.vertex_normals`, which this module never does. trimesh's own exporters (PLY, glTF)
  use the same test to decide whether a mesh has normals. Such meshes get their transformed
  vertex normals on the corners.
- Otherwise (STL, OBJ without `vn`, glTF without NORMAL, a trimesh object made in code) the
  corners get crease-angle normals (pyphongcl.meshes.smoothing: Blender's auto smooth rule,
  `smooth_angle` degrees, default 30), computed in model space with NumPy alone and then
  transformed as vertex normals are; smooth_angle=None: every corner gets the face normal,
  computed from the world-space corners: unit((p1 - p0) x (p2 - p0)) (the normals stored in an
  STL are not used: they must agree with the winding anyway).
- Degenerate corners: a vertex normal that is zero or non-finite (before or after the
  transform) is replaced by the face normal; a zero-area triangle whose face normal is
  undefined gets (0, 0, 1). All stored normals are therefore finite and of unit length.
"""

from __future__ import annotations

import numpy as np

from .smoothing import crease_normals
from .trimesh_import import _trimesh
from .trimesh_materials import _face_materials


def _unit(v):
    """v / |v| along the last axis, and a mask of the rows where that is defined."""
    with np.errstate(over="ignore", invalid="ignore"):
        length = np.linalg.norm(v, axis=-1, keepdims=True)
        ok = np.isfinite(length) & (length > 0.0)
        out = np.where(ok, v / np.where(ok, length, 1.0), 0.0)
    return out, ok[..., 0]


def _cofactor(a):
    """cof(a) = det(a) a^-T: its columns are the cross products of a's columns."""
    c0, c1, c2 = a[:, 0], a[:, 1], a[:, 2]
    return np.column_stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)])


def _has_vertex_normals(mesh):
    cache = getattr(mesh, "_cache", None)
    try:
        return cache is not None and "vertex_normals" in cache
    except Exception:
        return False


def _corner_uvs(mesh, faces, n_vertices):
    """(F, 3, 2) texture coordinates of the corners (trimesh's visual.uv), NaN for triangles
    with a non-finite one; None where the mesh has none."""
    trimesh = _trimesh()
    visual = getattr(mesh, "visual", None)
    if not isinstance(visual, trimesh.visual.texture.TextureVisuals):
        return None
    uv = getattr(visual, "uv", None)
    if uv is None:
        return None
    uv = np.asarray(uv, np.float64)
    if uv.ndim != 2 or uv.shape[0] != n_vertices or uv.shape[1] < 2:
        return None
    corners = uv[:, :2][faces]
    corners[~np.all(np.isfinite(corners), axis=(1, 2))] = np.nan
    return corners


def _local_geometry(mesh, label, finder, smooth_angle=None):
    """Model-space data of one trimesh.Trimesh: corners (F,3,3), corner normals (F,3,3) or
    None, corner texture coordinates (F,3,2) or None, local material ids (F,) and entries;
    None when it has no triangles. smooth_angle: the crease angle (degrees) of the normals
    of a mesh without vertex normals; None: none (face normals)."""
    faces = np.asarray(mesh.faces)
    if faces.size == 0:
        return None
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.dtype.kind not in "ui":
        raise ValueError(f"{label}: faces must be (F, 3) integer indices, got {faces.dtype} "
                         f"{faces.shape}")
    vertices = np.asarray(mesh.vertices, np.float64)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError(f"{label}: face indices out of range [0, {len(vertices)}): "
                         f"[{faces.min()}, {faces.max()}]")
    corners = vertices[faces]
    if not np.all(np.isfinite(corners)):
        raise ValueError(f"{label}: NaN or Inf in vertex positions")
    normals = None
    if _has_vertex_normals(mesh):
        vn = np.asarray(mesh.vertex_normals, np.float64)
        if vn.shape == vertices.shape:
            normals = vn[faces]
    if normals is None and smooth_angle is not None:
        normals = crease_normals(corners, smooth_angle)
    ids, entries = _face_materials(mesh, len(faces), label, finder)
    return corners, normals, _corner_uvs(mesh, faces, len(vertices)), ids, entries


def _to_world(corners, normals, matrix, label, uvs=None):
    """World-space corners, unit corner normals (see the module docstring) and the corner
    texture coordinates in the corners' order."""
    m = np.asarray(matrix, np.float64)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise ValueError(f"{label}: node transform must be a finite 4x4 matrix")
    a, t = m[:3, :3], m[:3, 3]
    tri = corners @ a.T + t
    det = float(np.linalg.det(a))
    if not np.all(np.isfinite(tri)):
        raise ValueError(f"{label}: vertex positions overflow after the node transform")
    if det < 0.0:  # mirroring: reverse the winding to keep front faces front
        tri = tri[:, [0, 2, 1]]
        if normals is not None:
            normals = normals[:, [0, 2, 1]]
        if uvs is not None:
            uvs = uvs[:, [0, 2, 1]]
    face, face_ok = _unit(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    face[~face_ok] = (0.0, 0.0, 1.0)
    out = np.broadcast_to(face[:, None, :], tri.shape).copy()
    if normals is not None:
        cof = _cofactor(a) * (-1.0 if det < 0.0 else 1.0)
        with np.errstate(over="ignore", invalid="ignore"):
            n_world = normals @ cof.T
        n_world, ok = _unit(n_world)
        out[ok] = n_world[ok]
    return tri, out, uvs


def _instances(obj):
    """(key, trimesh.Trimesh, world 4x4) for every geometry node (a Trimesh: one, identity)."""
    trimesh = _trimesh()
    if isinstance(obj, trimesh.Trimesh):
        return [("mesh", obj, np.eye(4))]
    out = []
    for node in obj.graph.nodes_geometry:
        matrix, geom_name = obj.graph[node]
        geom = obj.geometry.get(geom_name)
        if isinstance(geom, trimesh.Trimesh):
            out.append((geom_name, geom, matrix))
    return out
