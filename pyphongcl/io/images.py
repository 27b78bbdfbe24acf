"""Image files: `write_image` (EXR as linear float or half, PNG/JPEG/TIFF/BMP/TGA as 8 bits,
after the exposure and tone curve of pyphongcl.tonemap; optional alpha and extra EXR AOV
channels) and `read_image` (any of them back as float32)."""

from __future__ import annotations

import errno
import os
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ..color import linear_to_srgb, to_rgb8
from ..tonemap import check_exposure, check_tonemap, tone_map
from .oiio_files import _exr_spec, _oiio, _write_atomic

#: the 8-bit formats write_image writes (every other suffix but .exr is refused)
EIGHT_BIT_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".tga")
#: every suffix write_image writes, in words (its error text and the CLI's)
SUFFIXES_TEXT = (".exr (linear float or half) or " + ", ".join(EIGHT_BIT_SUFFIXES)
                 + " (8 bits)")


def check_suffix(path: str | os.PathLike) -> str:
    """ValueError naming `path` unless write_image writes its suffix (case-insensitive)."""
    ext = Path(path).suffix.lower()
    if ext != ".exr" and ext not in EIGHT_BIT_SUFFIXES:
        raise ValueError(f"path: {Path(path).name}: unsupported image extension {ext!r}; "
                         f"write_image writes {SUFFIXES_TEXT}")
    return ext


#: PNG: zlib level 5 with libpng's Sub and Up row filters only (libpng's 8 | 16 | 32 | 64 |
#: 128 are None, Sub, Up, Average, Paeth). libpng's default (level 6, every filter tried on
#: every row) took 36 ms of a 960x600 demo frame's 64 ms write; this takes 13-16 ms, and the
#: files of the docs' ten renders and plots came out 0.93-1.06x the size (Zen 5, OpenImageIO 3.2)
PNG_COMPRESSION_LEVEL = 5
PNG_FILTERS = 16 | 32


# component suffixes of the extra channels written by write_image(aovs=...), by channel count
_AOV_SUFFIXES = {1: ("V",), 2: ("X", "Y"), 3: ("R", "G", "B"), 4: ("R", "G", "B", "A")}


