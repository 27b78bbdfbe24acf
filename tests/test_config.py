"""pyphongcl/config.py: the JSON settings format, and its errors naming the key."""

from __future__ import annotations

import json

import numpy as np
import pytest

import pyphongcl as pp
from pyphongcl.config import ConfigError, load_config, parse_camera


def write(tmp_path, obj):
    path = tmp_path / "settings.json"
    path.write_text(json.dumps(obj) if not isinstance(obj, str) else obj)
    return path


def test_every_documented_key(tmp_path):
    cfg = load_config(write(tmp_path, {
        "camera": {"position": [0, 3, 5], "look_at": [0, 0, 0], "fov_y": 30, "width": 64},
        "lights": [
            {"type": "point", "position": [1, 4, 0], "intensity": [0.8, 0.7, 0.6]},
            {"type": "point", "position": [[1, 4, 0], [-2, 3, 1]], "intensity": 0.5},
            {"type": "directional", "direction": [0.3, -1, -0.2], "intensity": [0.2, 0.2, 0.25]},
            {"type": "random", "count": 5, "seed": 1},
        ],
        "materials": [{"name": "floor", "diffuse": [0.5, 0.4, 0.3], "shininess": 8},
                      {"specular": 0.25}],
        "ambient_light": 0.2, "background": [0.1, 0.2, 0.3]}))
    point, two, sun, scattered = cfg["lights"]
    np.testing.assert_array_equal(point.position, [[1, 4, 0]])
    np.testing.assert_array_equal(point.intensity, [[0.8, 0.7, 0.6]])
    np.testing.assert_array_equal(two.intensity, np.full((2, 3), 0.5))
    assert isinstance(sun, pp.DirectionalLights) and len(scattered) == 5
    np.testing.assert_array_equal(scattered.position,
                                  pp.scene.demo_lights(5, 1)[0].position)
    floor, other = cfg["materials"]
    assert cfg["material_names"] == ["floor", None]      # None: matched by position
    assert cfg["source"] == str(tmp_path / "settings.json")
    np.testing.assert_array_equal(floor.diffuse, [0.5, 0.4, 0.3])
    assert floor.shininess == 8 and np.all(other.specular == 0.25)
    assert cfg["ambient_light"] == (0.2, 0.2, 0.2) and cfg["background"] == (0.1, 0.2, 0.3)
    cam = parse_camera(cfg["camera"], width=32, height=24)
    assert (cam.width, cam.height, cam.fov_y) == (64, 24, 30.0)


@pytest.mark.parametrize("obj, message", [
    ({"lihgts": []}, "unknown key.*'lihgts'"),
    ({"lights": [{"type": "area"}]}, r"lights\[0\]\.type"),
    ({"lights": [{"type": "point", "position": [1, 2], "intensity": 1}]},
     r"lights\[0\]\.position"),
    ({"lights": [{"type": "point", "position": [1, 2, 3], "colour": 1}]},
     r"lights\[0\].*unknown key.*'colour'"),
    ({"lights": [{"type": "point", "position": [[0, 0, 0]] * 2, "intensity": [[1, 1, 1]] * 3}]},
     r"3 intensities for 2 lights"),
    ({"lights": [{"type": "point", "position": [0, 0, 0], "intensity": -1}]},
     r"lights\[0\]"),
    ({"lights": [{"type": "random", "count": 2.5}]}, r"lights\[0\]\.count"),
    ({"materials": [{"diffuse": "red"}]}, r"materials\[0\]\.diffuse"),
    ({"materials": [{"shininess": -1}]}, r"materials\[0\]"),
    ({"materials": [{"shiny": 3}]}, r"materials\[0\].*'shiny'"),
    ({"materials": [{"name": 3}]}, r"materials\[0\]\.name: expected a non-empty string"),
    ({"materials": [{"name": ""}]}, r"materials\[0\]\.name"),
    ({"materials": [{"name": "a"}, {"name": "a"}]}, r"materials\[1\]\.name: 'a' is also "
                                                      r"materials\[0\]"),
    ({"ambient_light": [1, 2]}, "ambient_light"),
    ({"camera": {"position": [0, 0, 1], "lookat": [0, 0, 0]}}, r"camera.*'lookat'"),
    ("{not json", "not valid JSON"),
    ([1, 2], "expected an object"),
])
def test_errors_name_the_key(tmp_path, obj, message):
    with pytest.raises(ConfigError, match=message):
        load_config(write(tmp_path, obj))


