"""Input checks shared by the public constructors: each names the argument it rejects."""

from __future__ import annotations

import numpy as np


def as_float_array(name, value, *, shape_tail=None, ndim=None, allow_uint8=False):
    """`value` as a float64 NumPy array, or a TypeError/ValueError naming `name`.

    shape_tail: required trailing dimensions (e.g. (3,)); ndim: required number of dimensions.
    allow_uint8: uint8 input means value / 255 (8-bit colour); other integer types are numbers.
    """
    if value is None:
        raise TypeError(f"{name}: expected an array, got None")
    arr = np.asarray(value)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise TypeError(f"{name}: expected a numeric array, got dtype {arr.dtype}")
    if np.issubdtype(arr.dtype, np.complexfloating):
        raise TypeError(f"{name}: complex values are not supported")
    if arr.dtype == np.uint8 and allow_uint8:
        arr = arr.astype(np.float64) / 255.0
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


def rgb(name, value, allow_uint8=True):
    """A colour or intensity triple as a float64 (3,) array, finite and non-negative."""
    arr = as_float_array(name, value, allow_uint8=allow_uint8)
    if arr.shape == ():
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ValueError(f"{name}: expected an (r, g, b) triple, got shape {arr.shape}")
    require_finite(name, arr)
    require_nonnegative(name, arr)
    return arr
