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
  made for meshes with UVs but no material) counts as no material. A `map_Kd` texture
  multiplies Kd (the MTL convention; Kd absent: 1, the texture alone), see Textures below.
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
  The base-colour texture multiplies the diffuse colour (glTF: base = baseColorFactor *
  texture, then the mapping above, which is linear in b), see Textures below; the other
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

Textures
~~~~~~~~
Base-colour textures only: MTL `map_Kd` and glTF `baseColorTexture`, one per material
(`scene.textures[m]`, a Texture or None), sampled by the rasteriser (pyphongcl/passes/raster.py,
kernels/texture.h) with bilinear filtering and repeat wrap at the pixel's interpolated texture
coordinates, times the material's diffuse colour: the per-pixel diffuse of the G-buffer.
- Texture coordinates: trimesh's `mesh.visual.uv` (t upwards, 0 at the bottom row of the
  image; trimesh flips glTF's), per corner in `scene.uvs` (F, 3, 2); NaN for the faces of a
  geometry without coordinates, whose textured materials then give their constant diffuse
  (with a warning). Texel (i, j) (row j from the top) is centred at ((i + 0.5) / W,
  1 - (j + 0.5) / H), as in OpenGL and glTF.
- Images are read with OpenImageIO (read_texture), not through trimesh (whose images need
  Pillow, and Pillow reads 16-bit RGB PNGs as 8 bits and no EXR): OBJ: the file `map_Kd`
  names (options such as `-s`, `-o`, `-clamp` are parsed and ignored, with a warning),
  relative to the MTL's folder, else the OBJ's; glTF/GLB: the material's image, from its
  file, data URI or buffer view (GLB binary chunk), found by reading the file's JSON.
  trimesh keeps no glTF material index: its material objects are bound to the file's
  materials through the primitives (one geometry per triangle primitive, in the file's order,
  checked against their vertex counts), else matched by name and factors (materials that
  trimesh cannot tell apart but whose images differ: untextured, with a warning). Only
  where that finds nothing (a trimesh object made elsewhere) is an 8-bit PIL image that
  trimesh loaded itself used (Pillow installed).
- Colour: integer images (8- and 16-bit) are sRGB-decoded to linear (IEC 61966-2-1): glTF
  specifies sRGB base colour, and an MTL `map_Kd` is sRGB by convention; float images (EXR,
  HDR, float TIFF) are taken as linear. Grey images are replicated to RGB; alpha is ignored;
  negative or non-finite texels of float images become 0 (with a warning).
- Left out: texture transforms (KHR_texture_transform, `-s`/`-o`), texCoord sets other than
  the first (trimesh loads only TEXCOORD_0), non-repeat samplers (sampled with repeat, with a
  warning), mipmaps (minified textures alias).
- glTF files without NORMAL attributes get face normals: they come out faceted.

