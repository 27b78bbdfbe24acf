"""trimesh's materials as pp.Material: one (name, Material, Texture) entry per trimesh material,
and per face of a mesh (the loader dedupes them into the scene's table).

- OBJ / MTL (trimesh SimpleMaterial): ambient = Ka, diffuse = Kd, specular = Ks,
  shininess = Ns, with the exact floats of the MTL file: trimesh rounds its colours to 8 bits
  but keeps the parsed values in `material.kwargs` ('ka', 'kd', 'ks', 'ns'). A single value
  (`Ns 10`, `Ka 0`) is one grey level. Keys missing from an MTL material take the value of
  DEFAULT_MATERIAL (trimesh would put its grey 102/255 into Ka and Ks and 1.0 into Ns).
  A SimpleMaterial with no MTL values at all (built in code) uses its 8-bit colours / 255 and
  its `glossiness`; trimesh's placeholder material (all colours 102/255, no glossiness, as
  made for meshes with UVs but no material) counts as no material. A `map_Kd` texture
  multiplies Kd (the MTL convention; Kd absent: 1, the texture alone), see
  pyphongcl.meshes.textures.
- glTF (trimesh PBRMaterial): pbr_to_phong (pyphongcl.meshes.pbr) of b = baseColorFactor
  (RGB, linear; white when absent; trimesh stores it as 8 bits, so it is b8 / 255),
  metallicFactor and roughnessFactor (both 1.0 when absent, as glTF specifies).
  The base-colour texture multiplies the diffuse colour (glTF: base = baseColorFactor *
  texture, then pbr_to_phong, which is linear in b), see pyphongcl.meshes.textures; the other
  textures (metallic-roughness, occlusion, emission, normal) and alpha are ignored.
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
"""

from __future__ import annotations

import numpy as np

from ..materials import Material
from .pbr import pbr_to_phong
from .trimesh_import import _trimesh

#: the material of meshes without one (a fresh copy goes into every MeshScene)
DEFAULT_MATERIAL = Material(ambient=(0.0, 0.0, 0.0), diffuse=(0.8, 0.8, 0.8),
                            specular=(0.0, 0.0, 0.0), shininess=32.0)
DEFAULT_MATERIAL_NAME = "default"

_MTL_KEYS = ("ka", "kd", "ks", "ns")
_TRIMESH_DEFAULT_RGB = (102, 102, 102)  # trimesh.visual.color.DEFAULT_COLOR


def _copy_material(m):
    return Material(ambient=m.ambient.copy(), diffuse=m.diffuse.copy(),
                    specular=m.specular.copy(), shininess=m.shininess)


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


def _from_simple(mat, textured=False):
    """Material fields from a trimesh SimpleMaterial (OBJ/MTL), or None for no material.
    textured: the material has a map_Kd texture (a material even without MTL colours; Kd
    absent: 1, the texture alone)."""
    kw = getattr(mat, "kwargs", None) or {}
    from_mtl = textured or any(k in kw for k in _MTL_KEYS)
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
    if textured and _rgb_value(kw.get("kd")) is None:
        fields["diffuse"] = np.ones(3)
    return fields


def _from_pbr(mat):
    base = mat.baseColorFactor
    base = np.ones(3) if base is None else _rgb8(base)
    metallic = 1.0 if mat.metallicFactor is None else mat.metallicFactor
    roughness = 1.0 if mat.roughnessFactor is None else mat.roughnessFactor
    ka, kd, ks, n = pbr_to_phong(base, metallic, roughness)
    return dict(ambient=ka, diffuse=kd, specular=ks, shininess=n)


def _material_entry(mat, label, finder):
    """(name, Material, Texture or None) for one trimesh material; (None, None, None) for "no
    material"."""
    trimesh = _trimesh()
    kinds = trimesh.visual.material
    if mat is None:
        return None, None, None
    name = mat.name if isinstance(getattr(mat, "name", None), str) and mat.name else "unnamed"
    texture = None
    if isinstance(mat, kinds.PBRMaterial):
        texture = finder.texture(mat, f"{label}: material {name!r}")
        fields = _from_pbr(mat)
    elif isinstance(mat, kinds.SimpleMaterial):
        texture = finder.texture(mat, f"{label}: material {name!r}")
        fields = _from_simple(mat, textured=texture is not None)
    else:  # an unknown kind: its colour if it offers one (e.g. to_simple), else default
        try:
            fields = _from_simple(mat.to_simple())
        except Exception:
            fields = None
    if fields is None:
        return None, None, None
    try:
        return name, Material(**fields), texture
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{label}: material {name!r}: {exc}") from exc


def _face_materials(mesh, n_faces, label, finder):
    """Per-face local ids (n_faces,) and the local list of (name, Material or None, Texture
    or None)."""
    trimesh = _trimesh()
    visual = getattr(mesh, "visual", None)
    zeros = np.zeros(n_faces, np.int64)
    if isinstance(visual, trimesh.visual.texture.TextureVisuals):
        mat = visual.material
        if isinstance(mat, trimesh.visual.material.MultiMaterial):
            entries = [_material_entry(m, label, finder) for m in mat.materials]
            entries.append((None, None, None))  # faces with a bad index
            ids = np.full(n_faces, len(entries) - 1, np.int64)
            fm = visual.face_materials
            if fm is not None and len(fm) == n_faces:
                fm = np.asarray(fm, np.int64)
                ok = (fm >= 0) & (fm < len(mat.materials))
                ids[ok] = fm[ok]
            return ids, entries
        return zeros, [_material_entry(mat, label, finder)]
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
                                         shininess=DEFAULT_MATERIAL.shininess), None))
            return ids.reshape(-1).astype(np.int64), entries
    return zeros, [(None, None, None)]
