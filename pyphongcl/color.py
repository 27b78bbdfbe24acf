"""Colour conversions: linear float images to 8-bit and to sRGB, and sRGB-encoded inputs to
linear."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import UNORM_SCALE, host_array


def to_rgb8(image: ArrayLike) -> NDArray[np.uint8]:
    """Clamp to [0, 1], then round(x * 255), as uint8. NaN maps to 0. Linear: no sRGB curve."""
    img = np.asarray(image, dtype=np.float64)
    img = np.where(np.isnan(img), 0.0, img)
    return np.rint(np.clip(img, 0.0, 1.0) * 255.0).astype(np.uint8)


def linear_to_srgb(image: ArrayLike) -> NDArray[np.float64]:
    """The sRGB transfer function (IEC 61966-2-1) on linear values clamped to [0, 1]."""
    x = np.clip(np.asarray(image, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def srgb_to_linear(x: ArrayLike) -> NDArray[np.float64]:
    """sRGB-encoded values -> linear, float64: the inverse sRGB transfer function of
    IEC 61966-2-1:1999 (section 5.2), exactly: c / 12.92 for c <= 0.04045, else
    ((c + 0.055) / 1.055) ** 2.4.

    uint8 and uint16 input is normalised first (value/255, value/65535); other integers and
    floats are taken as the encoded values. Floats outside [0, 1] follow the formula's
    segments (the linear one below 0.04045, negatives included; the power one above 1), NaN
    stays NaN. Arrays from other libraries (`__dlpack__`, `__array__`) are accepted.
    The inverse of `linear_to_srgb` on [0, 1].
    """
    arr = host_array("x", x)
    if arr.dtype == bool or not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
        raise TypeError(f"x: expected a real array, got dtype {arr.dtype}")
    scale = UNORM_SCALE.get(arr.dtype)
    c = arr.astype(np.float64) / scale if scale is not None else arr.astype(np.float64)
    with np.errstate(invalid="ignore"):  # the power branch is evaluated for c <= 0.04045 too
        return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
