"""GBuffer: the per-pixel inputs of deferred shading, validated once, here.

Arrays are (H, W, ...) row-major, row 0 at the top:

    position       (H, W, 3) real (any integer or float type, see below), world coordinates
    normal         (H, W, 3) float, any length (normalised by the kernel); 0 = unlit
    camera_position (3,)  -- or --  view (H, W, 3): directions toward the viewer (any length)
    material_id    (H, W) int, -1 = background; omitted = material 0 everywhere
    ambient, diffuse, specular   optional (H, W, 3) per-pixel ka, kd, ks
    shininess      optional (H, W) per-pixel exponent n >= 0
    ambient_light  optional (H, W, 3) per-pixel ambient intensity, replacing the uniform Ia

Number types. Reals (position, normal, view, shininess) may be any integer or float type;
float32 and float64 arrays are kept as they are, others become float64. The colour images
(ambient, diffuse, specular, ambient_light) follow one rule:
    uint8, uint16   fixed point: value/255, value/65535 (as 8- and 16-bit image files hold
                    colour); with colour_encoding="srgb", ambient/diffuse/specular of these
                    types are sRGB-encoded and decoded (pp.srgb_to_linear)
    float32/64      linear values as given (colour_encoding does not apply: float colour data
                    is linear; decode sRGB floats with pp.srgb_to_linear first)
    other integers  (int8..int64, uint32, uint64) the numbers they hold
The same rule holds for uint8/uint16 colours and intensities elsewhere (Material, lights,
ambient_light and background of `shade`), where no sRGB decoding is done.
colour_encoding="srgb" with colour images given but none of them uint8/uint16 is a
ValueError (it would change nothing: surely a mistake).

Arrays from other libraries are accepted wherever a NumPy array is: objects with `__dlpack__`
(PyTorch and JAX CPU tensors: read with np.from_dlpack, sharing their memory) or `__array__`.
A tensor in GPU memory is a TypeError naming the argument: copy it to the host first.

Any of these may be a pyopencl Array instead of a NumPy array (same shape); such a G-buffer is
checked on its device when it is uploaded (`Shader.upload`), and never copied to the host.

No copies are made where the type and layout allow: the GBuffer holds your arrays (or views
of them), and `Shader.upload` reads them again for the planes it makes later (the float64
planes on first use). The checks run once, in the constructor; so do not modify the arrays
while the GBuffer or a DeviceGBuffer uploaded from it is in use (pass copies if you must).

Background pixels are not read for shading: their position/normal may hold anything, NaN
included. On the other pixels NaN or Inf raises ValueError, unless `nonfinite="background"`,
which turns such pixels into background and counts them in `nonfinite_count`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Union

import numpy as np
from numpy.typing import ArrayLike

from ._validate import (UNORM_SCALE, as_float_array, as_real_array, host_array, require_finite,
                        require_nonnegative)
from .color import srgb_to_linear

try:  # pyopencl is a hard dependency, but keep this module importable for the reference alone
    import pyopencl.array as cl_array
except ImportError:  # pragma: no cover
    cl_array = None  # type: ignore[assignment]

if TYPE_CHECKING:
    from .materials import Material

#: a per-pixel input: a NumPy array (or anything np.asarray / np.from_dlpack reads) or a
#: pyopencl Array
Array = Union[ArrayLike, Any]

_FLOAT_CHANNELS = ("position", "normal", "view", "ambient", "diffuse", "specular",
                   "ambient_light")
COLOUR_CHANNELS = ("ambient", "diffuse", "specular")
COLOUR_ENCODINGS = ("linear", "srgb")


def is_device_array(value: object) -> bool:
    return cl_array is not None and isinstance(value, cl_array.Array)


class GBuffer:
    """Per-pixel shading inputs (see the module docstring for the arrays and their meaning)."""

    #: why every pixel is material 0 where the source could not tell materials apart (set by
    #: read_gbuffer for a file without a material index pass), else None: check_materials
    #: then refuses a list of several materials
    single_material: str | None = None
    #: pixels turned into background by nonfinite="background" (None for device inputs
    #: until uploaded)
    nonfinite_count: int | None

    def __init__(self, position: Array, normal: Array, camera_position: ArrayLike | None = None,
                 view: Array | None = None, material_id: Array | None = None,
                 ambient: Array | None = None, diffuse: Array | None = None,
                 specular: Array | None = None, shininess: Array | None = None,
                 ambient_light: Array | None = None, nonfinite: str = "raise",
                 colour_encoding: str = "linear") -> None:
        if nonfinite not in ("raise", "background"):
            raise ValueError(f"nonfinite: expected 'raise' or 'background', got {nonfinite!r}")
        if colour_encoding not in COLOUR_ENCODINGS:
            raise ValueError(f"colour_encoding: expected 'linear' or 'srgb', got "
                             f"{colour_encoding!r}")
        self.nonfinite_policy = nonfinite
        self.colour_encoding = colour_encoding
        if (camera_position is None) == (view is None):
            raise ValueError("camera_position / view: give exactly one of them (the viewer "
                             "position, or per-pixel directions toward the viewer)")
        inputs: dict[str, Any] = dict(position=position, normal=normal, view=view, ambient=ambient,
                      diffuse=diffuse, specular=specular, ambient_light=ambient_light)
        self.on_device = any(is_device_array(v) for v in
                             list(inputs.values()) + [material_id, shininess])
        if colour_encoding == "srgb":
            given = [c for c in COLOUR_CHANNELS if inputs[c] is not None]
            for c in given:
                if not is_device_array(inputs[c]):
                    inputs[c] = host_array(c, inputs[c])   # no copy; read once
            if given and not any(inputs[c].dtype in UNORM_SCALE for c in given):
                raise ValueError(f"colour_encoding='srgb' decodes uint8/uint16 colour images, "
                                 f"but {', '.join(given)} hold(s) no such image (floats are "
                                 "linear: decode sRGB floats with pp.srgb_to_linear)")
        if self.on_device:
            self._init_device(inputs, camera_position, material_id, shininess)
            return

        self.position = self._float_image("position", position)
        self.height, self.width = self.position.shape[:2]
        self.normal = self._float_image("normal", normal)
        self.view = self._float_image("view", view) if view is not None else None
        if camera_position is not None:
            cam = as_float_array("camera_position", camera_position)
            if cam.shape != (3,):
                raise ValueError(f"camera_position: expected shape (3,), got {cam.shape}")
            require_finite("camera_position", cam)
            self.camera_position = cam
        else:
            self.camera_position = None

        self.material_id = self._ids(material_id)
        valid = self.material_id >= 0 if self.material_id is not None else None

        self.ambient, self.diffuse, self.specular = (
            self._colour_image(name, inputs[name]) for name in COLOUR_CHANNELS)
        self.ambient_light = self._colour_image("ambient_light", ambient_light)
        self.shininess = None
        if shininess is not None:
            n = as_real_array("shininess", shininess)
            if n.ndim != 2:
                raise ValueError(f"shininess: expected 2 dimensions, got shape {n.shape}")
            self._check_hw("shininess", n)
            self.shininess = n

        # non-finite values on pixels that are shaded
        checked = [(c, getattr(self, c)) for c in _FLOAT_CHANNELS + ("shininess",)
                   if getattr(self, c) is not None]
        bad = np.zeros((self.height, self.width), dtype=bool)
        for _, arr in checked:
            fin = np.isfinite(arr)
            if fin.all():   # the usual case, a fast reduce: no per-pixel mask to make
                continue
            bad |= ~(fin.all(axis=-1) if arr.ndim == 3 else fin)
        if valid is not None:
            bad &= valid
        self.nonfinite_count = int(np.count_nonzero(bad))
        if self.nonfinite_count:
            if nonfinite == "raise":
                for name, arr in checked:
                    require_finite(name, arr, mask=valid)
            ids = (self.material_id.copy() if self.material_id is not None
                   else np.zeros((self.height, self.width), np.int32))
            ids[bad] = -1
            self.material_id = ids
            valid = ids >= 0
        for name in COLOUR_CHANNELS + ("ambient_light", "shininess"):
            arr = getattr(self, name)
            if arr is not None:
                require_nonnegative(name, arr, mask=valid)

    # -- host-side helpers -------------------------------------------------------------------
    def _float_image(self, name, value):
        if value is None:
            raise TypeError(f"{name}: expected an (H, W, 3) array, got None")
        arr = host_array(name, value)
        if arr.dtype not in (np.float32, np.float64):
            # other real types (ints, float16) are converted; bool, complex, objects are not
            if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.integer)
                                         or np.issubdtype(arr.dtype, np.floating)):
                raise TypeError(f"{name}: expected a real array (any integer or float type: "
                                f"float32 and float64 are used as they are, others become "
                                f"float64), got dtype {arr.dtype}")
            arr = arr.astype(np.float64)
        if arr.ndim != 3 or arr.shape[2] != 3:
            raise ValueError(f"{name}: expected shape (H, W, 3), got {arr.shape}")
        if arr.shape[0] == 0 or arr.shape[1] == 0:
            raise ValueError(f"{name}: image is empty, shape {arr.shape}")
        if name != "position":
            self._check_hw(name, arr)
        return arr

    def _colour_image(self, name, value):
        if value is None:
            return None
        arr = host_array(name, value)
        srgb = (self.colour_encoding == "srgb" and name in COLOUR_CHANNELS
                and arr.dtype in UNORM_SCALE)
        arr = srgb_to_linear(arr) if srgb else as_real_array(name, arr, unorm=True)
        if arr.ndim != 3 or arr.shape[2] != 3:
            raise ValueError(f"{name}: expected shape (H, W, 3), got {arr.shape}")
        self._check_hw(name, arr)
        return arr

    def _check_hw(self, name, arr):
        if tuple(arr.shape[:2]) != (self.height, self.width):
            raise ValueError(f"{name}: image is {arr.shape[0]}x{arr.shape[1]} (HxW) but position "
                             f"is {self.height}x{self.width}")

    def _ids(self, material_id):
        if material_id is None:
            return None
        ids = host_array("material_id", material_id)
        if not (np.issubdtype(ids.dtype, np.integer)):
            raise TypeError(f"material_id: expected an integer array, got dtype {ids.dtype}")
        if ids.ndim != 2:
            raise ValueError(f"material_id: expected shape (H, W), got {ids.shape}")
        self._check_hw("material_id", ids)
        if ids.size and ids.min() < -1:
            raise ValueError(f"material_id: ids must be >= -1 (-1 = background), got "
                             f"{int(ids.min())}")
        if ids.size and ids.max() > np.iinfo(np.int32).max:
            raise ValueError("material_id: ids must fit in int32")
        return ids.astype(np.int32, copy=False)

    # -- device-resident inputs ---------------------------------------------------------------
    def _init_device(self, inputs, camera_position, material_id, shininess):
        """All array inputs must then be pyopencl Arrays on one context (checked at upload)."""
        pos = inputs["position"]
        if not is_device_array(pos):
            raise TypeError("position: with device-resident inputs, position must be a "
                            "pyopencl Array too")
        if pos.dtype not in (np.float32, np.float64) or pos.ndim != 3 or pos.shape[2] != 3:
            raise ValueError(f"position: expected a float32/float64 (H, W, 3) array, got "
                             f"{pos.dtype} {pos.shape}")
        self.height, self.width = pos.shape[:2]
        for name, value in list(inputs.items()) + [("material_id", material_id),
                                                   ("shininess", shininess)]:
            if value is None:
                setattr(self, name, None)
                continue
            if not is_device_array(value):
                raise TypeError(f"{name}: mix of NumPy and pyopencl arrays; give all "
                                "per-pixel inputs on the device, or none")
            want = (self.height, self.width) + (() if name in ("material_id", "shininess")
                                                else (3,))
            if tuple(value.shape) != want:
                raise ValueError(f"{name}: expected shape {want}, got {tuple(value.shape)}")
            if name == "material_id":
                if value.dtype != np.int32:
                    raise TypeError(f"material_id: device arrays must be int32, got "
                                    f"{value.dtype}")
            elif value.dtype not in (np.float32, np.float64):
                raise TypeError(f"{name}: device arrays must be float32 or float64, got "
                                f"{value.dtype}")
            if not value.flags.c_contiguous:
                raise ValueError(f"{name}: device arrays must be C-contiguous")
            setattr(self, name, value)
        if camera_position is not None:
            cam = as_float_array("camera_position", camera_position)
            if cam.shape != (3,):
                raise ValueError(f"camera_position: expected shape (3,), got {cam.shape}")
            require_finite("camera_position", cam)
        self.camera_position = None if camera_position is None else cam
        self.nonfinite_count = None  # known after upload

    # -- conveniences ---------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    def valid_mask(self) -> np.ndarray:
        """(H, W) bool: pixels that are shaded (not background). Host G-buffers only."""
        if self.material_id is None:
            return np.ones(self.shape, dtype=bool)
        ids = self.material_id.get() if is_device_array(self.material_id) else self.material_id
        return ids >= 0

    def check_materials(self, materials: Material | Sequence[Material] | None) -> None:
        """ValueError naming `material` when `materials` holds several materials but this
        G-buffer cannot tell them apart (`single_material` is set): every pixel would get
        material 0, silently. None, one Material or a one-element list pass."""
        if self.single_material is None or materials is None:
            return
        count = 1 if not isinstance(materials, (list, tuple)) else len(materials)
        if count > 1:
            raise ValueError(f"material: {self.single_material}, but {count} materials were "
                             "passed: give the file a material index pass (Blender: the "
                             "Material Index pass, IndexMA), map one with read_gbuffer("
                             "channels={'material_index': ...}), set gbuf.material_id, or "
                             "pass one material")

    def to_host(self) -> GBuffer:
        """A host copy of a device-resident GBuffer (used by the reference and tests)."""
        if not self.on_device:
            return self
        get = lambda a: None if a is None else a.get()  # noqa: E731
        return GBuffer(position=get(self.position), normal=get(self.normal),
                       camera_position=self.camera_position, view=get(self.view),
                       material_id=get(self.material_id), ambient=get(self.ambient),
                       diffuse=get(self.diffuse), specular=get(self.specular),
                       shininess=get(self.shininess), ambient_light=get(self.ambient_light))

    def __repr__(self) -> str:
        extras = [c for c in COLOUR_CHANNELS + ("shininess", "ambient_light", "material_id")
                  if getattr(self, c) is not None]
        where = "device" if self.on_device else "host"
        return f"GBuffer({self.height}x{self.width}, {where}, channels={extras})"