Errors: a missing file raises FileNotFoundError naming the path; a file trimesh cannot read
(unknown format, corrupt data, bad face indices, NaN/Inf vertices, invalid material values)
raises ValueError naming the file and the problem; a scene without any triangle raises
ValueError.
"""

from __future__ import annotations

import base64
import errno
import json
import os
import re
import struct
import tempfile
import urllib.parse
import warnings
from dataclasses import dataclass, field

import numpy as np

from .color import srgb_to_linear
from .materials import Material


class Texture:
    """A base-colour texture: `image` (H, W, 3) float32 linear RGB (row 0 at the top of the
    image; finite, >= 0; an (H, W) grey image is replicated), read-only; `source`: where it
    came from (a path or a label, for reports)."""

    def __init__(self, image, source=""):
        img = np.array(image, np.float32)
        if img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        if img.ndim != 3 or img.shape[2] != 3 or img.shape[0] < 1 or img.shape[1] < 1:
            raise ValueError(f"Texture: expected an (H, W, 3) or (H, W) image, got shape "
                             f"{np.shape(image)}")
        if not np.all(np.isfinite(img)):
            raise ValueError("Texture: NaN or Inf texels")
        if np.any(img < 0):
            raise ValueError("Texture: negative texels")
        img.setflags(write=False)
        self.image, self.source = img, str(source)

    @property
    def height(self):
        return int(self.image.shape[0])

    @property
    def width(self):
        return int(self.image.shape[1])

    def __repr__(self):
        return f"Texture({self.width}x{self.height}, {self.source!r})"


def read_texture(path, srgb=None):
    """A Texture from an image file (anything OpenImageIO reads; the first subimage, full
    resolution). srgb: decode sRGB to linear; None: for integer formats (8- and 16-bit), not
    for float ones (EXR, HDR, float TIFF). Channels R, G, B by name where the file names them
    (OpenImageIO lists EXR channels sorted), else the first three; one or two channels (grey,
    grey + alpha): grey. Negative and non-finite texels of float images become 0 (warned).
    FileNotFoundError: no such file; ValueError: unreadable."""
    import OpenImageIO as oiio

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(errno.ENOENT, "texture image not found", path)
    oiio.geterror()
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise ValueError(f"{path}: cannot read the texture image "
                         f"({oiio.geterror().strip() or 'unknown format'})")
    try:
        spec = inp.spec()
        fmt = spec.format.basetype
        # 8 and 16 bits as stored, scaled here in float64 (OpenImageIO's float conversion
        # rounds v / 255 to float32 first); other formats as float
        native = {oiio.UINT8: ("uint8", 255.0), oiio.UINT16: ("uint16", 65535.0)}.get(fmt)
        pixels = inp.read_image(0, 0, 0, spec.nchannels, native[0] if native else "float")
        names = list(spec.channelnames)
    finally:
        inp.close()
    if pixels is None:
        raise ValueError(f"{path}: cannot read the texture image ({oiio.geterror().strip()})")
    pixels = np.asarray(pixels, np.float64).reshape(spec.height, spec.width, spec.nchannels)
    if native:
        pixels /= native[1]
    integer = fmt not in (oiio.HALF, oiio.FLOAT, oiio.DOUBLE)
    upper = [n.upper() for n in names]
    if all(c in upper for c in "RGB"):
        rgb = pixels[:, :, [upper.index(c) for c in "RGB"]]
    elif spec.nchannels >= 3:
        rgb = pixels[:, :, :3]
    else:
        grey = upper.index("Y") if "Y" in upper else 0
        rgb = np.repeat(pixels[:, :, grey:grey + 1], 3, axis=2)
    if not integer:
        bad = ~np.isfinite(rgb) | (rgb < 0)
        if np.any(bad):
            warnings.warn(f"{path}: {int(bad.sum())} negative or non-finite texel value(s) "
                          "set to 0", RuntimeWarning, stacklevel=2)
            rgb = np.where(bad, 0.0, rgb)
    if integer if srgb is None else srgb:
        rgb = srgb_to_linear(np.clip(rgb, 0.0, 1.0))
    return Texture(rgb, source=path)


@dataclass
class MeshScene:
    """triangles: (F, 3, 3) float64 corner positions (world space).
    normals: (F, 3, 3) float64 corner normals (smooth vertex normals where the mesh has
    them, else the face normal on all three corners); not necessarily unit length.
    material_ids: (F,) int32, each in [0, len(materials)).
    materials: list of pp.Material; material_names: one name per material (for reports).
    uvs: (F, 3, 2) float64 texture coordinates per corner (t upwards: see the module
    docstring), NaN for a triangle without coordinates; None where no material has a texture.
    textures: one Texture or None per material (the material's base-colour texture, which
    multiplies its diffuse colour); empty: none. The arrays and textures are not to be
    changed in place once rasterised (assign new ones: the rasteriser notices)."""

    triangles: np.ndarray
    normals: np.ndarray
    material_ids: np.ndarray
    materials: list = field(default_factory=list)
    material_names: list = field(default_factory=list)
    uvs: np.ndarray | None = None
    textures: list = field(default_factory=list)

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
        textures = list(self.textures) if self.textures else [None] * len(self.materials)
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

    @property
    def triangle_count(self):
        return int(self.triangles.shape[0])

    @property
    def has_textures(self):
        """True if some material has a texture (and the scene texture coordinates)."""
        return self.uvs is not None and any(t is not None for t in self.textures)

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
    finder = _TextureFinder(path)
    if finder.gltf is not None:
        finder.gltf.bind(loaded)
    return _convert(loaded, path, finder)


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


def _local_geometry(mesh, label, finder):
    """Model-space data of one trimesh.Trimesh: corners (F,3,3), corner normals (F,3,3) or
    None, corner texture coordinates (F,3,2) or None, local material ids (F,) and entries;
    None when it has no triangles."""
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


def _convert(obj, label, finder=None):
    finder = finder if finder is not None else _TextureFinder(None)
    locals_ = {}
    tris, nrms, uvs, ids = [], [], [], []
    materials, names, textures, index = [], [], [], {}
    name_counts = {}
    untextured = set()   # textured materials used by faces without texture coordinates

    def global_id(name, mat, texture):
        if mat is None:
            name, mat = DEFAULT_MATERIAL_NAME, DEFAULT_MATERIAL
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
                locals_[key] = _local_geometry(mesh, geom_label, finder)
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
    textured = any(t is not None for t in textures)
    return MeshScene(triangles=np.concatenate(tris), normals=np.concatenate(nrms),
                     material_ids=np.concatenate(ids), materials=materials,
                     material_names=names, uvs=np.concatenate(uvs) if textured else None,
                     textures=textures)


# ---------------------------------------------------------------------------------------------
# textures: the image files of the materials trimesh loaded (see the module docstring)

#: MTL map options and their most arguments (numeric ones: as many numbers as follow)
_MAP_OPTIONS = {"-blendu": 1, "-blendv": 1, "-boost": 1, "-mm": 2, "-o": 3, "-s": 3, "-t": 3,
                "-texres": 1, "-clamp": 1, "-bm": 1, "-imfchan": 1, "-type": 1, "-cc": 1}
_NUMERIC_OPTIONS = ("-boost", "-mm", "-o", "-s", "-t", "-texres", "-bm")
_IMAGE_SUFFIXES = {"image/png": ".png", "image/jpeg": ".jpg", "image/webp": ".webp"}
_GL_REPEAT = 10497


def _is_number(text):
    try:
        float(text)
    except ValueError:
        return False
    return True


def _map_file_name(rest):
    """(file name, options given) of an MTL map statement's arguments (after `map_Kd`)."""
    tokens = list(re.finditer(r"\S+", rest))
    i, options = 0, []
    while i < len(tokens) - 1 and tokens[i].group().lower() in _MAP_OPTIONS:
        opt = tokens[i].group().lower()
        i += 1
        for _ in range(_MAP_OPTIONS[opt]):   # keep at least one token for the file name
            if i >= len(tokens) - 1 or (opt in _NUMERIC_OPTIONS
                                        and not _is_number(tokens[i].group())):
                break
            i += 1
        options.append(opt)
    if i >= len(tokens):
        return "", options
    return rest[tokens[i].start():].strip(), options