@pytest.mark.parametrize("obj, message", [
    # issue 21: each names its key in full, checked when the file is read
    ({"camera": {"fov_y": "wide"}}, r'^\S+: camera\.fov_y: expected a number, got "wide"$'),
    ({"camera": {"fov_y": 200}}, r": camera\.fov_y: expected degrees in \(0, 180\)"),
    ({"camera": {"width": "big"}}, r": camera\.width: expected a positive integer"),
    ({"camera": {"up": [0, 1]}}, r": camera\.up: expected \[x, y, z\]"),
    ({"camera": {"position": [[0, 0, 1], [0, 0, 2]]}}, r": camera\.position: expected one"),
    ({"lights": [{"type": "point", "position": [0, 0, 0], "range": -1}]},
     r": lights\[0\]\.range: must be finite and > 0"),
    ({"lights": [{"type": "point", "position": [0, 0, 0], "falloff": "cubic"}]},
     r": lights\[0\]\.falloff: expected one of"),
    ({"lights": [{"type": "point", "position": [0, 0, 0], "intensity": -1}]},
     r": lights\[0\]\.intensity: "),
    ({"materials": [{"shininess": -1}]}, r": materials\[0\]\.shininess: must be >= 0"),
    ({"materials": [{"diffuse": [1, 2]}]},
     r": materials\[0\]\.diffuse: expected a number or \[r, g, b\], got \[1, 2\]"),
])
def test_errors_name_the_full_key(tmp_path, obj, message):
    with pytest.raises(ConfigError, match=message):
        load_config(write(tmp_path, obj))


def test_camera_errors():
    with pytest.raises(ConfigError, match=r"camera\.look_at: required"):
        parse_camera({"position": [0, 0, 1]}, 8, 8)
    with pytest.raises(ConfigError, match=r"camera\.width"):
        parse_camera({"position": [0, 0, 1], "look_at": [0, 0, 0], "width": 0}, 8, 8)
    with pytest.raises(ConfigError, match=r"^camera\.look_at: must differ"):
        parse_camera({"position": [0, 0, 1], "look_at": [0, 0, 1]}, 8, 8)


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothere.json"):
        load_config(tmp_path / "nothere.json")


def test_ranged_and_spot_lights(tmp_path):
    cfg = load_config(write(tmp_path, {"lights": [
        {"type": "point", "position": [[0, 1, 0], [3, 1, -2]], "intensity": 0.3,
         "range": 4.0, "falloff": "linear", "falloff_start": 1.0},
        {"type": "point", "position": [[0, 1, 0], [3, 1, -2]], "intensity": 0.3,
         "range": [2.0, 3.0], "falloff": "inverse-square", "min_distance": 0.1},
        {"type": "spot", "position": [0, 5, 0], "direction": [0, -2, 0], "intensity": 2.0,
         "inner_angle": 20, "outer_angle": 30, "range": 10}]}))
    lin, inv, spot = cfg["lights"]
    assert lin.falloff == "linear" and np.all(lin.range == 4.0) and np.all(lin.falloff_start == 1)
    np.testing.assert_array_equal(inv.range, [2.0, 3.0])
    assert isinstance(spot, pp.SpotLights) and len(spot) == 1
    np.testing.assert_allclose(spot.direction, [[0, -1, 0]])
    assert np.all(spot.inner_angle == 20) and np.all(spot.outer_angle == 30)


@pytest.mark.parametrize("group, message", [
    ({"type": "spot", "position": [0, 5, 0], "direction": [0, -1, 0], "outer_angle": 30},
     r"lights\[0\]\.inner_angle: required"),
    ({"type": "spot", "position": [0, 5, 0], "direction": [0, -1, 0], "inner_angle": 40,
      "outer_angle": 30}, r"lights\[0\].*inner"),
    ({"type": "point", "position": [0, 1, 0], "range": -1}, r"lights\[0\].*range"),
    ({"type": "point", "position": [0, 1, 0], "range": 2, "falloff": "cubic"},
     r"lights\[0\].*falloff"),
    ({"type": "point", "position": [0, 1, 0], "falloff": 3}, r"lights\[0\]\.falloff"),
    ({"type": "random", "count": 3, "spread": -3}, r"lights\[0\]\.spread"),
])
def test_ranged_light_errors(tmp_path, group, message):
    with pytest.raises(ConfigError, match=message):
        load_config(write(tmp_path, {"lights": [group]}))


def test_light_errors_show_plain_numbers(tmp_path):
    """Numbers in messages read as written (40.0), not as NumPy reprs (np.float64(40.0))."""
    groups = [
        {"type": "spot", "position": [0, 5, 0], "direction": [0, -1, 0], "inner_angle": 40,
         "outer_angle": 30},
        {"type": "point", "position": [0, 1, 0], "range": 2, "falloff": "linear",
         "falloff_start": 3},
        {"type": "point", "position": [[0, 1, 0], [1, 1, 0]], "range": [2, -1]},
        {"type": "point", "position": [0, 1, 0], "range": 2, "falloff": "inverse-square",
         "min_distance": -0.5},
    ]
    for group, number in zip(groups, ("40.0", "3.0", "-1.0", "-0.5")):
        with pytest.raises(ConfigError) as info:
            load_config(write(tmp_path, {"lights": [group]}))
        assert number in str(info.value) and "np." not in str(info.value), str(info.value)
