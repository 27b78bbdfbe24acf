"""Conversions of linear float images to 8-bit."""

from __future__ import annotations

import numpy as np


def to_rgb8(image):
    """Clamp to [0, 1], then round(x * 255), as uint8. NaN maps to 0. Linear: no sRGB curve."""
    img = np.asarray(image, dtype=np.float64)
    img = np.where(np.isnan(img), 0.0, img)
    return np.rint(np.clip(img, 0.0, 1.0) * 255.0).astype(np.uint8)


def linear_to_srgb(image):
    """The sRGB transfer function (IEC 61966-2-1) on linear values clamped to [0, 1]."""
    x = np.clip(np.asarray(image, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
