"""Image files through OpenImageIO: EXR (linear float or half) and PNG (8-bit), and G-buffers
read from (and written to) EXR files: `read_gbuffer`, `write_gbuffer`."""

from __future__ import annotations

import errno
import os
import warnings
from pathlib import Path

import numpy as np

from .color import linear_to_srgb, to_rgb8
from .tonemap import TONEMAPS, aces, reinhard, tone_map  # noqa: F401 (exported)


def _oiio():
    try:
        import OpenImageIO as oiio
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise ImportError("reading and writing images needs OpenImageIO: "
                          "pip install openimageio") from exc
    return oiio


_EIGHT_BIT = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".tga")
# component suffixes of the extra channels written by write_image(aovs=...), by channel count
_AOV_SUFFIXES = {1: ("V",), 2: ("X", "Y"), 3: ("R", "G", "B"), 4: ("R", "G", "B", "A")}


# ---------------------------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------------------------
def write_image(path, image, *, encoding="srgb", half=False, aovs=None, exposure=0.0,
                tonemap="clamp", alpha=None):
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
    clamping to [0, 1]; "linear" writes to_rgb8 of the colour unchanged. NaN is written as 0,
    +inf as 255, -inf as 0.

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
    Errors name the argument (image, encoding, exposure, tonemap, alpha, aovs, path).
    The file is written to a temporary name and renamed, so it is never left truncated.
    """
    path = Path(path)
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] not in (1, 3, 4):
        raise ValueError(f"image: expected shape (H, W, 3), got {img.shape}")
    if encoding not in ("srgb", "linear"):
        raise ValueError(f"encoding: expected 'srgb' or 'linear', got {encoding!r}")
    ext = path.suffix.lower()
    if ext != ".exr" and ext not in _EIGHT_BIT:
        raise ValueError(f"path: unsupported image extension {ext!r} (use .exr or .png)")
    colour = tone_map(img[..., :3], tonemap, exposure)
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
        planes = [colour] if a is None else [colour, a[..., None]]
        pixels = np.concatenate(planes, axis=-1).astype(np.float32)
        if half:
            pixels = _clamp_half(pixels, path)
    else:
        if aovs:
            raise ValueError(f"aovs: {path.name}: extra channels need an EXR file, not {ext}")
        fmt = "uint8"
        if encoding == "srgb":
            colour = linear_to_srgb(colour)
        planes = [to_rgb8(colour)] if a is None else [to_rgb8(colour), to_rgb8(a)[..., None]]
        pixels = np.ascontiguousarray(np.concatenate(planes, axis=-1))
    nchannels = pixels.shape[2]
    spec = oiio.ImageSpec(img.shape[1], img.shape[0], nchannels, fmt)
    if fmt == "uint8" and encoding == "srgb":
        spec.attribute("oiio:ColorSpace", "sRGB")
    if fmt == "uint8" and a is not None:
        # the values are straight already: OpenImageIO must not divide them by alpha
        spec.attribute("oiio:UnassociatedAlpha", 1)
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


def _exr_spec(oiio, names, formats, hw):
    spec = oiio.ImageSpec(hw[1], hw[0], len(names), "float")
    spec.channelnames = tuple(names)
    spec.channelformats = tuple(oiio.TypeDesc(f) for f in formats)
    spec.alpha_channel = -1
    if names[:4] == ["R", "G", "B", "A"]:
        spec.alpha_channel = 3
    return spec


def _write_atomic(oiio, path, spec, pixels):
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}{path.suffix}")
    out = oiio.ImageOutput.create(str(tmp))
    if out is None:
        raise OSError(f"{path}: cannot create image writer: {oiio.geterror()}")
    try:
        try:
            if not out.open(str(tmp), spec) or not out.write_image(pixels):
                raise OSError(f"{path}: write failed: {out.geterror()}")
        finally:
            out.close()
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise


def write_gbuffer(path, gbuf):
    """Write a GBuffer as a single-part float32 EXR that `read_gbuffer` reads back.

    Channels (only those the G-buffer has): P.X/Y/Z (position), N.X/Y/Z (normal), V.X/Y/Z
    (view), ambient.R/G/B, diffuse.R/G/B, specular.R/G/B, ambient_light.R/G/B, shininess and
    material_id (one channel each; -1 = background). camera_position goes into the header
    attribute "pyphongcl:camera_position" (3 floats). Values are stored as float32, so a float64
    G-buffer comes back rounded to float32. A device-resident G-buffer is copied to the host.
    """
    path = Path(path)
    if path.suffix.lower() != ".exr":
        raise ValueError(f"path: write_gbuffer writes EXR files, got {path.suffix!r}")
    if not hasattr(gbuf, "position") or not hasattr(gbuf, "to_host"):
        raise TypeError(f"gbuf: expected a GBuffer, got {type(gbuf).__name__}")
    g = gbuf.to_host()
    oiio = _oiio()
    names, planes = [], []

    def add(prefix, arr, suffixes):
        if arr is None:
            return
        arr = np.asarray(arr, dtype=np.float32)
        if arr.ndim == 2:
            names.append(prefix)
            planes.append(arr)
            return
        for c, s in enumerate(suffixes):
            names.append(f"{prefix}.{s}")
            planes.append(arr[..., c])

    add("P", g.position, "XYZ")
    add("N", g.normal, "XYZ")
    add("V", g.view, "XYZ")
    for name in ("ambient", "diffuse", "specular", "ambient_light"):
        add(name, getattr(g, name), "RGB")
    add("shininess", g.shininess, None)
    add("material_id", g.material_id, None)
    spec = _exr_spec(oiio, names, ["float"] * len(names), g.shape)
    if g.camera_position is not None:
        spec.attribute("pyphongcl:camera_position", oiio.TypeDesc("float[3]"),
                       tuple(float(v) for v in g.camera_position))
    pixels = np.ascontiguousarray(np.stack(planes, axis=-1), dtype=np.float32)
    _write_atomic(oiio, path, spec, pixels)
    return path


# ---------------------------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------------------------
def read_image(path):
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


# Pass names read_gbuffer accepts, in order of preference (the first complete one wins).
# Matching is case-insensitive. Vector passes take components X/Y/Z or R/G/B (any case).
_VECTOR_PASSES = {
    "position": ("P", "Position"),
    "normal": ("N", "Normal"),
    "view": ("V", "View"),
    "diffuse": ("diffuse", "albedo", "DiffCol", "Diffuse Color"),
    "ambient": ("ambient",),
    "specular": ("specular",),
    "ambient_light": ("ambient_light",),
}
# Scalar passes: "<pass>.<any one component>" (Depth.Z, IndexMA.X, shininess.V) or bare
# "<pass>" (a bare "Z" only without a layer prefix).
_SCALAR_PASSES = {
    "depth": ("Depth", "Z"),
    "material_id": ("material_id",),
    "index": ("IndexMA", "Material Index"),
    "shininess": ("shininess",),
    "roughness": ("roughness",),
}
_VECTOR_COMPONENT = {"x": 0, "y": 1, "z": 2, "r": 0, "g": 1, "b": 2}
_PASS_LABEL = {"position": "Position", "normal": "Normal", "view": "View",
               "diffuse": "diffuse colour", "ambient": "ambient", "specular": "specular",
               "ambient_light": "ambient_light", "depth": "Depth",
               "material_id": "material_id", "index": "material index",
               "shininess": "shininess", "roughness": "roughness"}
BACKGROUND_DEPTH = 1e9
MAX_SHININESS_FROM_ROUGHNESS = 1e4
MATERIAL_MODES = ("auto", "index")


def _alias_prefix(head, alias):
    """The layer prefix if `head` is `alias` or ends with '.' + alias (case-insensitive)."""
    h, a = head.lower(), alias.lower()
    if h == a:
        return ""
    if h.endswith("." + a):
        return head[:len(head) - len(a) - 1]
    return None


def _classify(name):
    """(layer, kind, alias, component key) for a channel name, or None if not a known pass."""
    head, dot, comp = name.rpartition(".")
    if dot:
        c = _VECTOR_COMPONENT.get(comp.lower())
        if c is not None:
            for kind, aliases in _VECTOR_PASSES.items():
                for alias in aliases:
                    layer = _alias_prefix(head, alias)
                    if layer is not None:
                        return layer, kind, alias, c
        for kind, aliases in _SCALAR_PASSES.items():
            for alias in aliases:
                layer = _alias_prefix(head, alias)
                if layer is not None and comp:
                    return layer, kind, alias, comp
    for kind, aliases in _SCALAR_PASSES.items():
        for alias in aliases:
            layer = _alias_prefix(name, alias)
            if layer is not None and not (alias == "Z" and layer):
                return layer, kind, alias, ""
    return None


def _one_line(text, default="unknown error"):
    """OpenImageIO's (often repeated, multi-line) error text on one line."""
    lines = []
    for line in str(text or "").splitlines():
        line = line.strip()
        if line and line not in lines:
            lines.append(line)
    return "; ".join(lines) or default


