"""Input checks shared by the public constructors: each names the argument it rejects.

Arrays from other libraries: wherever a NumPy array is accepted, so is any object with
`__dlpack__` (PyTorch and JAX CPU arrays, CuPy, ...: read with `np.from_dlpack`, which shares
the memory, no copy) or `__array__` (`np.asarray`). Memory on another device (a CUDA tensor)
is refused with a TypeError naming the argument: copy it to the host first.

Integer colours (`unorm=True`): uint8 and uint16 are unsigned-normalised fixed point, value/255
and value/65535, as image files store them; every other integer type (int8..int64, uint32,
uint64) is taken as the number it holds.
"""

from __future__ import annotations

import numbers

import numpy as np

#: full scale of the unsigned-normalised integer types (value / scale in [0, 1])
UNORM_SCALE = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}

# DLPack device types whose memory the host reads directly (dlpack.h: kDLCPU, kDLCUDAHost,
# kDLCUDAManaged, kDLROCMHost); np.from_dlpack accepts these
_DLPACK_HOST = {1: "CPU", 3: "CUDA host", 11: "ROCm host", 13: "CUDA managed"}
_DLPACK_NAMES = {2: "CUDA", 4: "OpenCL", 7: "Vulkan", 8: "Metal", 9: "VPI", 10: "ROCm",
                 12: "ext_dev", 14: "oneAPI", 15: "WebGPU", 16: "Hexagon", 17: "MAIA"}


def host_array(name, value):
    """`value` as a NumPy array without copying where possible: an ndarray as it is, a
    `__dlpack__` object by `np.from_dlpack` (memory shared), else `np.asarray` (which uses
    `__array__`, buffers, sequences). A TypeError naming `name` for memory not on the host."""
    if isinstance(value, np.ndarray):
        return value
    if hasattr(value, "__dlpack__") and not isinstance(value, type):
        device = None
        if hasattr(value, "__dlpack_device__"):
            try:
                device = tuple(value.__dlpack_device__())
            except Exception as err:  # e.g. a tensor on PyTorch's "meta" device
                raise TypeError(f"{name}: cannot tell where the {type(value).__name__} "
                                f"lives ({err}); pass a host (CPU) array") from err
        if device is not None and int(device[0]) not in _DLPACK_HOST:
            kind = _DLPACK_NAMES.get(int(device[0]), f"type {int(device[0])}")
            raise TypeError(f"{name}: the {type(value).__name__} is in {kind} device memory "
                            f"(DLPack device {device}); copy it to host memory first (e.g. "
                            "tensor.cpu(), jax.device_get(x), cupy.asnumpy(x))")
        try:
            return np.from_dlpack(value)
        except Exception as err:
            if not hasattr(value, "__array__"):
                raise TypeError(f"{name}: could not read the {type(value).__name__} through "
                                f"DLPack: {err}") from err
            # e.g. a dtype DLPack export does not cover for NumPy: try __array__
    try:
        return np.asarray(value)
    except Exception as err:
        raise TypeError(f"{name}: could not read the {type(value).__name__} as an array: "
                        f"{err}") from err


def _check_numeric(name, arr):
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise TypeError(f"{name}: expected a numeric array, got dtype {arr.dtype}")
    if np.issubdtype(arr.dtype, np.complexfloating):
        raise TypeError(f"{name}: complex values are not supported")


def unorm_to_float(arr):
    """uint8 / uint16 -> float64 value/255, value/65535; other arrays unchanged."""
    scale = UNORM_SCALE.get(arr.dtype)
    return arr if scale is None else arr.astype(np.float64) / scale


def as_real_array(name, value, *, unorm=False):
    """`value` as a float32 or float64 array: float32 and float64 are kept as they are (no
    copy; the caller's memory), everything else becomes float64 (uint8/uint16 normalised
    with unorm=True). A TypeError naming `name` for bool, complex and non-numeric input."""
    if value is None:
        raise TypeError(f"{name}: expected an array, got None")
    arr = host_array(name, value)
    _check_numeric(name, arr)
    if arr.dtype in (np.float32, np.float64):
        return arr
    if arr.dtype == bool:
        raise TypeError(f"{name}: expected a real array, got dtype bool")
    if unorm and arr.dtype in UNORM_SCALE:
        return unorm_to_float(arr)
    return arr.astype(np.float64)


def as_float_array(name, value, *, shape_tail=None, ndim=None, unorm=False, allow_uint8=False):
    """`value` as a float64 NumPy array, or a TypeError/ValueError naming `name`.

    shape_tail: required trailing dimensions (e.g. (3,)); ndim: required number of dimensions.
    unorm: uint8 and uint16 input mean value/255 and value/65535 (integer colour); other
    integer types are numbers. allow_uint8 is the former name of unorm (same meaning).
    """
    if value is None:
        raise TypeError(f"{name}: expected an array, got None")
    arr = host_array(name, value)
    _check_numeric(name, arr)
    if (unorm or allow_uint8) and arr.dtype in UNORM_SCALE:
        arr = unorm_to_float(arr)
    else:
        arr = arr.astype(np.float64, copy=False)
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name}: expected {ndim} dimensions, got shape {arr.shape}")
    if shape_tail is not None and tuple(arr.shape[arr.ndim - len(shape_tail):]) != tuple(shape_tail):
        want = "(..., " + ", ".join(map(str, shape_tail)) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    return arr


def require_finite(name, arr, mask=None):
    """Raise ValueError if `arr` (where `mask` is True, if given) holds NaN or Inf."""
    bad = ~np.isfinite(arr)
    if mask is not None:
        bad &= mask.reshape(mask.shape + (1,) * (bad.ndim - mask.ndim))
    count = int(np.count_nonzero(bad))
    if count:
        where = np.argwhere(bad)[0]
        raise ValueError(f"{name}: {count} non-finite value(s) (NaN or Inf), first at index "
                         f"{tuple(int(i) for i in where)}")


def require_nonnegative(name, arr, mask=None):
    bad = arr < 0
    if mask is not None:
        bad &= mask.reshape(mask.shape + (1,) * (bad.ndim - mask.ndim))
    count = int(np.count_nonzero(bad))
    if count:
        raise ValueError(f"{name}: {count} negative value(s); must be >= 0")


def rgb(name, value, unorm=True):
    """A colour or intensity triple as a float64 (3,) array, finite and non-negative (uint8
    and uint16 normalised unless unorm=False)."""
    arr = as_float_array(name, value, unorm=unorm)
    if arr.shape == ():
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ValueError(f"{name}: expected an (r, g, b) triple, got shape {arr.shape}")
    require_finite(name, arr)
    require_nonnegative(name, arr)
    return arr


def plain(value):
    """A value for an error message: numbers as plain Python numbers (40.0, not
    np.float64(40.0)), arrays as lists, strings quoted, anything else by repr."""
    if isinstance(value, (bool, np.bool_)):
        return repr(bool(value))
    if isinstance(value, numbers.Integral):
        return repr(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if isinstance(value, np.ndarray):
        return repr(value.tolist())
    if isinstance(value, str):
        return repr(str(value))
    return repr(value)


def count(name, value, least):
    """int(value) if it is an integer >= least (not a bool), else a ValueError naming `name`."""
    if isinstance(value, (bool, np.bool_)) or int(value) != value or value < least:
        raise ValueError(f"{name}: expected an integer >= {least}, got {plain(value)}")
    return int(value)
