"""Triangle scenes: the MeshScene the rasteriser consumes, and load_scene (trimesh) that fills it.

A MeshScene is a flat world-space triangle soup: every triangle carries its own three corner
positions and corner normals, and a material id into `materials`. Node transforms are applied
at load time, so the rasteriser needs no scene graph.

Loading (`load_scene(path)`, `scene_from_trimesh(obj)`)
-------------------------------------------------------
Any file trimesh reads (OBJ + MTL, PLY, STL, glTF/GLB, ...) is loaded with
`trimesh.load_scene(path, process=False)`: vertices are neither merged nor reordered and
degenerate faces are kept (the rasteriser skips zero-area triangles). Every geometry node of
the scene graph is instanced with its world transform M (`scene.graph[node]`, parents
included); a geometry used by several nodes appears once per node; nodes holding no triangles
(points, paths) are skipped. Only the affine part of M is used (x' = A x + t).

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
- Otherwise (STL, OBJ without `vn`, glTF without NORMAL) every corner gets the face normal,
  computed from the world-space corners: unit((p1 - p0) x (p2 - p0)) (the normals stored in an
  STL are not used: they must agree with the winding anyway).
- Degenerate corners: a vertex normal that is zero or non-finite (before or after the
  transform) is replaced by the face normal; a zero-area triangle whose face normal is
  undefined gets (0, 0, 1). All stored normals are therefore finite and of unit length.

Materials (trimesh material -> pp.Material)
~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~
- OBJ / MTL (trimesh SimpleMaterial): ambient = Ka, diffuse = Kd, specular = Ks,
  shininess = Ns, with the exact floats of the MTL file: trimesh rounds its colours to 8 bits
  but keeps the parsed values in `material.kwargs` ('ka', 'kd', 'ks', 'ns'). A single value
  (`Ns 10`, `Ka 0`) is one grey level. Keys missing from an MTL material take the value of
  DEFAULT_MATERIAL (trimesh would put its grey 102/255 into Ka and Ks and 1.0 into Ns).
  A SimpleMaterial with no MTL values at all (built in code) uses its 8-bit colours / 255 and
  its `glossiness`; trimesh's placeholder material (all colours 102/255, no glossiness, as
  made for meshes with UVs but no material) counts as no material. Textures are ignored.
- glTF (trimesh PBRMaterial), the metallic-roughness model mapped as in the glTF 2.0 spec
  (Appendix B) with Blinn-Phong for the lobe; b = baseColorFactor (RGB, linear; white when
  absent; trimesh stores it as 8 bits, so it is b8 / 255), m = metallicFactor, r =
  roughnessFactor (both 1.0 when absent, as glTF specifies, clamped to [0, 1]):
      diffuse   = b * (1 - m)                       (glTF c_diff = lerp(b, 0, m))
      specular  = 0.04 * (1 - m) + b * m            (glTF F0 = lerp(0.04, b, m))
      shininess = clamp(2 / alpha^2 - 2, 1, 1e4), alpha = r^2
                  (the Blinn-Phong exponent of a Beckmann lobe of roughness alpha, Walter et
                  al. 2007; r = 0 gives 1e4)
      ambient   = PBR_AMBIENT_FRACTION * diffuse    (0: glTF has no ambient term)
  Textures (base colour, metallic-roughness, occlusion, emission) and alpha are ignored.
- Per-face materials: a trimesh MultiMaterial with `visual.face_materials` (glTF loaded with
  merge_primitives) maps face by face; a multi-material OBJ arrives as one geometry per
  `usemtl`. Per-face colours (ColorVisuals of kind 'face', e.g. a coloured PLY) become one
  material per distinct colour: DEFAULT_MATERIAL with diffuse = rgb / 255. Vertex colours are
  ignored.
- Meshes with no material get DEFAULT_MATERIAL (named "default"): ambient 0, diffuse 0.8
  grey, specular 0, shininess 32 (the Material() defaults).
- Dedupe: materials with the same name and the same converted values (e.g. one glTF material
  shared by several meshes, or several nodes instancing one geometry) are a single entry;
  different materials that share a name are told apart as "name_1", "name_2", ...
- Each MeshScene gets its own Material objects (DEFAULT_MATERIAL itself is never shared).

Errors: a missing file raises FileNotFoundError naming the path; a file trimesh cannot read
(unknown format, corrupt data, bad face indices, NaN/Inf vertices, invalid material values)
raises ValueError naming the file and the problem; a scene without any triangle raises
ValueError.
"""

