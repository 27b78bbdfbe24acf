"""A glTF/GLB file's base-colour images: its JSON read (GLB chunks too), each material's
baseColorTexture (with what is ignored about it), trimesh's material objects bound to the file's
materials, and the image bytes (file, data URI or buffer view) read as a Texture."""

from __future__ import annotations

import base64
import json
import os
import struct
import tempfile
import urllib.parse
from typing import Any

import numpy as np

from .textures import Texture, read_texture
from .trimesh_import import _trimesh

_IMAGE_SUFFIXES = {"image/png": ".png", "image/jpeg": ".jpg", "image/webp": ".webp"}
_GL_REPEAT = 10497


def _pbr_signature(mat):
    """What identifies a trimesh PBRMaterial among a glTF file's materials: its name and
    factors (trimesh keeps no index)."""
    def values(v):
        return None if v is None else tuple(np.asarray(v, np.float64).ravel().tolist())

    return (mat.name, values(mat.baseColorFactor), mat.metallicFactor, mat.roughnessFactor,
            values(mat.emissiveFactor), mat.alphaMode, mat.alphaCutoff, bool(mat.doubleSided))


class _GltfImages:
    """A glTF/GLB file's JSON, its materials' base-colour images and the bytes of those."""

    #: the file's JSON (None until read; a file without one is not a glTF file)
    header: Any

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
        bound: dict = {}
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
