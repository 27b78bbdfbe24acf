"""Base-colour textures: `Texture` (a linear RGB image) and `read_texture` (an image file as
one), and the Texture of a PIL image that trimesh loaded.

Base-colour textures only: MTL `map_Kd` and glTF `baseColorTexture`, one per material
(`scene.textures[m]`, a Texture or None), sampled by the rasteriser (pyphongcl/passes/raster.py,
kernels/texture.h) with bilinear filtering and repeat wrap at the pixel's interpolated texture
coordinates, times the material's diffuse colour: the per-pixel diffuse of the G-buffer.
- Texture coordinates: trimesh's `mesh.visual.uv` (t upwards, 0 at the bottom row of the
  image; trimesh flips glTF's), per corner in `scene.uvs` (F, 3, 2); NaN for the faces of a
  geometry without coordinates, whose textured materials then give their constant diffuse
  (with a warning). Texel (i, j) (row j from the top) is centred at ((i + 0.5) / W,
  1 - (j + 0.5) / H), as in OpenGL and glTF.
- Colour: integer images (8- and 16-bit) are sRGB-decoded to linear (IEC 61966-2-1): glTF
  specifies sRGB base colour, and an MTL `map_Kd` is sRGB by convention; float images (EXR,
  HDR, float TIFF) are taken as linear. Grey images are replicated to RGB; alpha is ignored;
  negative or non-finite texels of float images become 0 (with a warning).
- Left out: texture transforms (KHR_texture_transform, `-s`/`-o`), texCoord sets other than
  the first (trimesh loads only TEXCOORD_0), non-repeat samplers (sampled with repeat, with a
  warning), mipmaps (minified textures alias).
"""

from __future__ import annotations

import errno
import os
import warnings

import numpy as np
from numpy.typing import ArrayLike

from ..color import srgb_to_linear


class Texture:
    """A base-colour texture: `image` (H, W, 3) float32 linear RGB (row 0 at the top of the
    image; finite, >= 0; an (H, W) grey image is replicated), read-only; `source`: where it
    came from (a path or a label, for reports)."""

    def __init__(self, image: ArrayLike, source: str | os.PathLike = "") -> None:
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
    def height(self) -> int:
        return int(self.image.shape[0])

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    def __repr__(self):
        return f"Texture({self.width}x{self.height}, {self.source!r})"


def read_texture(path: str | os.PathLike, srgb: bool | None = None) -> Texture:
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


def _pil_texture(image, label):
    """A Texture of an 8-bit PIL image that trimesh loaded (sRGB), or None."""
    if image is None or not hasattr(image, "convert"):
        return None
    try:
        rgb = np.asarray(image.convert("RGB"), np.uint8)
    except Exception:
        return None
    return Texture(srgb_to_linear(rgb / 255.0), source=label)