from __future__ import annotations

import errno
import os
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


#: the material of meshes without one (a fresh copy goes into every MeshScene)
DEFAULT_MATERIAL = Material(ambient=(0.0, 0.0, 0.0), diffuse=(0.8, 0.8, 0.8),
                            specular=(0.0, 0.0, 0.0), shininess=32.0)
DEFAULT_MATERIAL_NAME = "default"
#: glTF mapping constants (see the module docstring)
PBR_AMBIENT_FRACTION = 0.0
PBR_DIELECTRIC_F0 = 0.04
PBR_SHININESS_RANGE = (1.0, 1.0e4)

_MTL_KEYS = ("ka", "kd", "ks", "ns")
_TRIMESH_DEFAULT_RGB = (102, 102, 102)  # trimesh.visual.color.DEFAULT_COLOR


def _trimesh():
    import trimesh  # imported on first use: `import pyphongcl` stays light

    return trimesh


def load_scene(path):
    """Load a mesh file (OBJ + MTL, PLY, STL, glTF/GLB, anything trimesh reads) as a MeshScene.

    `path` may also be an already loaded trimesh.Trimesh or trimesh.Scene (see
    scene_from_trimesh). Node transforms, normals and materials follow the rules of the module
    docstring. FileNotFoundError: no such file; ValueError: unreadable, unsupported or empty.
    """
    trimesh = _trimesh()
    if isinstance(path, (trimesh.Trimesh, trimesh.Scene)):
        return scene_from_trimesh(path)
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"load_scene: expected a file path or a trimesh Trimesh/Scene, got "
                        f"{type(path).__name__}")
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(errno.ENOENT, "mesh file not found", path)
    if not os.path.isfile(path):
        raise ValueError(f"{path}: not a regular file")
    try:
        loaded = trimesh.load_scene(path, process=False)
    except Exception as exc:  # trimesh raises anything from KeyError to NotImplementedError
        raise ValueError(f"{path}: cannot read mesh file ({type(exc).__name__}: {exc})") from exc
    return _convert(loaded, path)


def scene_from_trimesh(obj):
    """A MeshScene from an already loaded trimesh.Trimesh (identity transform) or trimesh.Scene
    (every geometry node at its world transform); same rules as load_scene."""
    trimesh = _trimesh()
    if not isinstance(obj, (trimesh.Trimesh, trimesh.Scene)):
        raise TypeError(f"scene_from_trimesh: expected a trimesh.Trimesh or trimesh.Scene, got "
                        f"{type(obj).__name__}")
    return _convert(obj, f"<{type(obj).__name__}>")


def pbr_to_phong(base_color=(1.0, 1.0, 1.0), metallic=1.0, roughness=1.0):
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


# ---------------------------------------------------------------------------------------------
# conversion


def _copy_material(m):
    return Material(ambient=m.ambient.copy(), diffuse=m.diffuse.copy(),
                    specular=m.specular.copy(), shininess=m.shininess)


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


def _rgb_value(value):
    """An MTL colour as parsed by trimesh (a float or a list of floats) -> (3,) or None."""
    if value is None:
        return None
    try:
        arr = np.asarray(value, np.float64).reshape(-1)
    except (TypeError, ValueError):
        return None
    if arr.size == 1:
        return np.repeat(arr, 3)
    if arr.size >= 3:
        return arr[:3]
    return None


