"""Light sets: arrays of lights of one kind, validated once, stored in float64.

PointLights       position (K, 3) in world units, intensity (K, 3) linear RGB (1.0 = 255);
                  optionally a finite `range` and a distance `falloff` (below).
SpotLights        position (K, 3), direction (K, 3) the cone's axis (where the light travels;
                  normalised here), intensity (K, 3), inner/outer cone half-angles in degrees,
                  optionally a range and falloff as for point lights.
DirectionalLights direction (J, 3): the direction the light *travels* (from the light toward the
                  scene); normalised here, so any non-zero length is accepted. intensity (J, 3).

Intensities must be finite and >= 0; uint8 and uint16 intensity arrays mean value / 255 and
value / 65535. A single light may be given as a (3,) position/direction. An empty set (K = 0) is legal and adds nothing.

Shadows: every set takes shadow_maps=None (no shadows) or one pyphongcl.shadows.ShadowMap per
light (shader.shadow_maps makes them; set.with_shadow_maps(maps) attaches them to a copy). The
shading kernel gives such sets a loop of their own (kernels/shadow.h); split_shadowed separates
them, and collect_lights, which merges sets for the other loops, is given only the others.

Range and distance falloff (point and spot lights). d = |light - P|, r = range. Beyond the
range (d > r) a light contributes exactly 0; the attenuation att(d) multiplies both the diffuse
and the specular term of the model (I_k -> att(d) * I_k):

    "none"            att = 1 for d <= r (the classic model, cut off at the range)
    "linear"          att = clamp((r - d) / (r - s), 0, 1), s = falloff_start in [0, r)
                      (1 up to s, then linear to 0 at r; the "linear falloff" of e.g. Unity's
                      and Ogre's fixed-function-style lights)
    "inverse-square"  att = saturate(1 - (d/r)^4)^2 / max(d^2, d_min^2)
                      (Karis 2013, "Real Shading in Unreal Engine 4", SIGGRAPH course notes,
                      eq. 9; the window makes the 1/d^2 law reach 0 smoothly at r. The guard
                      d_min (Lagarde & de Rousiers 2014, "Moving Frostbite to PBR", sec. 3.1.2,
                      who use 1 cm) bounds the gain of a light next to a surface at 1/d_min^2;
                      here `min_distance`, default r / 100). With this falloff, intensity is
                      the intensity at distance 1 (before the window).

range=None (the default) is the classic unranged light: no falloff, never culled, shaded by the
same kernel as before ranges existed. A range needs falloff "none", "linear" or
"inverse-square". "linear" needs a range; "inverse-square" without one is the physical
1/d^2 law (a point light as a path tracer has it): the window is 1 everywhere (r = inf, the
light is in every tile's list) and min_distance defaults to PHYSICAL_MIN_DISTANCE (1e-4 scene
units: a light that close to a surface gains at most 1e8).

Spot cone (Lagarde & de Rousiers 2014, sec. 3.1.3, with a smoothstep instead of their square):
with cos_t = dot(-L, axis), t = saturate((cos_t - cos(outer)) / (cos(inner) - cos(outer))),
spot = t^2 (3 - 2 t) (smooth, C1 at both cone edges); inner == outer is a hard edge
(spot = 1 where cos_t > cos(outer), else 0). Angles are half-angles from the axis, in degrees,
0 <= inner <= outer < 90. A spot light without a range reaches to infinity and is never culled
(it is in every tile's list).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING, Union

import numpy as np
from numpy.typing import ArrayLike

from ._validate import as_float_array, require_finite, require_nonnegative

if TYPE_CHECKING:   # names for the annotations only; the shadows import stays lazy (_shadow_maps)
    from typing_extensions import Self

    from .shadows import ShadowMap

#: shadow_maps of a light set: None (no shadows), one ShadowMap (one light) or one per light
ShadowMaps = Union["ShadowMap", Sequence["ShadowMap"], None]

FALLOFFS = ("none", "linear", "inverse-square")
#: default inverse-square guard distance, as a fraction of the range
MIN_DISTANCE_FRACTION = 0.01
#: default guard distance of an inverse-square light without a range (physical 1/d^2), in
#: scene units
PHYSICAL_MIN_DISTANCE = 1e-4


def _light_arrays(kind, vec_name, vec, intensity):
    vec = as_float_array(f"{kind}.{vec_name}", vec)
    if vec.ndim == 1:
        vec = vec.reshape(1, -1) if vec.size else vec.reshape(0, 3)
    if vec.ndim != 2 or vec.shape[1] != 3:
        raise ValueError(f"{kind}.{vec_name}: expected shape (K, 3), got {vec.shape}")
    inten = as_float_array(f"{kind}.intensity", intensity, allow_uint8=True)
    if inten.ndim == 1:
        inten = inten.reshape(1, -1) if inten.size else inten.reshape(0, 3)
    if inten.ndim != 2 or inten.shape[1] != 3:
        raise ValueError(f"{kind}.intensity: expected shape (K, 3), got {inten.shape}")
    if inten.shape[0] != vec.shape[0]:
        raise ValueError(f"{kind}: {vec_name} has {vec.shape[0]} lights but intensity has "
                         f"{inten.shape[0]}")
    require_finite(f"{kind}.{vec_name}", vec)
    require_finite(f"{kind}.intensity", inten)
    require_nonnegative(f"{kind}.intensity", inten)
    return np.ascontiguousarray(vec), np.ascontiguousarray(inten)


def _unit(kind, d):
    """Rows of `d` (finite) scaled to unit length; a ValueError naming `kind` for a zero row.
    Scaled by the largest component first: |d|^2 would overflow above ~1e154 and underflow
    below ~1e-154 (a direction of any finite non-zero length is accepted)."""
    big = np.max(np.abs(d), axis=1, initial=0.0) if d.size else np.zeros(len(d))
    if np.any(big == 0):
        raise ValueError(f"{kind}.direction: light {int(np.argmin(big))} has zero length; a "
                         "direction is needed")
    d = d / big[:, None]
    return d / np.linalg.norm(d, axis=1)[:, None]


def _per_light(kind, name, value, count):
    """A scalar or (K,) array -> (K,) float64."""
    arr = as_float_array(f"{kind}.{name}", value)
    if arr.ndim == 0:
        arr = np.full(count, float(arr))
    if arr.shape != (count,):
        raise ValueError(f"{kind}.{name}: expected a scalar or shape ({count},), got "
                         f"{arr.shape}")
    return np.ascontiguousarray(arr)


def _range_falloff(kind, count, range, falloff, falloff_start, min_distance,
                   allow_infinite=False):
    """Validated (range or None, falloff, falloff_start or None, min_distance or None)."""
    if not isinstance(falloff, str) or falloff not in FALLOFFS:
        raise ValueError(f"{kind}.falloff: expected one of {FALLOFFS}, got {falloff!r}")
    if range is None and falloff == "inverse-square":   # physical 1/d^2 (module docstring)
        if falloff_start is not None:
            raise ValueError(f"{kind}.falloff_start: only used with falloff='linear', got "
                             f"falloff={falloff!r}")
        dmin = np.full(count, PHYSICAL_MIN_DISTANCE) if min_distance is None else \
            _per_light(kind, "min_distance", min_distance, count)
        bad = ~((dmin > 0) & np.isfinite(dmin))
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValueError(f"{kind}.min_distance: must be finite and > 0; light {i} has "
                             f"{float(dmin[i])!r}")
        return np.full(count, np.inf), falloff, None, dmin
    if range is None:
        if falloff != "none":
            raise ValueError(f"{kind}.falloff: {falloff!r} needs a range (range=None is the "
                             "unranged classic light; only 'inverse-square' may go without "
                             "one: physical 1/d^2)")
        if falloff_start is not None:
            raise ValueError(f"{kind}.falloff_start: needs falloff='linear' and a range")
        if min_distance is not None:
            raise ValueError(f"{kind}.min_distance: needs falloff='inverse-square' and a range")
        return None, falloff, None, None
    r = _per_light(kind, "range", range, count)
    if np.any(np.isnan(r)) or np.any(r <= 0) or (not allow_infinite and
                                                 not np.all(np.isfinite(r))):
        bad = int(np.argmax(~(r > 0) | ~np.isfinite(r)))
        raise ValueError(f"{kind}.range: must be finite and > 0; light {bad} has {float(r[bad])!r}")
    start = None
    if falloff == "linear":
        start = (np.zeros(count) if falloff_start is None
                 else _per_light(kind, "falloff_start", falloff_start, count))
        bad = ~((start >= 0) & (start < r))
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValueError(f"{kind}.falloff_start: must be in [0, range); light {i} has "
                             f"falloff_start {float(start[i])!r}, range {float(r[i])!r}")
    elif falloff_start is not None:
        raise ValueError(f"{kind}.falloff_start: only used with falloff='linear', got "
                         f"falloff={falloff!r}")
    dmin = None
    if falloff == "inverse-square":
        dmin = (MIN_DISTANCE_FRACTION * r if min_distance is None
                else _per_light(kind, "min_distance", min_distance, count))
        bad = ~((dmin > 0) & np.isfinite(dmin))
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValueError(f"{kind}.min_distance: must be finite and > 0; light {i} has "
                             f"{float(dmin[i])!r}")
    elif min_distance is not None:
        raise ValueError(f"{kind}.min_distance: only used with falloff='inverse-square'")
    return r, falloff, start, dmin


def _shadow_maps(kind, maps, count):
    """None, or `maps` as a tuple of one pyphongcl.shadows.ShadowMap per light."""
    if maps is None:
        return None
    from .shadows import check_maps

    return check_maps(kind, maps, count)


class _ShadowCasting:
    """What every light set shares: optional shadow maps, one per light (pyphongcl.shadows)."""

    shadow_maps: tuple[ShadowMap, ...] | None = None

    if TYPE_CHECKING:   # every light set defines it (with_shadow_maps needs it)
        def __len__(self) -> int: ...

    @property
    def shadowed(self) -> bool:
        """True if the set has shadow maps (its lights are shaded in the shadowed loop)."""
        return self.shadow_maps is not None

    def with_shadow_maps(self, maps: ShadowMaps) -> Self:
        """A copy of this set with `maps` (one ShadowMap per light; None: no shadows)."""
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        out.shadow_maps = _shadow_maps(type(self).__name__, maps, len(self))
        return out


class _PositionedLights(_ShadowCasting):
    """What point and spot lights share: K positions, an optional range."""

    position: np.ndarray
    range: np.ndarray | None

    @property
    def ranged(self) -> bool:
        return self.range is not None

    def __len__(self) -> int:
        return self.position.shape[0]


class PointLights(_PositionedLights):
    """K point lights: `position` (K, 3) world coordinates, `intensity` (K, 3) linear RGB.

    range: None (unranged, the classic model) or a scalar / (K,) array of finite ranges > 0;
    falloff: "none" | "linear" | "inverse-square" (module docstring); falloff_start: for
    "linear", a scalar / (K,) in [0, range) (default 0); min_distance: for "inverse-square",
    the d_min guard (default range / 100; without a range, the physical 1/d^2 law with
    d_min = PHYSICAL_MIN_DISTANCE); shadow_maps: None, or one ShadowMap per light
    (pyphongcl.shadows: six faces each, as shader.shadow_maps makes them)."""

    def __init__(self, position: ArrayLike, intensity: ArrayLike, range: ArrayLike | None = None,
                 falloff: str = "none", falloff_start: ArrayLike | None = None,
                 min_distance: ArrayLike | None = None,
                 shadow_maps: ShadowMaps = None) -> None:
        self.position, self.intensity = _light_arrays("PointLights", "position", position,
                                                      intensity)
        self.range, self.falloff, self.falloff_start, self.min_distance = _range_falloff(
            "PointLights", len(self.position), range, falloff, falloff_start, min_distance)
        self.shadow_maps = _shadow_maps("PointLights", shadow_maps, len(self.position))

    def __repr__(self) -> str:
        extra = f", range, falloff={self.falloff!r}" if self.ranged else ""
        return f"PointLights({len(self)} lights{extra})"


class SpotLights(_PositionedLights):
    """K spot lights: position (K, 3), direction (K, 3) of the cone axis (where the light
    travels; normalised here), intensity (K, 3), inner_angle / outer_angle cone half-angles in
    degrees (scalars or (K,), 0 <= inner <= outer < 90), and range / falloff / falloff_start /
    min_distance as for PointLights (range=None: unbounded, never culled); shadow_maps: None,
    or one ShadowMap per light (pyphongcl.shadows)."""

    def __init__(self, position: ArrayLike, direction: ArrayLike, intensity: ArrayLike,
                 inner_angle: ArrayLike, outer_angle: ArrayLike, range: ArrayLike | None = None,
                 falloff: str = "none", falloff_start: ArrayLike | None = None,
                 min_distance: ArrayLike | None = None,
                 shadow_maps: ShadowMaps = None) -> None:
        self.position, self.intensity = _light_arrays("SpotLights", "position", position,
                                                      intensity)
        k = len(self.position)
        d = as_float_array("SpotLights.direction", direction)
        if d.ndim == 1:
            d = d.reshape(1, -1) if d.size else d.reshape(0, 3)
        if d.shape != (k, 3):
            raise ValueError(f"SpotLights.direction: expected shape ({k}, 3), got {d.shape}")
        require_finite("SpotLights.direction", d)
        self.direction = _unit("SpotLights", d)
        self.inner_angle = _per_light("SpotLights", "inner_angle", inner_angle, k)
        self.outer_angle = _per_light("SpotLights", "outer_angle", outer_angle, k)
        bad = ~((self.inner_angle >= 0) & (self.inner_angle <= self.outer_angle)
                & (self.outer_angle < 90))
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValueError(f"SpotLights.inner_angle/outer_angle: need 0 <= inner <= outer < 90 "
                             f"degrees; light {i} has inner {float(self.inner_angle[i])!r}, outer "
                             f"{float(self.outer_angle[i])!r}")
        self.range, self.falloff, self.falloff_start, self.min_distance = _range_falloff(
            "SpotLights", k, range, falloff, falloff_start, min_distance)
        self.shadow_maps = _shadow_maps("SpotLights", shadow_maps, k)

    def __repr__(self) -> str:
        return f"SpotLights({len(self)} lights)"


class DirectionalLights(_ShadowCasting):
    """J directional lights: `direction` (J, 3) the light travels (normalised here), `intensity`;
    shadow_maps: None, or one ShadowMap per light (pyphongcl.shadows)."""

    def __init__(self, direction: ArrayLike, intensity: ArrayLike,
                 shadow_maps: ShadowMaps = None) -> None:
        d, self.intensity = _light_arrays("DirectionalLights", "direction", direction, intensity)
        self.direction = _unit("DirectionalLights", d)
        self.shadow_maps = _shadow_maps("DirectionalLights", shadow_maps, len(d))

    def __len__(self) -> int:
        return self.direction.shape[0]

    @property
    def to_light(self) -> np.ndarray:
        """Unit vectors from the surface toward each light (the L of the model)."""
        return -self.direction

    def __repr__(self) -> str:
        return f"DirectionalLights({len(self)} lights)"


LIGHT_TYPES = (PointLights, SpotLights, DirectionalLights)


@dataclasses.dataclass
class RangedLights:
    """Ranged point lights and all spot lights merged, one row per light, float64.

    range is +inf for spot lights without a range. Per-light falloff coefficients (the
    kernel's general form, kernels/phong.cl):
        lin   = clamp(lin_b - d * lin_a, 0, 1)        ("linear": a = 1/(r-s), b = r/(r-s);
                                                       else a = 0, b = 1)
        win   = saturate(1 - d^4 * inv_r4)^2          ("inverse-square": 1/r^4; else 0)
        q     = 1 / max(d^2, dmin^2) if invsq else 1
    cos_outer / spot_scale: spot = smoothstep of clamp((cos_t - cos_outer) * spot_scale);
    point lights have cos_outer = -2, spot_scale = 1 (spot = 1 for every direction).
    """

    position: np.ndarray
    intensity: np.ndarray
    range: np.ndarray
    kind: np.ndarray          # 0 none, 1 linear, 2 inverse-square
    falloff_start: np.ndarray
    min_distance: np.ndarray
    is_spot: np.ndarray
    direction: np.ndarray
    cos_inner: np.ndarray
    cos_outer: np.ndarray

    def __len__(self):
        return len(self.position)

    @property
    def spot_scale(self):
        """1 / (cos_inner - cos_outer); a hard edge (equal angles) gets 2^100."""
        diff = self.cos_inner - self.cos_outer
        return np.where(diff > 0, 1.0 / np.where(diff > 0, diff, 1.0), 2.0 ** 100)

    def select(self, keep):
        return RangedLights(*(getattr(self, f.name)[keep] for f in dataclasses.fields(self)))

    @staticmethod
    def empty():
        z = np.zeros((0, 3))
        e = np.zeros(0)
        return RangedLights(z, z, e, e.astype(np.int32), e, e, e.astype(bool), z, e, e)


def _ranged_rows(s):
    k = len(s)
    spot = isinstance(s, SpotLights)
    r = s.range if s.range is not None else np.full(k, np.inf)
    kind = np.full(k, FALLOFFS.index(s.falloff), np.int32)
    start = s.falloff_start if s.falloff_start is not None else np.zeros(k)
    dmin = s.min_distance if s.min_distance is not None else np.zeros(k)
    if spot:
        d = s.direction
        ci, co = np.cos(np.radians(s.inner_angle)), np.cos(np.radians(s.outer_angle))
    else:
        d = np.zeros((k, 3))
        ci, co = np.full(k, -1.0), np.full(k, -2.0)
    return RangedLights(s.position, s.intensity, r, kind, start, dmin, np.full(k, spot), d, ci,
                        co)


def light_sets(lights):
    """`lights` (None, one light set or a list of them) as a list of light sets, validated
    (TypeError naming the bad entry); nothing is packed (the reference uses this too)."""
    if lights is None:
        sets = []
    elif isinstance(lights, LIGHT_TYPES):
        sets = [lights]
    elif isinstance(lights, (list, tuple)):
        sets = list(lights)
    else:
        raise TypeError(f"lights: expected a light set or a list of them, got "
                        f"{type(lights).__name__}")
    for i, s in enumerate(sets):
        if not isinstance(s, LIGHT_TYPES):
            raise TypeError(f"lights[{i}]: expected PointLights, SpotLights or "
                            f"DirectionalLights, got {type(s).__name__}")
    return sets


def split_shadowed(lights):
    """(unshadowed, shadowed): the light sets of `lights` without and with shadow maps."""
    sets = light_sets(lights)
    return [s for s in sets if not s.shadowed], [s for s in sets if s.shadowed]


def collect_lights(lights, ranged=False):
    """`lights` (None, one light set or a list of them) as merged arrays.

    ranged=False: ((point_position, point_intensity), (dir_to_light, dir_intensity)) of the
    unranged point lights and the directional lights; raises ValueError if ranged point lights
    or spot lights are present (so no caller drops them silently). ranged=True: the same pair
    and a RangedLights (ranged point lights and spot lights, in the order given)."""
    sets = light_sets(lights)
    points = [s for s in sets if isinstance(s, PointLights) and not s.ranged]
    others = [s for s in sets if isinstance(s, SpotLights) or
              (isinstance(s, PointLights) and s.ranged)]
    dirs = [s for s in sets if isinstance(s, DirectionalLights)]
    if others and not ranged:
        raise ValueError("lights: ranged point lights / spot lights present; use "
                         "collect_lights(lights, ranged=True)")
    point_pos = np.concatenate([s.position for s in points]) if points else np.zeros((0, 3))
    point_int = np.concatenate([s.intensity for s in points]) if points else np.zeros((0, 3))
    dir_l = np.concatenate([s.to_light for s in dirs]) if dirs else np.zeros((0, 3))
    dir_int = np.concatenate([s.intensity for s in dirs]) if dirs else np.zeros((0, 3))
    if not ranged:
        return (point_pos, point_int), (dir_l, dir_int)
    if others:
        rows = [_ranged_rows(s) for s in others]
        merged = RangedLights(*(np.concatenate([getattr(r, f.name) for r in rows])
                                for f in dataclasses.fields(RangedLights)))
    else:
        merged = RangedLights.empty()
    return (point_pos, point_int), (dir_l, dir_int), merged