def _layer_label(layer):
    return repr(layer) if layer else "'' (no layer prefix)"


def _summarise(names, limit=40):
    names = list(names)
    shown = ", ".join(names[:limit])
    return shown + (f", ... ({len(names) - limit} more)" if len(names) > limit else "")


class _ExrFile:
    """The parts of an EXR file, its channels by full name, and pixels read on demand."""

    def __init__(self, path):
        self.path = path
        oiio = self.oiio = _oiio()
        p = Path(path)
        if not p.exists():
            raise FileNotFoundError(errno.ENOENT, "no such EXR file", str(path))
        if not p.is_file():
            raise ValueError(f"{path}: not a file")
        oiio.geterror()  # drop errors left by earlier calls
        inp = oiio.ImageInput.open(str(p))
        if inp is None:
            raise ValueError(f"{path}: not a readable EXR file: "
                             f"{_one_line(oiio.geterror(), 'unknown format')}")
        self.inp = inp
        try:
            if inp.format_name() != "openexr":
                raise ValueError(f"{path}: not an EXR file (OpenImageIO reads it as "
                                 f"{inp.format_name()!r})")
            self.specs = []
            while inp.seek_subimage(len(self.specs), 0):
                self.specs.append(inp.spec().copy())
            if not self.specs:
                raise ValueError(f"{path}: no image parts: {_one_line(inp.geterror())}")
        except BaseException:
            self.close()
            raise
        multipart = len(self.specs) > 1
        self.channels = {}  # full name -> (part, channel index)
        for part, spec in enumerate(self.specs):
            part_name = spec.getattribute("name") if multipart else None
            for c, ch in enumerate(spec.channelnames):
                full = ch
                if part_name and not ch.startswith(part_name + "."):
                    full = f"{part_name}.{ch}"
                self.channels.setdefault(full, (part, c))
        self._pixels = {}

    def close(self):
        if self.inp is not None:
            self.inp.close()
            self.inp = None

    def part_label(self, part):
        name = self.specs[part].getattribute("name")
        return f"part {part}" + (f" ({name})" if name else "")

    def plane(self, full):
        part, c = self.channels[full]
        if part not in self._pixels:
            spec = self.specs[part]
            if spec.deep:
                raise ValueError(f"{self.path}: {self.part_label(part)} holds deep data, "
                                 "which read_gbuffer does not read")
            self.oiio.geterror()
            px = self.inp.read_image(part, 0, 0, spec.nchannels, "float")
            if px is None:
                raise ValueError(f"{self.path}: cannot read the pixels of "
                                 f"{self.part_label(part)} (truncated or corrupt file?): "
                                 f"{_one_line(self.inp.geterror() or self.oiio.geterror())}")
            px = np.asarray(px, dtype=np.float32)
            if px.ndim == 2:
                px = px[..., None]
            self._pixels[part] = px
        return self._pixels[part][..., c]

    def window(self, full):
        s = self.specs[self.channels[full][0]]
        return (s.x, s.y, s.width, s.height)

    def attribute(self, name, parts):
        """A header attribute by case-insensitive name, looked up in `parts` first."""
        order = list(parts) + [p for p in range(len(self.specs)) if p not in parts]
        for part in order:
            for attr in self.specs[part].extra_attribs:
                if attr.name.lower() == name.lower():
                    return attr.value
        return None