def write_image(path: str | os.PathLike, image: ArrayLike, *, encoding: str = "srgb",
                half: bool = False, aovs: Mapping[str, ArrayLike] | None = None,
                exposure: float = 0.0, tonemap: str = "clamp",
                alpha: ArrayLike | None = None) -> Path:
    """Write an (H, W, 3) linear image (also (H, W, 1) or (H, W, 4): R, G, B, A).

    The colour channels go through, in this order, in every format:
      exposure  stops: colour times 2**exposure (default 0: unchanged), a finite number in
                [-32, 32]
      tonemap   "clamp" (default): no curve; "reinhard": x / (1 + x) per channel (Reinhard et
                al. 2002); "aces": Narkowicz's ACES filmic fit (2016), clipped to [0, 1].
                Formulas and sources in pyphongcl.tonemap. "clamp" clips only where the
                format does: 8-bit files clip to [0, 1], EXR keeps every value (so by default
                an EXR holds the linear values as they are).
    Alpha (an RGBA image's A, or `alpha=`) is never exposed, tone mapped or sRGB-encoded: it is
    stored linearly (0.5 -> 128 in 8 bits).

    .exr: float32 (or half=True: float16). Half floats end at 65504: finite values beyond
    +-65504 are clamped to +-65504 with a RuntimeWarning saying how many; +-inf and NaN are
    written as they are (float32 too).
    .png (and other 8-bit formats): encoding "srgb" (default) applies the sRGB curve after
    clamping to [0, 1]; "linear" writes to_rgb8 of the colour unchanged (the file tagged
    linear: a PNG's gAMA 1.0; an sRGB PNG has sRGB and gAMA 1/2.2 chunks). NaN is written as 0,
    +inf as 255, -inf as 0. PNG files are compressed with zlib level 5 and the Sub and Up row
    filters (PNG_COMPRESSION_LEVEL, PNG_FILTERS): 2-3x faster than libpng's default, about
    its size.

    alpha: optional (H, W) (or (H, W, 1)) coverage for an (H, W, 3) image, bool or floats in
    [0, 1], e.g. gbuf.valid_mask(); written as a fourth channel A. The colour is taken as
    straight (not premultiplied, as Shader.shade returns it): 8-bit files store it straight
    (PNG's, TIFF's and TGA's convention), EXR files store colour times alpha (OpenEXR's
    premultiplied convention; 0 where alpha is 0). An RGBA image is written as given, no
    multiplication or division by its alpha in any format. JPEG has no alpha channel:
    alpha= or an RGBA image raises ValueError there.

    aovs (EXR only): optional dict name -> (H, W) or (H, W, C) array, C = 1..4, written as extra
    float32 channels next to the image's R, G, B (whatever `half` says), named by C:

        (H, W) or C = 1   name.V
        C = 2             name.X, name.Y
        C = 3             name.R, name.G, name.B
        C = 4             name.R, name.G, name.B, name.A

    e.g. aovs={"depth": d, "albedo": kd} adds depth.V, albedo.R, albedo.G, albedo.B. AOVs are
    written as given (no exposure, tone map or clamp). Giving aovs for an 8-bit format raises
    ValueError (it cannot hold them).
    A uint8 image holds 8-bit values already encoded (`shade(..., output="srgb8")`, or
    "linear8" with encoding="linear", which here only tags the file): written as they are, to
    8-bit formats only, with no exposure or tone map (a ValueError naming them, or the image
    for .exr); alpha= is stored as above.
    Errors name the argument (image, encoding, exposure, tonemap, alpha, aovs, path).
    The file is written to a temporary name and renamed, so it is never left truncated.
    """
    path = Path(path)
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] not in (1, 3, 4):
        raise ValueError(f"image: expected shape (H, W, 3), got {img.shape}")
    if encoding not in ("srgb", "linear"):
        raise ValueError(f"encoding: expected 'srgb' or 'linear', got {encoding!r}")
    ext = check_suffix(path)
    encoded = img.dtype == np.uint8   # 8-bit values as they are (e.g. shade(output="srgb8"))
    if encoded and ext == ".exr":
        raise ValueError(f"image: {path.name}: a uint8 image holds encoded 8-bit values; EXR "
                         "stores linear floats: write the float image (output='float')")
    if encoded and (check_exposure(exposure) != 0.0 or check_tonemap(tonemap) != "clamp"):
        raise ValueError(f"{'exposure' if exposure != 0.0 else 'tonemap'}: a uint8 image is "
                         "encoded already: expose and tone map the float image instead")
    colour = img[..., :3] if encoded else tone_map(img[..., :3], tonemap, exposure)
    if alpha is not None:
        a = _coverage(alpha, img.shape)
        if ext == ".exr":
            with np.errstate(invalid="ignore"):  # inf * 0 where alpha is 0: written as 0
                colour = np.where(a[..., None] > 0, colour * a[..., None], 0.0)
    elif img.shape[2] == 4:
        a = img[..., 3]
    else:
        a = None
    if a is not None and ext in (".jpg", ".jpeg"):
        what = "alpha" if alpha is not None else "image"
        raise ValueError(f"{what}: {path.name}: JPEG has no alpha channel; write .png, .tif "
                         f"or .exr, or drop the alpha")
    oiio = _oiio()
    if ext == ".exr":
        fmt = "half" if half else "float"
        planes: list[np.ndarray] = [colour] if a is None else [colour, a[..., None]]
        pixels = np.concatenate(planes, axis=-1).astype(np.float32)
        if half:
            pixels = _clamp_half(pixels, path)
    else:
        if aovs:
            raise ValueError(f"aovs: {path.name}: extra channels need an EXR file, not {ext}")
        fmt = "uint8"
        if not encoded:
            colour = to_rgb8(linear_to_srgb(colour) if encoding == "srgb" else colour)
        if a is not None and a.dtype != np.uint8:
            a = to_rgb8(a)
        planes = [colour] if a is None else [colour, a[..., None]]
        pixels = np.ascontiguousarray(np.concatenate(planes, axis=-1))
    nchannels = pixels.shape[2]
    spec = oiio.ImageSpec(img.shape[1], img.shape[0], nchannels, fmt)
    if fmt == "uint8" and encoding == "linear":
        spec.attribute("oiio:ColorSpace", "linear")   # PNG: gAMA 1.0, no sRGB chunk
    elif fmt == "uint8" and ext != ".png":
        spec.attribute("oiio:ColorSpace", "sRGB")
    # (a PNG is written with sRGB, gAMA and cHRM chunks unless told otherwise, the same
    # bytes as when told "sRGB": telling it loads OpenImageIO's colour configuration, 14 ms
    # of a process's first write; tests/test_io.py reads the chunks)
    if fmt == "uint8" and a is not None:
        # the values are straight already: OpenImageIO must not divide them by alpha
        spec.attribute("oiio:UnassociatedAlpha", 1)
    if ext == ".png":
        spec.attribute("png:compressionLevel", PNG_COMPRESSION_LEVEL)
        spec.attribute("png:filter", PNG_FILTERS)
    if ext == ".exr" and aovs:
        names = list(spec.channelnames)
        planes = [pixels[..., c] for c in range(nchannels)]
        formats = [fmt] * len(planes)
        for name, arr, suffix in _aov_channels(aovs, img.shape[:2]):
            full = f"{name}.{suffix}"
            if full in names:
                raise ValueError(f"aovs: channel {full!r} is written twice")
            names.append(full)
            planes.append(arr)
            formats.append("float")
        spec = _exr_spec(oiio, names, formats, img.shape[:2])
        pixels = np.ascontiguousarray(np.stack(planes, axis=-1), dtype=np.float32)
    _write_atomic(oiio, path, spec, np.ascontiguousarray(pixels))
    return path


