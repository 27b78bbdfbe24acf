"""Exposure and tone mapping of linear colour, before an image is encoded and written.

    exposure   stops: linear colour times 2**exposure, first
    "clamp"    no curve (the default): values above 1 clip when an 8-bit file is encoded;
               float files (EXR) keep them, nothing clips there
    "reinhard" x / (1 + x) on each of R, G, B: the simple operator of Reinhard, Stark, Shirley
               and Ferwerda, "Photographic Tone Reproduction for Digital Images", SIGGRAPH 2002
               (eq. 3, L_d = L / (1 + L)), applied per channel rather than to luminance, so no
               channel exceeds 1 (bright colours desaturate towards white); their key-value
               scaling (eq. 2) is not applied: exposure is the scale
    "aces"     K. Narkowicz's fit of the ACES filmic curve (RRT + sRGB/Rec.709 ODT without the
               display gamma), "ACES Filmic Tone Mapping Curve", blog post, 6 January 2016,
               per channel and clipped to [0, 1]:
                   f(x) = x (2.51 x + 0.03) / (x (2.43 x + 0.59) + 0.14)
               The fit is pre-exposed (f(1) = 0.80); exposure=log2(0.6) ~ -0.737 gives the
               original ACES curve's scale.

Reinhard and ACES take negative values as 0 and +inf to their limit 1; NaN stays NaN (an
8-bit encoding writes it as 0, EXR keeps it). Only colour goes through here: callers keep
alpha out of it.
"""

from __future__ import annotations

import numbers

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import plain as _plain

TONEMAPS = ("clamp", "reinhard", "aces")
MAX_EXPOSURE = 32.0  # stops either way: 2**32 is a factor of 4e9, beyond any sensible use
ACES_COEFFICIENTS = (2.51, 0.03, 2.43, 0.59, 0.14)  # a, b, c, d, e of Narkowicz's fit


def check_exposure(exposure: float) -> float:
    """exposure as a float: a finite real number of stops in [-32, 32]; TypeError for
    anything that is not a real number (bools included), ValueError out of range."""
    if isinstance(exposure, (bool, np.bool_)) or not isinstance(exposure, numbers.Real):
        raise TypeError(f"exposure: expected a number of stops, got {_plain(exposure)} "
                        f"({type(exposure).__name__})")
    value = float(exposure)
    if not np.isfinite(value) or abs(value) > MAX_EXPOSURE:
        raise ValueError(f"exposure: expected a finite number of stops in "
                         f"[-{MAX_EXPOSURE:g}, {MAX_EXPOSURE:g}], got {_plain(exposure)}")
    return value


def check_tonemap(tonemap: str) -> str:
    """tonemap, checked to be one of TONEMAPS (ValueError naming it otherwise)."""
    if not isinstance(tonemap, str) or tonemap not in TONEMAPS:
        raise ValueError(f"tonemap: expected one of {', '.join(map(repr, TONEMAPS))}, got "
                         f"{_plain(tonemap)}")
    return str(tonemap)


def reinhard(x: ArrayLike) -> NDArray[np.float64]:
    """x / (1 + x) per value (Reinhard et al. 2002, eq. 3), float64; x < 0 -> 0, +inf -> 1,
    NaN stays NaN."""
    x = np.maximum(np.asarray(x, dtype=np.float64), 0.0)  # NaN propagates through maximum
    with np.errstate(invalid="ignore"):
        y = x / (1.0 + x)
    return np.where(np.isposinf(x), 1.0, y)


def aces(x: ArrayLike) -> NDArray[np.float64]:
    """Narkowicz's ACES fit, clip(x (a x + b) / (x (c x + d) + e), 0, 1) per value with
    (a, b, c, d, e) = (2.51, 0.03, 2.43, 0.59, 0.14), float64; x < 0 -> 0, +inf -> 1, NaN stays
    NaN."""
    a, b, c, d, e = ACES_COEFFICIENTS
    x = np.maximum(np.asarray(x, dtype=np.float64), 0.0)
    with np.errstate(invalid="ignore", over="ignore"):
        y = np.clip((x * (a * x + b)) / (x * (c * x + d) + e), 0.0, 1.0)
    return np.where(x > 1e150, 1.0, y)  # inf / inf, and x*x overflowing: the limit a/c > 1


def tone_map(colour: ArrayLike, tonemap: str = "clamp",
             exposure: float = 0.0) -> NDArray[np.float64]:
    """Linear colour (any shape) times 2**exposure, then the curve `tonemap` ("clamp": none,
    "reinhard", "aces"; see the module docstring). Returns float64. Give colour only, not
    alpha."""
    tonemap = check_tonemap(tonemap)
    scale = 2.0 ** check_exposure(exposure)
    x = np.asarray(colour, dtype=np.float64)
    if scale != 1.0:
        x = x * scale
    if tonemap == "reinhard":
        return reinhard(x)
    if tonemap == "aces":
        return aces(x)
    return x