def _layers(exr):
    """{layer: {kind: {alias: {component: full channel name}}}}."""
    layers = {}
    for full in exr.channels:
        hit = _classify(full)
        if hit is None:
            continue
        layer, kind, alias, comp = hit
        comps = layers.setdefault(layer, {}).setdefault(kind, {}).setdefault(alias, {})
        if comp in comps and kind in _VECTOR_PASSES:
            raise ValueError(f"{exr.path}: layer {_layer_label(layer)}: channels "
                             f"{comps[comp]!r} and {full!r} are the same component of the "
                             f"{_PASS_LABEL[kind]} pass")
        comps[comp] = full
    return layers


def _resolve(exr, layer, passes, kind):
    """The channel names of one pass of `layer` (3 for vectors, 1 for scalars), or None."""
    found = passes.get(kind)
    if not found:
        return None
    table = _VECTOR_PASSES if kind in _VECTOR_PASSES else _SCALAR_PASSES
    partial = []
    for alias in table[kind]:
        comps = found.get(alias)
        if not comps:
            continue
        if kind in _VECTOR_PASSES:
            if len(comps) == 3:
                return [comps[i] for i in range(3)]
        elif len(comps) == 1:
            return list(comps.values())
        else:
            raise ValueError(f"{exr.path}: layer {_layer_label(layer)}: the "
                             f"{_PASS_LABEL[kind]} pass has several channels "
                             f"({', '.join(sorted(comps.values()))}); expected one")
        partial.extend(comps.values())
    raise ValueError(f"{exr.path}: layer {_layer_label(layer)}: incomplete "
                     f"{_PASS_LABEL[kind]} pass: only {', '.join(sorted(partial))}; "
                     "expected 3 components (X, Y, Z or R, G, B)")