def _obj_textures(path):
    """{newmtl name: (map_Kd file name, options, folders to look in)} from an OBJ's material
    library: the first `mtllib` (as trimesh reads it), relative to the OBJ."""
    obj_dir = os.path.dirname(os.path.abspath(path))
    mtl = None
    with open(path, "rb") as f:
        for raw in f:
            at = raw.find(b"mtllib")
            if at >= 0:
                mtl = raw[at + 6:].decode("utf-8", "replace").strip()
                break
    if not mtl:
        return {}
    mtl_path = os.path.join(obj_dir, mtl.replace("\\", "/"))
    if not os.path.isfile(mtl_path):
        return {}
    with open(mtl_path, "rb") as f:
        text = f.read().decode("utf-8", "replace")
    dirs = (os.path.dirname(os.path.abspath(mtl_path)), obj_dir)
    out, name = {}, None
    for line in text.splitlines():
        split = line.strip().split()
        if len(split) <= 1:
            continue
        key = split[0].lower()
        if key == "newmtl":
            name = " ".join(split[1:])
        elif key == "map_kd" and name is not None:
            fname, options = _map_file_name(line.strip()[len(split[0]):])
            out[name] = (fname, options, dirs)
    return out


def _find_file(fname, dirs):
    """The first existing file of `fname` (an MTL's name: backslashes as folder separators)
    in `dirs`, then its base name there; None if none exists."""
    fname = fname.replace("\\", "/")
    for candidate in [os.path.join(d, fname) for d in dirs] + \
            [os.path.join(d, os.path.basename(fname)) for d in dirs]:
        if os.path.isfile(candidate):
            return candidate
    return None


def _pbr_signature(mat):
    """What identifies a trimesh PBRMaterial among a glTF file's materials: its name and
    factors (trimesh keeps no index)."""
    def values(v):
        return None if v is None else tuple(np.asarray(v, np.float64).ravel().tolist())

    return (mat.name, values(mat.baseColorFactor), mat.metallicFactor, mat.roughnessFactor,
            values(mat.emissiveFactor), mat.alphaMode, mat.alphaCutoff, bool(mat.doubleSided))


