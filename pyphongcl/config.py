"""JSON scene settings for the command line: camera, lights, materials, ambient light, background.

One JSON object; every key is optional and unknown keys are errors (so a typo never passes
silently). Example, every key shown:

    {
      "camera": {"position": [0, 3.2, 4.5], "look_at": [0, 0.3, -2], "up": [0, 1, 0],
                 "fov_y": 45, "width": 960, "height": 600},
      "lights": [
        {"type": "point", "position": [1, 4, 0], "intensity": [0.8, 0.7, 0.6]},
        {"type": "point", "position": [[1, 4, 0], [-2, 3, 1]], "intensity": 0.5},
        {"type": "point", "position": [[0, 1, 0], [3, 1, -2]], "intensity": 0.3,
         "range": 4.0, "falloff": "linear", "falloff_start": 1.0},
        {"type": "spot", "position": [0, 5, 0], "direction": [0, -1, 0], "intensity": 2.0,
         "inner_angle": 20, "outer_angle": 30, "range": 10, "falloff": "inverse-square"},
        {"type": "directional", "direction": [0.3, -1, -0.2], "intensity": [0.2, 0.2, 0.25],
         "shadows": true},
        {"type": "random", "count": 64, "seed": 1, "spread": 6.0, "total_intensity": 2.2}
      ],
      "materials": [
        {"name": "floor", "ambient": [0.2, 0.2, 0.2], "diffuse": [0.5, 0.5, 0.5],
         "specular": [0.1, 0.1, 0.1], "shininess": 8}
      ],
      "ambient_light": [0.2, 0.2, 0.2],
      "background": [0.05, 0.06, 0.09]
    }

- camera: pp.Camera's arguments (fov_y in degrees); width/height default to the command's.
- lights: a list of light groups. "point", "spot" and "directional" take one vector or a
  list of vectors; point and spot groups take the optional range, falloff, falloff_start and
  min_distance of pp.PointLights / pp.SpotLights (a number or one per light), spot groups
  also direction, inner_angle and outer_angle (degrees, required); "intensity" is one number
  (grey), one RGB triple for all, or one triple per light.
  "random" scatters `count` coloured point lights as the built-in demo does
  (pyphongcl.scene.demo_lights; its dim directional light is left out). "shadows": true on a
  point, spot or directional group gives each of its lights a shadow map made from the scene
  (`pyphongcl render` only: a G-buffer file has no geometry to cast shadows;
  pyphongcl.frame.attach_shadows).
- materials: a list of overrides of the scene's materials; each entry's keys are pp.Material's
  (missing ones take its defaults), plus an optional "name". An entry with a name replaces the
  scene's material of that name (case as written; an unknown name is an error listing the
  scene's names: `pyphongcl render SCENE --list-materials` prints them); an entry without
  one replaces the scene's material of its own position in this list (id i: entry i). The
  scene's materials that no entry replaces stay as they are. A G-buffer file has no material
  names: there this list is the material table, in order (ids index it), and names are labels.
  pyphongcl.frame.apply_materials does the matching.
- ambient_light, background: a number or an RGB triple.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .lights import DirectionalLights, PointLights, SpotLights
from .materials import Material

if TYPE_CHECKING:  # scene imports this module's users: import it only for the type
    from .scene import Camera

TOP_KEYS = ("camera", "lights", "materials", "ambient_light", "background")
CAMERA_KEYS = ("position", "look_at", "up", "fov_y", "width", "height")
MATERIAL_KEYS = ("name", "ambient", "diffuse", "specular", "shininess")
RANGE_KEYS = ("range", "falloff", "falloff_start", "min_distance")
LIGHT_KEYS = {
    "point": ("type", "position", "intensity", "shadows") + RANGE_KEYS,
    "spot": ("type", "position", "direction", "intensity", "inner_angle", "outer_angle",
             "shadows") + RANGE_KEYS,
    "directional": ("type", "direction", "intensity", "shadows"),
    "random": ("type", "count", "seed", "spread", "total_intensity"),
}


class ConfigError(ValueError):
    """A JSON settings file that does not follow the documented format."""


def _check_keys(where, obj, allowed):
    if not isinstance(obj, dict):
        raise ConfigError(f"{where}: expected an object, got {type(obj).__name__}")
    unknown = sorted(set(obj) - set(allowed))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; "
                          f"allowed: {', '.join(allowed)}")


# "PointLights.range: must be ..." from a class's own check: the JSON key is the argument's
_CLASS_KEY = re.compile(r"(?:PointLights|SpotLights|DirectionalLights|Material|Camera)"
                        r"\.([a-z_]+(?:/[a-z_]+)?): (.*)", re.S)


def _keyed(where, exc):
    """A ConfigError for a class's own check (TypeError/ValueError) under `where`, naming
    the key the class names: 'lights[0]' + 'PointLights.range: ...' -> 'lights[0].range:
    ...'."""
    text = str(exc)
    m = _CLASS_KEY.match(text)
    if m:
        return ConfigError(f"{where}.{m.group(1)}: {m.group(2)}")
    return ConfigError(f"{where}: {text}")