def _expected_names(kind):
    aliases = (_VECTOR_PASSES.get(kind) or _SCALAR_PASSES[kind])
    if kind in _VECTOR_PASSES:
        return " or ".join(f"{a}.X/Y/Z" if kind in ("position", "normal", "view")
                           else f"{a}.R/G/B" for a in aliases)
    return " or ".join(aliases)


def _missing(exr, layer, kind, why=""):
    return ValueError(
        f"{exr.path}: layer {_layer_label(layer)}: missing the {_PASS_LABEL[kind]} pass"
        f"{why} (channels {_expected_names(kind)}, optionally with a 'Layer.' prefix); "
        f"channels present: {_summarise(exr.channels)}")


def _matrix(value, name, path):
    m = np.asarray(value, dtype=np.float64).reshape(-1)
    if m.size != 16 or not np.all(np.isfinite(m)):
        raise ValueError(f"{path}: header attribute {name}: expected 16 finite numbers, got "
                         f"{value!r}")
    return m.reshape(4, 4)


def _camera_from_world_to_camera(value, path):
    """Viewer position from a world-to-camera matrix. The EXR (Imath) convention is row
    vectors, p_cam = p_world * M, translation in the last row; a matrix with the translation in
    its last column (column vectors, M * p) is recognised too (its last row is 0 0 0 1)."""
    m = _matrix(value, "worldToCamera", path)
    try:
        inv = np.linalg.inv(m)
    except np.linalg.LinAlgError:
        raise ValueError(f"{path}: header attribute worldToCamera is singular; pass "
                         "camera_position=") from None
    column_vectors = (np.allclose(m[3], (0, 0, 0, 1)) and not np.allclose(m[:, 3], (0, 0, 0, 1)))
    h = inv[:, 3] if column_vectors else inv[3]
    if abs(h[3]) < 1e-12:
        raise ValueError(f"{path}: header attribute worldToCamera puts the camera at infinity; "
                         "pass camera_position=")
    return h[:3] / h[3]


def _camera_from_world_to_ndc(value, path):
    """Viewer position from a perspective world-to-NDC matrix (Imath row vectors): the camera
    centre is the point whose projected x, y and w are all 0."""
    m = _matrix(value, "worldToNDC", path)
    cols = m[:, [0, 1, 3]]  # p_h * M: x, y, w
    a, b = cols[:3].T, -cols[3]
    if abs(np.linalg.det(a)) < 1e-12 * max(1.0, float(np.abs(a).max()) ** 3):
        raise ValueError(f"{path}: header attribute worldToNDC has no camera centre "
                         "(orthographic projection?); pass camera_position=")
    return np.linalg.solve(a, b)


def _roughness_to_shininess(r):
    """Phong exponent from perceptual roughness r: alpha = r^2, n = 2 / alpha^2 - 2."""
    alpha2 = np.maximum(np.asarray(r, np.float64), 0.0) ** 4
    with np.errstate(divide="ignore"):
        n = 2.0 / alpha2 - 2.0
    return np.clip(n, 0.0, MAX_SHININESS_FROM_ROUGHNESS)