class _GltfImages:
    """A glTF/GLB file's JSON, its materials' base-colour images and the bytes of those."""

    def __init__(self, path):
        self.path, self.dir = path, os.path.dirname(os.path.abspath(path))
        self.bin_at = self.bin_len = None
        with open(path, "rb") as f:
            head = f.read(12)
            if head[:4] == b"glTF":
                self.header = None
                while True:
                    chunk = f.read(8)
                    if len(chunk) < 8:
                        break
                    length, kind = struct.unpack("<II", chunk)
                    if kind == 0x4E4F534A and self.header is None:      # JSON
                        self.header = json.loads(f.read(length).decode("utf-8"))
                    else:
                        if kind == 0x004E4942 and self.bin_at is None:  # BIN
                            self.bin_at, self.bin_len = f.tell(), length
                        f.seek(length, os.SEEK_CUR)
                if self.header is None:
                    raise ValueError("GLB without a JSON chunk")
            else:
                self.header = json.loads((head + f.read()).decode("utf-8"))
        trimesh = _trimesh()
        self.materials = []   # (signature, image index or None, notes)
        for m in self.header.get("materials", []):
            flat = dict(m)
            flat.update(flat.pop("pbrMetallicRoughness", None) or {})
            kwargs = {k: (np.array(v, np.float64) if isinstance(v, (list, tuple)) else v)
                      for k, v in flat.items() if not isinstance(v, dict)}
            try:
                sig = _pbr_signature(trimesh.visual.material.PBRMaterial(**kwargs))
            except Exception:
                sig = None
            image, notes = self._base_image(flat.get("baseColorTexture"))
            self.materials.append((sig, flat.get("name"), image, notes))

    def _base_image(self, info):
        """(image index or None, [notes]) of a material's baseColorTexture."""
        if not isinstance(info, dict) or "index" not in info:
            return None, []
        notes = []
        try:
            texture = self.header["textures"][info["index"]]
            image = texture.get("source")
        except (KeyError, IndexError, TypeError):
            return None, ["its texture index is invalid"]
        if image is None:
            return None, ["its texture has no PNG/JPEG source (an extension's image format)"]
        if info.get("texCoord", 0) != 0:
            return None, [f"it uses TEXCOORD_{info['texCoord']} (trimesh loads TEXCOORD_0 only)"]
        if "KHR_texture_transform" in (info.get("extensions") or {}):
            notes.append("KHR_texture_transform is ignored")
        sampler = texture.get("sampler")
        if sampler is not None:
            try:
                smp = self.header["samplers"][sampler]
            except (KeyError, IndexError, TypeError):
                smp = {}
            if smp.get("wrapS", _GL_REPEAT) != _GL_REPEAT or \
                    smp.get("wrapT", _GL_REPEAT) != _GL_REPEAT:
                notes.append("its sampler does not repeat (sampled with repeat wrap)")
        return image, notes

    def bind(self, scene):
        """Map trimesh's material objects to the file's material indices, exactly: trimesh
        makes one geometry per triangle primitive, in the file's order (meshes, then their
        primitives), and shares one material object per glTF material. Checked against every
        primitive's vertex count; on any mismatch nothing is bound (image_for then matches
        by name and factors)."""
        self.bound = {}
        prims = [p for m in self.header.get("meshes", []) for p in m.get("primitives", [])
                 if p.get("mode", 4) in (4, 5)]
        geoms = list(getattr(scene, "geometry", {}).values())
        if len(prims) != len(geoms):
            return
        bound = {}
        try:
            accessors = self.header["accessors"]
            for p, g in zip(prims, geoms):
                if accessors[p["attributes"]["POSITION"]]["count"] != len(g.vertices):
                    return
                mat = getattr(getattr(g, "visual", None), "material", None)
                if mat is None or "material" not in p:
                    continue
                if bound.setdefault(id(mat), (mat, p["material"]))[1] != p["material"]:
                    return
        except (KeyError, IndexError, TypeError, AttributeError):
            return
        self.bound = bound

    def image_for(self, mat):
        """(image index or None, notes) of a trimesh PBRMaterial; ("ambiguous", []) where
        materials that trimesh's copy cannot tell apart have different images."""
        entry = getattr(self, "bound", {}).get(id(mat))
        if entry is not None and entry[0] is mat and entry[1] < len(self.materials):
            return self.materials[entry[1]][2], self.materials[entry[1]][3]
        sig = _pbr_signature(mat)
        found = [m for m in self.materials if m[0] == sig]
        if not found:   # factors changed by an extension: the name alone, where unique
            found = [m for m in self.materials if m[1] is not None and m[1] == mat.name]
            if len(found) != 1:
                return None, []
        if len({m[2] for m in found}) > 1:
            return "ambiguous", []
        return found[0][2], found[0][3]

    def _uri_bytes(self, uri):
        if uri.startswith("data:"):
            head, _, payload = uri.partition(",")
            if head.endswith(";base64"):
                return base64.b64decode(payload)
            return urllib.parse.unquote_to_bytes(payload)
        with open(os.path.join(self.dir, urllib.parse.unquote(uri)), "rb") as f:
            return f.read()

    def read(self, index):
        """The Texture of image `index` (OpenImageIO: from its file, or its bytes through a
        temporary file)."""
        img = self.header["images"][index]
        uri = img.get("uri")
        if uri is not None and not uri.startswith("data:"):
            return read_texture(os.path.join(self.dir, urllib.parse.unquote(uri)))
        if uri is not None:
            data = self._uri_bytes(uri)
        else:
            view = self.header["bufferViews"][img["bufferView"]]
            buffer = self.header["buffers"][view["buffer"]]
            start, length = view.get("byteOffset", 0), view["byteLength"]
            if "uri" in buffer:
                data = self._uri_bytes(buffer["uri"])[start:start + length]
            else:
                if self.bin_at is None or start + length > self.bin_len:
                    raise ValueError("buffer view outside the GLB binary chunk")
                with open(self.path, "rb") as f:
                    f.seek(self.bin_at + start)
                    data = f.read(length)
        suffix = _IMAGE_SUFFIXES.get(img.get("mimeType"))
        if suffix is None:
            suffix = ".png" if data[:4] == b"\x89PNG" else ".jpg"
        fd, tmp = tempfile.mkstemp(suffix=suffix, prefix="pyphongcl-texture-")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            texture = read_texture(tmp)
        finally:
            os.unlink(tmp)
        label = f"{self.path} (image {index}{', ' + img['name'] if img.get('name') else ''})"
        return Texture(texture.image, source=label)