HALF_MAX = 65504.0


def _clamp_half(pixels, path):
    """Finite values beyond +-65504 (float16's largest) clamped there, with a warning."""
    big = np.isfinite(pixels) & (np.abs(pixels) > HALF_MAX)
    n = int(np.count_nonzero(big))
    if n:
        warnings.warn(f"{path.name}: {n} value{'s' if n != 1 else ''} beyond the half-float "
                      f"range clamped to +-{HALF_MAX:g} (half=True)", RuntimeWarning,
                      stacklevel=3)
        pixels = np.where(big, np.sign(pixels) * np.float32(HALF_MAX), pixels)
    return pixels.astype(np.float32)


def _coverage(alpha, shape):
    """write_image's alpha= as an (H, W) float64 array in [0, 1]."""
    if shape[2] != 3:
        raise ValueError(f"alpha: needs an (H, W, 3) image, got one of shape {shape}"
                         + (" (it has its own alpha channel)" if shape[2] == 4 else ""))
    a = np.asarray(alpha)
    if a.dtype == object or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
        raise TypeError(f"alpha: expected a bool or float (H, W) array, got dtype {a.dtype}")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim != 2 or a.shape != tuple(shape[:2]):
        raise ValueError(f"alpha: expected shape {tuple(shape[:2])} (the image's H, W), got "
                         f"{np.shape(alpha)}")
    a = a.astype(np.float64)
    bad = ~((a >= 0) & (a <= 1))
    if bad.any():
        raise ValueError(f"alpha: expected values in [0, 1], got {int(np.count_nonzero(bad))} "
                         f"outside (or NaN), e.g. {float(a[bad][0])!r}")
    return a


def _aov_channels(aovs, hw):
    if not isinstance(aovs, dict):
        raise TypeError(f"aovs: expected a dict name -> array, got {type(aovs).__name__}")
    for name, value in aovs.items():
        if not isinstance(name, str) or not name or name.endswith(".") or name.startswith("."):
            raise ValueError(f"aovs: names must be non-empty strings without a leading or "
                             f"trailing '.', got {name!r}")
        arr = np.asarray(value)
        if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number)
                                       or arr.dtype == bool):
            raise TypeError(f"aovs[{name!r}]: expected a numeric array, got dtype {arr.dtype}")
        if arr.ndim == 2:
            arr = arr[..., None]
        if arr.ndim != 3 or arr.shape[2] not in _AOV_SUFFIXES:
            raise ValueError(f"aovs[{name!r}]: expected shape (H, W) or (H, W, C) with C in "
                             f"1..4, got {np.shape(value)}")
        if tuple(arr.shape[:2]) != tuple(hw):
            raise ValueError(f"aovs[{name!r}]: is {arr.shape[0]}x{arr.shape[1]} (HxW) but the "
                             f"image is {hw[0]}x{hw[1]}")
        for c, suffix in enumerate(_AOV_SUFFIXES[arr.shape[2]]):
            yield name, np.asarray(arr[..., c], dtype=np.float32), suffix



def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image as float32 (H, W, C); 8-bit files come back as value/255 (no decoding;
    with alpha, the stored colour as it is, not multiplied by alpha)."""
    oiio = _oiio()
    if not Path(path).exists():
        raise FileNotFoundError(errno.ENOENT, "no such image file", str(path))
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)  # else PNG/TIFF colour comes back times alpha
    inp = oiio.ImageInput.open(str(path), config)
    if inp is None:
        raise OSError(f"{path}: cannot open image: {oiio.geterror()}")
    try:
        pixels = inp.read_image("float")
        err = inp.geterror() if pixels is None else ""
    finally:
        inp.close()
    if pixels is None:
        raise OSError(f"{path}: cannot read pixels: {err}")
    return np.asarray(pixels, dtype=np.float32)