def read_gbuffer(path, layer=None, *, material="auto", camera_position=None):
    """Read a GBuffer from an EXR file: plain channel names, or multilayer files as Blender
    writes them (channels 'ViewLayer.Position.X', ... in one part, or one part per layer or
    per pass).

    Channels are looked up by name, never by position (OpenEXR stores them sorted by name and
    OpenImageIO may reorder them again), case insensitively, each read as float32 whatever its
    stored type (half or float). A layer is the prefix before the pass name:
    'ViewLayer.Normal.X' is pass Normal, component X, layer 'ViewLayer'; 'N.X' is layer ''
    (no prefix). In a multi-part file a channel without its part's name in front is prefixed
    with it (part 'ViewLayer.Normal', channel 'X' -> 'ViewLayer.Normal.X'). Accepted pass names (the first one present wins, per layer):

        ==============  =========================================  ==========================
        G-buffer field  pass name(s)                               components
        ==============  =========================================  ==========================
        position *      P, Position                                X Y Z (or R G B)
        normal *        N, Normal                                  X Y Z (or R G B)
        view            V, View                                    X Y Z (or R G B)
        diffuse         diffuse, albedo, DiffCol, Diffuse Color    R G B (or X Y Z)
        ambient         ambient                                    R G B
        specular        specular                                   R G B
        ambient_light   ambient_light                              R G B
        shininess       shininess; else roughness (converted)      one channel
        material_id     material_id (pyphongcl's, -1 background)   one channel
        material index  IndexMA, Material Index (Blender's)        one channel
        depth           Depth, Z                                   one channel
        ==============  =========================================  ==========================

    (* required.) "One channel" means 'name.C' with any single component C (Blender writes
    Depth.Z and IndexMA.X; write_image(aovs=) writes name.V) or the bare 'name' (a bare 'Z'
    only without a layer prefix). Older Blender versions name the passes DiffCol and IndexMA
    (RE_PASSNAME_* in DNA_scene_types.h); current Blender sources (DNA_scene_enums.h) spell
    them Diffuse Color and Material Index; both are read.
    Position and Normal are world space. Other channels (Combined, Vector, Mist, ...) are
    ignored. roughness r becomes shininess n = 2 / r^4 - 2 (alpha = r^2 mapped to a Phong
    exponent), clipped to [0, 1e4].

    layer: None picks the one layer that has both Position and Normal (ValueError listing the
    layers if there are several, or naming what is missing if there is none); a string selects
    that layer ('' = channels without a prefix).

    Background pixels (material_id -1): Depth > 1e9 (Blender writes 1e10 there) or not finite;
    or Position and Normal both exactly (0, 0, 0) (Blender's background in those passes); or a
    negative material_id / material index value.

    material: "auto" (default): every per-pixel pass present (diffuse, ambient, specular,
    shininess or roughness, ambient_light) is loaded, and material_id comes from a material_id
    channel if the file has one (as write_gbuffer writes), else is 0 on every foreground pixel.
    So a Blender diffuse colour pass becomes per-pixel `diffuse` over material 0. Blender's
    IndexMA is not used in this mode (it needs a Material per index). "index": material_id from
    the index pass (material_id, else IndexMA / Material Index, rounded to integers; required),
    and no per-pixel material passes, so the Material list gives each id its ka, kd, ks, n.

    camera_position: the viewer position for the G-buffer. When None, the first of these is
    used: a view pass (V / View); the header attribute "pyphongcl:camera_position" (written by
    write_gbuffer); the header matrix worldToCamera (EXR standard attribute; the camera is its
    inverse applied to the origin); the header matrix worldToNDC (perspective; the camera centre
    is where projected x, y and w vanish). If none exists, ValueError asks for camera_position=.
    A given camera_position wins over a view pass.

    Errors: FileNotFoundError for a missing file; ValueError naming the file for a file that is
    not a readable EXR (text, PNG, truncated or corrupt), a missing or incomplete pass (with the
    channels present), an unknown or ambiguous layer, or values GBuffer rejects.
    """
    from .gbuffer import GBuffer

    if material not in MATERIAL_MODES:
        raise ValueError(f"material: expected one of {MATERIAL_MODES}, got {material!r}")
    if layer is not None and not isinstance(layer, str):
        raise TypeError(f"layer: expected a layer name (str) or None, got "
                        f"{type(layer).__name__}")
    exr = _ExrFile(path)
    try:
        return _read_gbuffer(exr, layer, material, camera_position, GBuffer)
    finally:
        exr.close()