def _pil_texture(image, label):
    """A Texture of an 8-bit PIL image that trimesh loaded (sRGB), or None."""
    if image is None or not hasattr(image, "convert"):
        return None
    try:
        rgb = np.asarray(image.convert("RGB"), np.uint8)
    except Exception:
        return None
    return Texture(srgb_to_linear(rgb / 255.0), source=label)


class _TextureFinder:
    """Each trimesh material's base-colour Texture, read once per image (module docstring)."""

    def __init__(self, path):
        self.path, self.obj, self.gltf, self.cache = path, {}, None, {}
        ext = os.path.splitext(path)[1].lower() if path else ""
        try:
            if ext == ".obj":
                self.obj = _obj_textures(path)
            elif ext in (".gltf", ".glb"):
                self.gltf = _GltfImages(path)
        except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
            warnings.warn(f"{path}: cannot look up its textures ({type(exc).__name__}: {exc});"
                          " materials are untextured", RuntimeWarning, stacklevel=3)

    def _cached(self, key, read, label):
        if key not in self.cache:
            try:
                self.cache[key] = read()
            except (OSError, ValueError, KeyError, IndexError, TypeError) as exc:
                warnings.warn(f"{label}: cannot read its texture ({exc}); the material is "
                              "untextured", RuntimeWarning, stacklevel=5)
                self.cache[key] = None
        return self.cache[key]

    def texture(self, mat, label):
        kinds = _trimesh().visual.material
        if isinstance(mat, kinds.PBRMaterial):
            pil = getattr(mat, "baseColorTexture", None)
            if self.gltf is not None:
                image, notes = self.gltf.image_for(mat)
                if image == "ambiguous":
                    if pil is None:
                        warnings.warn(f"{label}: several materials of the file look the same "
                                      "to trimesh but have different base-colour textures; "
                                      "the material is untextured", RuntimeWarning,
                                      stacklevel=4)
                elif image is not None:
                    for note in notes:
                        warnings.warn(f"{label}: base-colour texture: {note}", RuntimeWarning,
                                      stacklevel=4)
                    return self._cached(("gltf", image), lambda: self.gltf.read(image), label)
                elif notes:
                    warnings.warn(f"{label}: base-colour texture ignored: {notes[0]}",
                                  RuntimeWarning, stacklevel=4)
            return self._cached(("pil", id(pil)), lambda: _pil_texture(pil, label), label) \
                if pil is not None else None
        entry = self.obj.get(getattr(mat, "name", None))
        if entry is not None:
            fname, options, dirs = entry
            found = _find_file(fname, dirs) if fname else None
            if found is None:
                warnings.warn(f"{label}: map_Kd file {fname!r} not found (looked in "
                              f"{', '.join(dirs)}); the material is untextured",
                              RuntimeWarning, stacklevel=4)
                return None
            if options:
                warnings.warn(f"{label}: map_Kd options {' '.join(options)} are ignored",
                              RuntimeWarning, stacklevel=4)
            return self._cached(("file", os.path.abspath(found)),
                                lambda: read_texture(found), label)
        pil = getattr(mat, "image", None)
        return self._cached(("pil", id(pil)), lambda: _pil_texture(pil, label), label) \
            if pil is not None else None
