"""Light sets: arrays of lights of one kind, validated once, stored in float64.

PointLights       position (K, 3) in world units, intensity (K, 3) linear RGB (1.0 = 255).
DirectionalLights direction (J, 3): the direction the light *travels* (from the light toward the
                  scene); normalised here, so any non-zero length is accepted. intensity (J, 3).

Intensities must be finite and >= 0; uint8 intensity arrays mean value / 255. A single light may
be given as a (3,) position/direction. An empty set (K = 0) is legal and adds nothing.
"""

from __future__ import annotations

import numpy as np

from ._validate import as_float_array, require_finite, require_nonnegative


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


class PointLights:
    """K point lights: `position` (K, 3) world coordinates, `intensity` (K, 3) linear RGB."""

    def __init__(self, position, intensity):
        self.position, self.intensity = _light_arrays("PointLights", "position", position,
                                                      intensity)

    def __len__(self):
        return self.position.shape[0]

    def __repr__(self):
        return f"PointLights({len(self)} lights)"


class DirectionalLights:
    """J directional lights: `direction` (J, 3) the light travels (normalised here), `intensity`."""

    def __init__(self, direction, intensity):
        d, self.intensity = _light_arrays("DirectionalLights", "direction", direction, intensity)
        length = np.linalg.norm(d, axis=1)
        if np.any(length == 0):
            raise ValueError(f"DirectionalLights.direction: light {int(np.argmin(length))} has "
                             "zero length; a direction is needed")
        self.direction = d / length[:, None]

    def __len__(self):
        return self.direction.shape[0]

    @property
    def to_light(self):
        """Unit vectors from the surface toward each light (the L of the model)."""
        return -self.direction

    def __repr__(self):
        return f"DirectionalLights({len(self)} lights)"


LIGHT_TYPES = (PointLights, DirectionalLights)


def collect_lights(lights):
    """`lights` (None, one light set or a list of them) as (point, directional) merged sets."""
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
            raise TypeError(f"lights[{i}]: expected PointLights or DirectionalLights, got "
                            f"{type(s).__name__}")
    points = [s for s in sets if isinstance(s, PointLights)]
    dirs = [s for s in sets if isinstance(s, DirectionalLights)]
    point_pos = np.concatenate([s.position for s in points]) if points else np.zeros((0, 3))
    point_int = np.concatenate([s.intensity for s in points]) if points else np.zeros((0, 3))
    dir_l = np.concatenate([s.to_light for s in dirs]) if dirs else np.zeros((0, 3))
    dir_int = np.concatenate([s.intensity for s in dirs]) if dirs else np.zeros((0, 3))
    return (point_pos, point_int), (dir_l, dir_int)