def _read_gbuffer(exr, layer, material, camera_position, GBuffer):
    path = exr.path
    layers = _layers(exr)
    complete = [name for name, passes in layers.items()
                if "position" in passes and "normal" in passes]
    if layer is None:
        if len(complete) > 1:
            raise ValueError(f"{path}: several layers have Position and Normal passes: "
                             f"{', '.join(_layer_label(n) for n in sorted(complete))}; pick "
                             "one with layer=")
        if not complete:
            near = [n for n, p in layers.items() if "position" in p or "normal" in p]
            if len(near) == 1:
                kind = "normal" if "position" in layers[near[0]] else "position"
                raise _missing(exr, near[0], kind)
            raise ValueError(f"{path}: no layer has both a Position pass "
                             f"({_expected_names('position')}) and a Normal pass "
                             f"({_expected_names('normal')}), with or without a 'Layer.' "
                             f"prefix; channels present: {_summarise(exr.channels)}")
        layer = complete[0]
    elif layer not in layers:
        # pass names match case-insensitively: so do layer names, where that is unambiguous
        folded = [n for n in layers if n.lower() == str(layer).lower()]
        if len(folded) != 1:
            known = ", ".join(_layer_label(n) for n in sorted(layers)) or "none"
            raise ValueError(f"{path}: no layer {layer!r}; layers with known passes: {known}")
        layer = folded[0]
    passes = layers[layer]

    names = {kind: _resolve(exr, layer, passes, kind)
             for kind in list(_VECTOR_PASSES) + list(_SCALAR_PASSES)}
    for kind in ("position", "normal"):
        if names[kind] is None:
            raise _missing(exr, layer, kind)
    if material == "index" and names["material_id"] is None and names["index"] is None:
        raise _missing(exr, layer, "index", " needed by material='index'")

    used = [n for v in names.values() if v for n in v]
    windows = {exr.window(n) for n in used}
    if len(windows) > 1:
        raise ValueError(f"{path}: layer {_layer_label(layer)}: the parts hold different data "
                         f"windows {sorted(windows)}; cannot combine them")
    parts = sorted({exr.channels[n][0] for n in used})

    def vector(kind):
        return (None if names[kind] is None
                else np.stack([exr.plane(n) for n in names[kind]], axis=-1))

    def scalar(kind):
        return None if names[kind] is None else exr.plane(names[kind][0])

    position, normal = vector("position"), vector("normal")
    background = (np.all(position == 0, axis=-1) & np.all(normal == 0, axis=-1))
    depth = scalar("depth")
    if depth is not None:
        background |= ~np.isfinite(depth) | (depth > BACKGROUND_DEPTH)
    own_ids, index = scalar("material_id"), scalar("index")
    for ids in (own_ids, index):
        if ids is not None:
            background |= ~np.isfinite(ids) | (ids < 0)

    source = own_ids if own_ids is not None else index
    if material == "index" or (material == "auto" and own_ids is not None):
        vals = np.where(background, -1.0, np.nan_to_num(source, nan=-1.0))
        if vals.max(initial=0) > np.iinfo(np.int32).max:
            raise ValueError(f"{path}: layer {_layer_label(layer)}: material index "
                             f"{vals.max()} does not fit in int32")
        material_id = np.rint(vals).astype(np.int32)
    else:
        material_id = np.where(background, -1, 0).astype(np.int32)

    extras = {}
    if material == "auto":
        for kind in ("diffuse", "ambient", "specular", "ambient_light"):
            extras[kind] = vector(kind)
        shininess = scalar("shininess")
        if shininess is None and names["roughness"] is not None:
            shininess = _roughness_to_shininess(scalar("roughness"))
        extras["shininess"] = shininess

    view = None
    if camera_position is None:
        view = vector("view")
        if view is None:
            camera_position = _camera_from_metadata(exr, parts)
    try:
        return GBuffer(position=position, normal=normal, camera_position=camera_position,
                       view=view, material_id=material_id, **extras)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"{path}: layer {_layer_label(layer)}: {exc}") from exc


def _camera_from_metadata(exr, parts):
    path = exr.path
    value = exr.attribute("pyphongcl:camera_position", parts)
    if value is not None:
        cam = np.asarray(value, dtype=np.float64).reshape(-1)
        if cam.shape != (3,) or not np.all(np.isfinite(cam)):
            raise ValueError(f"{path}: header attribute pyphongcl:camera_position: expected 3 "
                             f"finite numbers, got {value!r}")
        return cam
    value = exr.attribute("worldToCamera", parts)
    if value is not None:
        return _camera_from_world_to_camera(value, path)
    value = exr.attribute("worldToNDC", parts)
    if value is not None:
        return _camera_from_world_to_ndc(value, path)
    raise ValueError(f"{path}: no viewer position: the file has no view pass (V.X/Y/Z) and no "
                     "camera in its header (pyphongcl:camera_position, worldToCamera, "
                     "worldToNDC); pass camera_position=(x, y, z)")