def _scalar_value(value):
    try:
        arr = np.asarray(value, np.float64).reshape(-1)
    except (TypeError, ValueError):
        return None
    return float(arr[0]) if arr.size else None


def _rgb8(value):
    """A trimesh colour (uint8 RGBA, or floats in [0, 1]) as (3,) float64 in [0, 1]."""
    arr = np.asarray(value).reshape(-1)[:3]
    if arr.dtype.kind in "ui":
        return arr.astype(np.float64) / 255.0
    return arr.astype(np.float64)


def _is_trimesh_placeholder(mat):
    """trimesh's empty_material(): default colours, no glossiness, no MTL values."""
    for attr in ("ambient", "diffuse", "specular"):
        c = np.asarray(getattr(mat, attr, None)).reshape(-1)
        if c.size < 3 or tuple(int(x) for x in c[:3]) != _TRIMESH_DEFAULT_RGB:
            return False
    return not hasattr(mat, "_glossiness")


def _from_simple(mat):
    """Material fields from a trimesh SimpleMaterial (OBJ/MTL), or None for no material."""
    kw = getattr(mat, "kwargs", None) or {}
    from_mtl = any(k in kw for k in _MTL_KEYS)
    if not from_mtl and _is_trimesh_placeholder(mat):
        return None
    d = DEFAULT_MATERIAL
    fields = {}
    for key, attr, default in (("ka", "ambient", d.ambient), ("kd", "diffuse", d.diffuse),
                               ("ks", "specular", d.specular)):
        value = _rgb_value(kw.get(key))
        if value is None:
            value = default if from_mtl else _rgb8(getattr(mat, attr))
        fields[attr] = value
    ns = _scalar_value(kw["ns"]) if "ns" in kw else None
    if ns is None:
        ns = d.shininess if from_mtl else float(getattr(mat, "glossiness", d.shininess))
    fields["shininess"] = ns
    return fields


def _from_pbr(mat):
    base = mat.baseColorFactor
    base = np.ones(3) if base is None else _rgb8(base)
    metallic = 1.0 if mat.metallicFactor is None else mat.metallicFactor
    roughness = 1.0 if mat.roughnessFactor is None else mat.roughnessFactor
    ka, kd, ks, n = pbr_to_phong(base, metallic, roughness)
    return dict(ambient=ka, diffuse=kd, specular=ks, shininess=n)


def _material_entry(mat, label):
    """(name, Material) for one trimesh material; (None, None) for "no material"."""
    trimesh = _trimesh()
    kinds = trimesh.visual.material
    if mat is None:
        return None, None
    if isinstance(mat, kinds.PBRMaterial):
        fields = _from_pbr(mat)
    elif isinstance(mat, kinds.SimpleMaterial):
        fields = _from_simple(mat)
    else:  # an unknown kind: its colour if it offers one (e.g. to_simple), else default
        try:
            fields = _from_simple(mat.to_simple())
        except Exception:
            fields = None
    if fields is None:
        return None, None
    name = mat.name if isinstance(getattr(mat, "name", None), str) and mat.name else "unnamed"
    try:
        return name, Material(**fields)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{label}: material {name!r}: {exc}") from exc


