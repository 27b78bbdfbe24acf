"""Loading a mesh file (or a trimesh object) as a MeshScene: `load_scene`, `scene_from_trimesh`,
and the scene's material table (one entry per distinct material some face uses).

Loading (`load_scene(path)`, `scene_from_trimesh(obj)`)
-------------------------------------------------------
Any file trimesh reads (OBJ + MTL, PLY, STL, glTF/GLB, ...) is loaded with
`trimesh.load_scene(path, process=False)`: vertices are neither merged nor reordered and
degenerate faces are kept (the rasteriser skips zero-area triangles). Node transforms and
normals follow pyphongcl.meshes.instancing, materials trimesh_materials (glTF: pbr), textures
textures and texture_finder.

A scene of several geometries none of which has a material (or face colours), e.g. a
trimesh.Scene built in code without visuals, collapses to the one material "default": a
RuntimeWarning says so. (A single mesh without material gets it silently: there is nothing
to tell apart.)

Errors: a missing file raises FileNotFoundError naming the path; a file trimesh cannot read
(unknown format, corrupt data, bad face indices, NaN/Inf vertices, invalid material values)
raises ValueError naming the file and the problem; a scene without any triangle raises
ValueError.
"""

from __future__ import annotations

import errno
import os
import warnings
from typing import Any

import numpy as np

from ..materials import Material
from .instancing import _instances, _local_geometry, _to_world
from .mesh_scene import MeshScene
from .smoothing import DEFAULT_SMOOTH_ANGLE, check_smooth_angle
from .texture_finder import _TextureFinder
from .textures import Texture
from .trimesh_import import _trimesh
from .trimesh_materials import DEFAULT_MATERIAL, DEFAULT_MATERIAL_NAME, _copy_material


def load_scene(path: str | os.PathLike | Any,
               smooth_angle: float | None = DEFAULT_SMOOTH_ANGLE) -> MeshScene:
    """Load a mesh file (OBJ + MTL, PLY, STL, glTF/GLB, anything trimesh reads) as a MeshScene.

    `path` may also be an already loaded trimesh.Trimesh or trimesh.Scene (see
    scene_from_trimesh). Node transforms, normals and materials follow the rules of
    pyphongcl.meshes.instancing and trimesh_materials.

    smooth_angle: normals of meshes that store none (STL, OBJ without `vn`, glTF without
    NORMAL, trimesh objects made in code). Faces meeting at less than this many degrees
    shade smooth across their shared corners, sharper edges stay hard: Blender's auto
    smooth rule, default 30 (DEFAULT_SMOOTH_ANGLE); 180 smooths everything, None keeps
    every face flat (its face normal). Vertex normals stored in the file are always used
    as they are. See pyphongcl.meshes.smoothing.

    FileNotFoundError: no such file; ValueError: unreadable, unsupported or empty, or a
    smooth_angle outside [0, 180].
    """
    trimesh = _trimesh()
    smooth_angle = check_smooth_angle(smooth_angle)
    if isinstance(path, (trimesh.Trimesh, trimesh.Scene)):
        return scene_from_trimesh(path, smooth_angle)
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
    finder = _TextureFinder(path)
    if finder.gltf is not None:
        finder.gltf.bind(loaded)
    return _convert(loaded, path, finder, smooth_angle)


def scene_from_trimesh(obj: Any,
                       smooth_angle: float | None = DEFAULT_SMOOTH_ANGLE) -> MeshScene:
    """A MeshScene from an already loaded trimesh.Trimesh (identity transform) or trimesh.Scene
    (every geometry node at its world transform); same rules as load_scene (smooth_angle
    included)."""
    trimesh = _trimesh()
    if not isinstance(obj, (trimesh.Trimesh, trimesh.Scene)):
        raise TypeError(f"scene_from_trimesh: expected a trimesh.Trimesh or trimesh.Scene, got "
                        f"{type(obj).__name__}")
    return _convert(obj, f"<{type(obj).__name__}>", None, check_smooth_angle(smooth_angle))


def _convert(obj, label, finder=None, smooth_angle=None):
    finder = finder if finder is not None else _TextureFinder(None)
    locals_ = {}
    tris, nrms, uvs, ids = [], [], [], []
    materials: list[Material] = []
    names: list[str] = []
    textures: list[Texture | None] = []
    index: dict[tuple, int] = {}
    name_counts: dict[str, int] = {}
    untextured = set()   # textured materials used by faces without texture coordinates

    own = []   # materials (or face colours) of the scene itself, before any fallback

    def global_id(name, mat, texture):
        if mat is None:
            name, mat = DEFAULT_MATERIAL_NAME, DEFAULT_MATERIAL
        else:
            own.append(name)
        key = (name, *mat.ambient, *mat.diffuse, *mat.specular, mat.shininess,
               None if texture is None else id(texture))
        if key not in index:
            count = name_counts.get(name, 0)
            name_counts[name] = count + 1
            index[key] = len(materials)
            materials.append(_copy_material(mat))
            names.append(name if count == 0 else f"{name}_{count}")
            textures.append(texture)
        return index[key]

    for key, mesh, matrix in _instances(obj):
        geom_label = f"{label} (geometry {key!r})"
        if key not in locals_:
            try:
                locals_[key] = _local_geometry(mesh, geom_label, finder, smooth_angle)
            except IndexError as exc:
                raise ValueError(f"{geom_label}: {exc}") from exc
        local = locals_[key]
        if local is None:
            continue
        corners, normals, uv, local_ids, entries = local
        tri, nrm, uv = _to_world(corners, normals, matrix, geom_label, uv)
        lookup = np.zeros(len(entries), np.int32)
        for j in np.unique(local_ids):  # register only the materials some face uses
            lookup[j] = global_id(*entries[j])
            if entries[j][2] is not None and (uv is None or np.any(np.isnan(
                    uv[local_ids == j]))):
                untextured.add((geom_label, names[lookup[j]]))
        tris.append(tri)
        nrms.append(nrm)
        uvs.append(np.full((len(tri), 3, 2), np.nan) if uv is None else uv)
        ids.append(lookup[local_ids])
    if not tris:
        raise ValueError(f"{label}: no triangles to render (empty scene, or a file trimesh "
                         f"could not parse)")
    for geom_label, name in sorted(untextured):
        warnings.warn(f"{geom_label}: material {name!r} has a texture but (some of) its faces "
                      "have no texture coordinates: those get its constant diffuse colour",
                      RuntimeWarning, stacklevel=3)
    if len(locals_) > 1 and not own:
        # several objects and not one material among them: they all look alike
        warnings.warn(f"{label}: no materials in the scene (none of its {len(locals_)} "
                      f"geometries has a material or face colours): every face gets the one "
                      f"material {DEFAULT_MATERIAL_NAME!r} (pp.Material(): diffuse 0.8 grey); "
                      "give materials in a settings file, or set scene.materials",
                      RuntimeWarning, stacklevel=3)
    textured = any(t is not None for t in textures)
    return MeshScene(triangles=np.concatenate(tris), normals=np.concatenate(nrms),
                     material_ids=np.concatenate(ids), materials=materials,
                     material_names=names, uvs=np.concatenate(uvs) if textured else None,
                     textures=textures)
