"""G-buffers as EXR files: `write_gbuffer` (pyphongcl's single-part float32 layout) and
`read_gbuffer` (that layout, plain channel names, or Blender's multilayer passes: the pass
table in its docstring and in exr_layers)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .camera_metadata import _camera_from_metadata
from .exr_layers import (_SCALAR_PASSES, _VECTOR_PASSES, _expected_names, _layer_label, _layers,
                         _missing, _resolve, _summarise)
from .exr_reader import _ExrFile
from .oiio_files import _exr_spec, _oiio, _write_atomic

if TYPE_CHECKING:
    from ..gbuffer import GBuffer

BACKGROUND_DEPTH = 1e9
MAX_SHININESS_FROM_ROUGHNESS = 1e4
MATERIAL_MODES = ("auto", "index")
#: the fields read_gbuffer(channels=) maps to channel names
CHANNEL_FIELDS = ("position", "normal", "view", "diffuse", "ambient", "specular",
                  "ambient_light", "shininess", "roughness", "material_id", "material_index",
                  "depth")


def write_gbuffer(path: str | os.PathLike, gbuf: GBuffer) -> Path:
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


def _roughness_to_shininess(r):
    """Phong exponent from perceptual roughness r: alpha = r^2, n = 2 / alpha^2 - 2."""
    alpha2 = np.maximum(np.asarray(r, np.float64), 0.0) ** 4
    with np.errstate(divide="ignore"):
        n = 2.0 / alpha2 - 2.0
    return np.clip(n, 0.0, MAX_SHININESS_FROM_ROUGHNESS)


def read_gbuffer(path: str | os.PathLike, layer: str | None = None, *, material: str = "auto",
                 camera_position: ArrayLike | None = None,
                 channels: Mapping[str, str | Sequence[str]] | None = None) -> GBuffer:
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
    shininess or roughness, ambient_light) is loaded, and material_id comes from the file's
    index pass when it has one: a material_id channel (as write_gbuffer writes), else
    Blender's IndexMA / Material Index (rounded to integers), so the Material list gives each
    id the fields the file has no per-pixel pass for (a Blender diffuse colour pass becomes
    per-pixel `diffuse`, the specular colour and exponent come from Material[IndexMA]).
    A file without an index pass puts every foreground pixel on material 0; the GBuffer
    then records why in `single_material`, and shading it with several materials is a
    ValueError naming `material` (GBuffer.check_materials), not a silent material 0.
    "index": material_id from the index pass (material_id, else IndexMA / Material Index,
    rounded to integers; required), and no per-pixel material passes, so the Material list
    gives each id its ka, kd, ks, n.

    channels: optional dict G-buffer field -> channel name(s), for files whose passes have
    other names (e.g. a Mitsuba `aov` integrator's user-chosen names, `aovs="pp:position,
    nn:sh_normal,alb:albedo"` -> channels pp.X/Y/Z, nn.X/Y/Z, alb.R/G/B). Fields:
    CHANNEL_FIELDS (position, normal, view, diffuse, ambient, specular, ambient_light,
    shininess, roughness, material_id, material_index, depth). A value is either a prefix,
    'pp' matching the channels 'pp.X', 'pp.Y', 'pp.Z' (or R/G/B, any case) of a vector field,
    and 'pp.<any one component>' or the bare channel 'pp' of a one-channel field; or the full
    channel names themselves, a sequence of 3 (x, y, z / r, g, b order) or of 1. Names are
    matched case-insensitively against the full channel names of the file (a Blender
    multilayer name includes its layer: 'ViewLayer.Position'). A mapped field wins over the
    pass table; unmapped fields come from the table (in `layer`; with position and normal
    mapped and layer None, the one layer that has both passes, else the channels without a
    prefix). A mapped channel the file lacks is a ValueError naming the field, the name and
    the channels present.

    camera_position: the viewer position for the G-buffer. When None, the first of these is
    used: a view pass (V / View); the header attribute "pyphongcl:camera_position" (written by
    write_gbuffer); the header matrix worldToCamera (EXR standard attribute; the camera is its
    inverse applied to the origin); the header matrix worldToNDC (perspective; the camera centre
    is where projected x, y and w vanish). If none exists, ValueError asks for camera_position=.
    A given camera_position wins over a view pass.

    Errors: FileNotFoundError for a missing file; ValueError naming the file for a file that is
    not a readable EXR (text, PNG, truncated or corrupt), a missing or incomplete pass (with the
    channels present), an unknown or ambiguous layer, a mapped channel the file lacks, or
    values GBuffer rejects.
    """
    from ..gbuffer import GBuffer

    if material not in MATERIAL_MODES:
        raise ValueError(f"material: expected one of {MATERIAL_MODES}, got {material!r}")
    if layer is not None and not isinstance(layer, str):
        raise TypeError(f"layer: expected a layer name (str) or None, got "
                        f"{type(layer).__name__}")
    if channels is not None and not isinstance(channels, Mapping):
        raise TypeError(f"channels: expected a dict field -> channel name(s), got "
                        f"{type(channels).__name__}")
    exr = _ExrFile(path)
    try:
        return _read_gbuffer(exr, layer, material, camera_position, dict(channels or {}),
                             GBuffer)
    finally:
        exr.close()


