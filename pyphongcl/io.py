"""Image files through OpenImageIO: EXR (linear float or half) and PNG (8-bit)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .color import linear_to_srgb, to_rgb8


def _oiio():
    try:
        import OpenImageIO as oiio
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise ImportError("writing images needs OpenImageIO: pip install openimageio") from exc
    return oiio


def write_image(path, image, *, encoding="srgb", half=False):
    """Write an (H, W, 3) linear image.

    .exr: linear float32 (or half=True: float16), values as they are.
    .png (and other 8-bit formats): encoding "srgb" (default) applies the sRGB curve after
    clamping to [0, 1]; "linear" writes to_rgb8(image) unchanged.
    The file is written to a temporary name and renamed, so it is never left truncated.
    """
    path = Path(path)
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] not in (1, 3, 4):
        raise ValueError(f"image: expected shape (H, W, 3), got {img.shape}")
    if encoding not in ("srgb", "linear"):
        raise ValueError(f"encoding: expected 'srgb' or 'linear', got {encoding!r}")
    oiio = _oiio()
    ext = path.suffix.lower()
    if ext == ".exr":
        fmt = "half" if half else "float"
        pixels = np.ascontiguousarray(img, dtype=np.float32)
    elif ext in (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".tga"):
        fmt = "uint8"
        lin = linear_to_srgb(img) if encoding == "srgb" else np.asarray(img, np.float64)
        pixels = np.ascontiguousarray(to_rgb8(lin))
    else:
        raise ValueError(f"path: unsupported image extension {ext!r} (use .exr or .png)")
    spec = oiio.ImageSpec(img.shape[1], img.shape[0], img.shape[2], fmt)
    if fmt == "uint8" and encoding == "srgb":
        spec.attribute("oiio:ColorSpace", "sRGB")
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}{path.suffix}")
    out = oiio.ImageOutput.create(str(tmp))
    if out is None:
        raise OSError(f"{path}: cannot create image writer: {oiio.geterror()}")
    try:
        if not out.open(str(tmp), spec) or not out.write_image(pixels):
            raise OSError(f"{path}: write failed: {out.geterror()}")
    finally:
        out.close()
    os.replace(tmp, path)
    return path


def read_image(path):
    """Read an image as float32 (H, W, C); 8-bit files come back as value/255 (no decoding)."""
    oiio = _oiio()
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise OSError(f"{path}: cannot open image: {oiio.geterror()}")
    try:
        pixels = inp.read_image("float")
    finally:
        inp.close()
    if pixels is None:
        raise OSError(f"{path}: cannot read pixels")
    return np.asarray(pixels, dtype=np.float32)