def _number(where, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {json.dumps(value)}")
    return float(value)


def _vectors(where, value, width=3):
    """One vector or a list of vectors -> (K, width) float64."""
    arr = None
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        pass
    if arr is None or arr.dtype == object or isinstance(value, (str, bool)):
        raise ConfigError(f"{where}: expected numbers, got {json.dumps(value)}")
    if arr.ndim == 1 and arr.shape == (width,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ConfigError(f"{where}: expected [x, y, z] or a list of them, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: values must be finite")
    return arr


def _rgb(where, value):
    """A number (grey) or [r, g, b] -> an RGB tuple."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (float(value),) * 3
    if np.ndim(value) != 1 or np.shape(value) != (3,):
        raise ConfigError(f"{where}: expected a number or [r, g, b], got {json.dumps(value)}")
    return tuple(_vectors(where, value)[0])


def _intensity(where, value, count):
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return np.full((count, 3), float(value))
    arr = _vectors(where, value)
    if len(arr) == 1:
        return np.repeat(arr, count, axis=0)
    if len(arr) != count:
        raise ConfigError(f"{where}: {len(arr)} intensities for {count} lights")
    return arr


def _numbers(where, value):
    """A number or a list of numbers."""
    if isinstance(value, list) and value and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        return np.asarray(value, np.float64)
    return _number(where, value)


def _range_options(where, group, count):
    """range / falloff / falloff_start / min_distance of a point or spot group."""
    kw = {}
    for key in ("range", "falloff_start", "min_distance"):
        if key in group:
            kw[key] = _numbers(f"{where}.{key}", group[key])
    if "falloff" in group:
        if not isinstance(group["falloff"], str):
            raise ConfigError(f"{where}.falloff: expected a string")
        kw["falloff"] = group["falloff"]
    return kw


def parse_lights(value: Any, where: str = "lights", shadows: list[bool] | None = None
                 ) -> list[PointLights | SpotLights | DirectionalLights]:
    """The "lights" list -> a list of PointLights / DirectionalLights. shadows: a list that
    gets one bool per light set made (its group's "shadows"); None: "shadows": true is an error
    (where no scene can cast them)."""
    from .scene import demo_lights

    if not isinstance(value, list):
        raise ConfigError(f"{where}: expected a list of light groups")
    out: list[PointLights | SpotLights | DirectionalLights] = []
    for i, group in enumerate(value):
        w = f"{where}[{i}]"
        if not isinstance(group, dict) or group.get("type") not in LIGHT_KEYS:
            raise ConfigError(f"{w}.type: expected one of {', '.join(LIGHT_KEYS)}")
        kind = group["type"]
        _check_keys(w, group, LIGHT_KEYS[kind])
        for key in {"point": ("position",), "spot": ("position", "direction"),
                    "directional": ("direction",), "random": ("count",)}[kind]:
            if key not in group:
                raise ConfigError(f"{w}.{key}: required for a {kind} light group")
        wants = group.get("shadows", False)
        if not isinstance(wants, bool):
            raise ConfigError(f"{w}.shadows: expected true or false, got {json.dumps(wants)}")
        if wants and shadows is None:
            raise ConfigError(f"{w}.shadows: shadows need a scene to cast them (pyphongcl "
                              "render); not available here")
        made = len(out)
        try:
            if kind in ("point", "spot"):
                pos = _vectors(f"{w}.position", group.get("position"))
                inten = _intensity(f"{w}.intensity", group.get("intensity", 1.0), len(pos))
                kw = _range_options(w, group, len(pos))
                if kind == "point":
                    out.append(PointLights(pos, inten, **kw))
                else:
                    d = _vectors(f"{w}.direction", group.get("direction"))
                    if len(d) == 1:
                        d = np.repeat(d, len(pos), axis=0)
                    for key in ("inner_angle", "outer_angle"):
                        if key not in group:
                            raise ConfigError(f"{w}.{key}: required for a spot light")
                    out.append(SpotLights(pos, d, inten,
                                          _numbers(f"{w}.inner_angle", group["inner_angle"]),
                                          _numbers(f"{w}.outer_angle", group["outer_angle"]),
                                          **kw))
            elif kind == "directional":
                d = _vectors(f"{w}.direction", group.get("direction"))
                out.append(DirectionalLights(d, _intensity(f"{w}.intensity",
                                                           group.get("intensity", 1.0), len(d))))
            else:
                count = group.get("count")
                if isinstance(count, bool) or not isinstance(count, int) or count < 0:
                    raise ConfigError(f"{w}.count: expected an integer >= 0, got "
                                      f"{json.dumps(count)}")
                seed = group.get("seed", 0)
                if isinstance(seed, bool) or not isinstance(seed, int):
                    raise ConfigError(f"{w}.seed: expected an integer")
                kw = {k: _number(f"{w}.{k}", group[k]) for k in ("spread", "total_intensity")
                      if k in group}
                for k, v in kw.items():
                    if not v > 0:
                        raise ConfigError(f"{w}.{k}: expected a number > 0, got {v}")
                if count:
                    out.append(demo_lights(count, seed, **kw)[0])
        except ConfigError:
            raise
        except (TypeError, ValueError) as exc:  # the light classes' own checks
            raise _keyed(w, exc) from None
        if shadows is not None:
            shadows.extend([wants] * (len(out) - made))
    return out


def parse_materials(value: Any, where: str = "materials"
                    ) -> tuple[list[Material], list[str | None]]:
    """The "materials" list -> (list of Material, list of names: the entry's "name", None
    where it has none). Two entries of one name are an error."""
    if not isinstance(value, list):
        raise ConfigError(f"{where}: expected a list of materials")
    mats: list[Material] = []
    names: list[str | None] = []
    for i, entry in enumerate(value):
        w = f"{where}[{i}]"
        _check_keys(w, entry, MATERIAL_KEYS)
        kw = {}
        for key in ("ambient", "diffuse", "specular"):
            if key in entry:
                kw[key] = _rgb(f"{w}.{key}", entry[key])
        if "shininess" in entry:
            kw["shininess"] = _number(f"{w}.shininess", entry["shininess"])
        try:
            mats.append(Material(**kw))
        except (TypeError, ValueError) as exc:
            raise _keyed(w, exc) from None
        name = entry.get("name")
        if name is not None and (not isinstance(name, str) or not name):
            raise ConfigError(f"{w}.name: expected a non-empty string, got {json.dumps(name)}")
        if name is not None and name in names:
            raise ConfigError(f"{w}.name: {name!r} is also materials[{names.index(name)}]'s "
                              "name")
        names.append(name)
    return mats, names


def check_camera(value: Any, where: str = "camera") -> dict[str, Any]:
    """The settings file's camera checked field by field, before any image size is known
    (parse_camera makes the Camera later): a ConfigError naming the key, e.g.
    'camera.fov_y: expected a number, got "wide"'. Returns `value`."""
    _check_keys(where, value, CAMERA_KEYS)
    for key in ("position", "look_at", "up"):
        if key in value and len(_vectors(f"{where}.{key}", value[key])) != 1:
            raise ConfigError(f"{where}.{key}: expected one [x, y, z], got "
                              f"{json.dumps(value[key])}")
    if "fov_y" in value:
        fov = _number(f"{where}.fov_y", value["fov_y"])
        if not 0.0 < fov < 180.0:
            raise ConfigError(f"{where}.fov_y: expected degrees in (0, 180), got {fov:g}")
    for key in ("width", "height"):
        v = value.get(key, 1)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ConfigError(f"{where}.{key}: expected a positive integer, got {json.dumps(v)}")
    return value


def parse_camera(value: Any, width: int, height: int, where: str = "camera") -> Camera:
    from .scene import Camera

    _check_keys(where, value, CAMERA_KEYS)
    for key in ("position", "look_at"):
        if key not in value:
            raise ConfigError(f"{where}.{key}: required")
    kw: dict[str, Any] = {k: tuple(_vectors(f"{where}.{k}", value[k])[0])
                          for k in ("position", "look_at", "up") if k in value}
    if "fov_y" in value:
        kw["fov_y"] = _number(f"{where}.fov_y", value["fov_y"])
    for key, default in (("width", width), ("height", height)):
        v = value.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ConfigError(f"{where}.{key}: expected a positive integer, got {json.dumps(v)}")
        kw[key] = v
    try:
        return Camera(**kw)
    except (TypeError, ValueError) as exc:
        raise _keyed(where, exc) from None


def read_json(path: str | os.PathLike, what: str = "settings") -> Any:
    """The JSON value in `path`; FileNotFoundError or ConfigError naming the file."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such {what} file") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not valid JSON: {exc}") from None


def load_config(path: str | os.PathLike) -> dict[str, Any]:
    """Read and check a settings file: a dict with the keys present, each parsed except
    camera (kept raw: it needs the image size, see parse_camera); "materials" comes with
    "material_names" (None where an entry has no name), "shadows" (only where some group asks
    for them: one bool per set of "lights"), and "source" is the file's path (for errors found
    later, such as a material name the scene lacks)."""
    path = Path(path)
    data = read_json(path)
    _check_keys(str(path), data, TOP_KEYS)
    out: dict[str, Any] = {"source": str(path)}
    try:
        if "camera" in data:
            out["camera"] = check_camera(data["camera"])
        if "lights" in data:
            flags: list[bool] = []
            out["lights"] = parse_lights(data["lights"], shadows=flags)
            if any(flags):   # one per set of "lights": which get shadow maps
                out["shadows"] = flags
        if "materials" in data:
            out["materials"], out["material_names"] = parse_materials(data["materials"])
        for key in ("ambient_light", "background"):
            if key in data:
                out[key] = _rgb(key, data[key])
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return out