def _face_materials(mesh, n_faces, label):
    """Per-face local ids (n_faces,) and the local list of (name, Material or None)."""
    trimesh = _trimesh()
    visual = getattr(mesh, "visual", None)
    zeros = np.zeros(n_faces, np.int64)
    if isinstance(visual, trimesh.visual.texture.TextureVisuals):
        mat = visual.material
        if isinstance(mat, trimesh.visual.material.MultiMaterial):
            entries = [_material_entry(m, label) for m in mat.materials]
            entries.append((None, None))  # faces with a bad index
            ids = np.full(n_faces, len(entries) - 1, np.int64)
            fm = visual.face_materials
            if fm is not None and len(fm) == n_faces:
                fm = np.asarray(fm, np.int64)
                ok = (fm >= 0) & (fm < len(mat.materials))
                ids[ok] = fm[ok]
            return ids, entries
        return zeros, [_material_entry(mat, label)]
    if isinstance(visual, trimesh.visual.color.ColorVisuals) and visual.kind == "face":
        colours = np.asarray(visual.face_colors)[:, :3]
        if colours.shape == (n_faces, 3):
            unique, ids = np.unique(colours, axis=0, return_inverse=True)
            entries = []
            for c in unique:
                c = [int(x) for x in c]
                entries.append((f"color_{c[0]:02x}{c[1]:02x}{c[2]:02x}",
                                Material(ambient=DEFAULT_MATERIAL.ambient,
                                         diffuse=np.array(c, np.float64) / 255.0,
                                         specular=DEFAULT_MATERIAL.specular,
                                         shininess=DEFAULT_MATERIAL.shininess)))
            return ids.reshape(-1).astype(np.int64), entries
    return zeros, [(None, None)]


def _has_vertex_normals(mesh):
    cache = getattr(mesh, "_cache", None)
    try:
        return cache is not None and "vertex_normals" in cache
    except Exception:
        return False


def _local_geometry(mesh, label):
    """Model-space data of one trimesh.Trimesh: corners (F,3,3), corner normals (F,3,3) or
    None, local material ids (F,) and entries; None when it has no triangles."""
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
    ids, entries = _face_materials(mesh, len(faces), label)
    return corners, normals, ids, entries


def _to_world(corners, normals, matrix, label):
    """World-space corners and unit corner normals (see the module docstring)."""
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
    face, face_ok = _unit(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    face[~face_ok] = (0.0, 0.0, 1.0)
    out = np.broadcast_to(face[:, None, :], tri.shape).copy()
    if normals is not None:
        cof = _cofactor(a) * (-1.0 if det < 0.0 else 1.0)
        with np.errstate(over="ignore", invalid="ignore"):
            n_world = normals @ cof.T
        n_world, ok = _unit(n_world)
        out[ok] = n_world[ok]
    return tri, out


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


def _convert(obj, label):
    locals_ = {}
    tris, nrms, ids = [], [], []
    materials, names, index = [], [], {}
    name_counts = {}

    def global_id(name, mat):
        if mat is None:
            name, mat = DEFAULT_MATERIAL_NAME, DEFAULT_MATERIAL
        key = (name, *mat.ambient, *mat.diffuse, *mat.specular, mat.shininess)
        if key not in index:
            count = name_counts.get(name, 0)
            name_counts[name] = count + 1
            index[key] = len(materials)
            materials.append(_copy_material(mat))
            names.append(name if count == 0 else f"{name}_{count}")
        return index[key]

    for key, mesh, matrix in _instances(obj):
        geom_label = f"{label} (geometry {key!r})"
        if key not in locals_:
            try:
                locals_[key] = _local_geometry(mesh, geom_label)
            except IndexError as exc:
                raise ValueError(f"{geom_label}: {exc}") from exc
        local = locals_[key]
        if local is None:
            continue
        corners, normals, local_ids, entries = local
        tri, nrm = _to_world(corners, normals, matrix, geom_label)
        lookup = np.zeros(len(entries), np.int32)
        for j in np.unique(local_ids):  # register only the materials some face uses
            lookup[j] = global_id(*entries[j])
        tris.append(tri)
        nrms.append(nrm)
        ids.append(lookup[local_ids])
    if not tris:
        raise ValueError(f"{label}: no triangles to render (empty scene, or a file trimesh "
                         f"could not parse)")
    return MeshScene(triangles=np.concatenate(tris), normals=np.concatenate(nrms),
                     material_ids=np.concatenate(ids), materials=materials,
                     material_names=names)