def _read_gbuffer(exr, layer, material, camera_position, channels, GBuffer):
    path = exr.path
    mapped = _mapped_channels(exr, channels)
    layers = _layers(exr)
    complete = [name for name, passes in layers.items()
                if "position" in passes and "normal" in passes]
    if layer is None and "position" in mapped and "normal" in mapped:
        layer = complete[0] if len(complete) == 1 else ""
        layers.setdefault(layer, {})
    elif layer is None:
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
    elif layer not in layers and "position" in mapped and "normal" in mapped:
        layers[layer] = {}
    elif layer not in layers:
        # pass names match case-insensitively: so do layer names, where that is unambiguous
        folded = [n for n in layers if n.lower() == str(layer).lower()]
        if len(folded) != 1:
            known = ", ".join(_layer_label(n) for n in sorted(layers)) or "none"
            raise ValueError(f"{path}: no layer {layer!r}; layers with known passes: {known}")
        layer = folded[0]
    passes = layers[layer]

    names = {kind: mapped[kind] if kind in mapped else _resolve(exr, layer, passes, kind)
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
    single = None
    if source is not None:
        vals = np.where(background, -1.0, np.nan_to_num(source, nan=-1.0))
        if vals.max(initial=0) > np.iinfo(np.int32).max:
            raise ValueError(f"{path}: layer {_layer_label(layer)}: material index "
                             f"{vals.max()} does not fit in int32")
        material_id = np.rint(vals).astype(np.int32)
    else:   # material="auto" without an index pass
        material_id = np.where(background, -1, 0).astype(np.int32)
        single = (f"{path}: layer {_layer_label(layer)} has no material index pass "
                  f"({_expected_names('material_id')}, {_expected_names('index')}), so every "
                  "pixel is material 0")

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
        gbuf = GBuffer(position=position, normal=normal, camera_position=camera_position,
                       view=view, material_id=material_id, **extras)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"{path}: layer {_layer_label(layer)}: {exc}") from exc
    gbuf.single_material = single
    return gbuf


def _mapped_channels(exr, channels):
    """read_gbuffer's channels= as {kind: [full channel names]} (3 for vectors, 1 for
    scalars), each checked against the file."""
    out: dict[str, list[str]] = {}
    by_lower: dict[str, str] = {}
    for full in exr.channels:
        by_lower.setdefault(full.lower(), full)
    for field, value in channels.items():
        if field not in CHANNEL_FIELDS:
            raise ValueError(f"channels: unknown field {field!r}; expected some of "
                             f"{', '.join(CHANNEL_FIELDS)}")
        kind = "index" if field == "material_index" else field
        size = 3 if kind in _VECTOR_PASSES else 1
        where = f"{exr.path}: channels[{field!r}]"
        if isinstance(value, str):
            found = _channels_of_prefix(by_lower, value, size)
            if found is None:
                raise ValueError(f"{where}: no channel {value!r} "
                                 + (f"({value}.X/Y/Z or .R/G/B)" if size == 3 else
                                    f"(nor {value}.<one component>)")
                                 + f" in the file; channels present: "
                                 f"{_summarise(exr.channels)}")
        elif (isinstance(value, (list, tuple)) and len(value) == size
              and all(isinstance(v, str) for v in value)):
            missing = [v for v in value if v.lower() not in by_lower]
            if missing:
                raise ValueError(f"{where}: no channel {', '.join(map(repr, missing))} in "
                                 f"the file; channels present: {_summarise(exr.channels)}")
            found = [by_lower[v.lower()] for v in value]
        else:
            raise TypeError(f"{where}: expected a channel name prefix (str) or {size} full "
                            f"channel name{'s' if size > 1 else ''}, got {value!r}")
        out[kind] = found
    return out


def _channels_of_prefix(by_lower, prefix, size):
    """The full channel names of `prefix`: 'p.X', 'p.Y', 'p.Z' (or R/G/B) for size 3; the bare
    'p' or its one 'p.C' for size 1; None if the file has no such channels."""
    low = prefix.lower()
    if size == 3:
        for comps in ("xyz", "rgb"):
            names = [by_lower.get(f"{low}.{c}") for c in comps]
            if all(names):
                return names
        return None
    if low in by_lower:
        return [by_lower[low]]
    sub = [full for key, full in by_lower.items()
           if key.startswith(low + ".") and "." not in key[len(low) + 1:]]
    if len(sub) == 1:
        return sub
    if len(sub) > 1:
        raise ValueError(f"channels: {prefix!r} has several channels ({', '.join(sub)}); "
                         "name the one to read")
    return None
