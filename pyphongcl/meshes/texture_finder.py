"""Each trimesh material's base-colour Texture, read once per image.

Images are read with OpenImageIO (read_texture), not through trimesh (whose images need
Pillow, and Pillow reads 16-bit RGB PNGs as 8 bits and no EXR): OBJ: the file `map_Kd` names
(options such as `-s`, `-o`, `-clamp` are parsed and ignored, with a warning), relative to the
MTL's folder, else the OBJ's; glTF/GLB: the material's image, from its file, data URI or buffer
view (GLB binary chunk), found by reading the file's JSON. trimesh keeps no glTF material
index: its material objects are bound to the file's materials through the primitives (one
geometry per triangle primitive, in the file's order, checked against their vertex counts),
else matched by name and factors (materials that trimesh cannot tell apart but whose images
differ: untextured, with a warning). Only where that finds nothing (a trimesh object made
elsewhere) is an 8-bit PIL image that trimesh loaded itself used (Pillow installed).
"""

from __future__ import annotations

import os
import warnings

from .gltf_images import _GltfImages
from .obj_mtl import _find_file, _obj_textures
from .textures import _pil_texture, read_texture
from .trimesh_import import _trimesh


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
                    # ignored means untextured: not the image trimesh decoded for it (with
                    # Pillow installed), which would be sampled at the wrong coordinates
                    return None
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
