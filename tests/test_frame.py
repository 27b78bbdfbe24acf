"""pyphongcl/frame.py: the one pipeline of every command: its defaults, the --lights rule, and
the images of `pyphongcl render` / `shade` against frames shaded by hand."""

from __future__ import annotations

import json

import numpy as np
import pytest

import pyphongcl as pp
from pyphongcl import cli, frame
from pyphongcl.io import read_image, write_gbuffer, write_image
from pyphongcl.scene import demo_gbuffer, demo_lights, demo_materials

W, H = 48, 32


def _positions(lights):
    return np.concatenate([s.position for s in lights if isinstance(s, pp.PointLights)])


def test_lights_rule_count_then_settings_then_default():
    own = [pp.PointLights([(0, 5, 0)], [(1, 1, 1)])]
    made = []

    def scatter(n):
        made.append(n)
        return [pp.PointLights(np.zeros((n, 3)), np.ones((n, 3)))]

    assert len(frame.choose_lights(own, 3, scatter)[0]) == 3      # --lights N wins
    assert frame.choose_lights(own, None, scatter) is own          # then the settings file's
    assert len(frame.choose_lights(None, None, scatter)[0]) == frame.DEFAULT_LIGHTS == 16
    assert len(frame.choose_lights(None, 0, scatter)[0]) == 0      # --lights 0: none
    assert made == [3, 16, 0]
    with pytest.raises(ValueError, match="needs lights"):          # a G-buffer: no default
        frame.choose_lights(None, None, scatter, default=None)
    assert frame.choose_lights(own, None, scatter, default=None) is own


def test_demo_and_mesh_defaults():
    mats, lights = frame.demo_materials_and_lights({}, None, seed=2)
    assert len(mats) == len(demo_materials())
    np.testing.assert_array_equal(_positions(lights), _positions(demo_lights(16, 2)))
    assert any(isinstance(s, pp.DirectionalLights) for s in lights)  # the demo's dim sun
    mine = [pp.Material(diffuse=(1, 0, 0))]
    mats, lights = frame.demo_materials_and_lights({"materials": mine}, 4)
    assert mats is mine and len(_positions(lights)) == 4
    # a mesh: lights over its bounding box (x, z within 1.5x of it, y in its upper half)
    tri = np.array([[[0, 0, 0], [10, 0, 0], [0, 2, 10]]], float)
    mesh = pp.MeshScene(tri, np.tile([0.0, 0.0, 1.0], (1, 3, 1)), np.array([0]), mine)
    mats, lights = frame.mesh_materials_and_lights({}, mesh, None, seed=1)
    pos = _positions(lights)
    assert mats is mine and len(pos) == 16
    assert np.all(np.abs(pos[:, [0, 2]] - 5) <= 7.5 + 1e-9) and np.all(pos[:, 1] >= 1.0)


def test_gbuffer_lights_follow_the_gbuffer():
    gbuf, _ = demo_gbuffer(W, H)
    big = pp.GBuffer(position=gbuf.position * 20 + 100, normal=gbuf.normal,
                     camera_position=gbuf.camera_position * 20 + 100,
                     material_id=gbuf.material_id)
    small_pos = _positions(frame.gbuffer_lights(gbuf, 8, seed=5))
    big_pos = _positions(frame.gbuffer_lights(big, 8, seed=5))
    np.testing.assert_allclose(big_pos, small_pos * 20 + 100, rtol=1e-12, atol=1e-9)
    valid = gbuf.position[gbuf.valid_mask()]
    lo, hi = valid.min(axis=0), valid.max(axis=0)
    assert np.all(small_pos[:, 1] >= 0.5 * (lo[1] + hi[1]))  # above the middle


def test_shading_options_win_over_settings_over_defaults():
    default = frame.shading({})
    assert default == frame.Shading()
    assert default.ambient_light == (0.25,) * 3 and default.background == (0.05, 0.06, 0.09)
    assert (default.model, default.precision, default.encoding) == ("blinn-phong", "float32",
                                                                    "srgb")
    settings = {"ambient_light": (0.1, 0.2, 0.3), "background": (0.5, 0.5, 0.5)}
    got = frame.shading(settings)
    assert got.ambient_light == (0.1, 0.2, 0.3) and got.background == (0.5, 0.5, 0.5)
    got = frame.shading(settings, ambient=0.4, background=[0, 0, 1], linear=True, half=True)
    assert got.ambient_light == (0.4,) * 3 and got.background == (0.0, 0.0, 1.0)
    assert got.encoding == "linear" and got.half
    with pytest.raises(ValueError, match="model"):
        frame.shading({}, model="lambert")
    with pytest.raises(ValueError, match="precision"):
        frame.shading({}, precision="float16")


def test_gbuffer_eye():
    settings = {"camera": {"position": [1, 2, 3], "look_at": [0, 0, 0]}}
    assert frame.gbuffer_eye(settings) == (1.0, 2.0, 3.0)
    assert frame.gbuffer_eye(settings, (4, 5, 6)) == (4.0, 5.0, 6.0)   # the option wins
    assert frame.gbuffer_eye({"camera": {"position": [1, 2, 3]}}) == (1.0, 2.0, 3.0)
    assert frame.gbuffer_eye({}) is None


def test_render_command_is_the_demo_shaded_by_hand(tmp_path, shader):
    """`pyphongcl render --lights 5` against the demo shaded directly with the documented
    defaults (its camera, 5 demo lights, ambient 0.25, the background, Blinn-Phong)."""
    out = tmp_path / "render.png"
    assert cli.main(["render", "-o", str(out), "--width", str(W), "--height", str(H),
                     "--lights", "5", "--seed", "1", "-q"]) == 0
    cam = pp.scene.demo_camera(9, 1, W, H, 50.0)
    gbuf, _ = demo_gbuffer(W, H, 9, 1, camera=cam)
    img = shader.shade(gbuf, demo_materials(), demo_lights(5, 1), ambient_light=(0.25,) * 3,
                       model="blinn-phong", precision="float32", background=(0.05, 0.06, 0.09))
    assert out.read_bytes() == write_image(tmp_path / "hand.png", img).read_bytes()
    # --lights wins over the settings file's lights; without it, the settings file's are used
    lights = [{"type": "point", "position": [0, 4, 0], "intensity": 0.9}]
    (tmp_path / "s.json").write_text(json.dumps({"lights": lights, "ambient_light": 0.05}))
    cfg = ["--config", str(tmp_path / "s.json"), "--width", str(W), "--height", str(H), "-q"]
    assert cli.main(["render", "-o", str(tmp_path / "n.exr"), "--lights", "5", "--seed", "1",
                     "--ambient", "0.25", *cfg]) == 0
    np.testing.assert_array_equal(read_image(tmp_path / "n.exr"), img)
    assert cli.main(["render", "-o", str(tmp_path / "s.exr"), *cfg]) == 0
    own = shader.shade(demo_gbuffer(W, H, camera=pp.scene.demo_camera(9, 0, W, H))[0],
                       demo_materials(), pp.PointLights([(0, 4, 0)], [(0.9,) * 3]),
                       ambient_light=(0.05,) * 3, model="blinn-phong",
                       background=(0.05, 0.06, 0.09))
    np.testing.assert_array_equal(read_image(tmp_path / "s.exr"), own)


def test_shade_command_lights_n_over_the_gbuffer(tmp_path, shader):
    gbuf, _ = demo_gbuffer(W, H)
    gbuf = pp.GBuffer(position=gbuf.position, normal=gbuf.normal,
                      camera_position=gbuf.camera_position,
                      material_id=np.minimum(gbuf.material_id, 0))  # one material
    f = write_gbuffer(tmp_path / "g.exr", gbuf)
    (tmp_path / "s.json").write_text(json.dumps({"materials": [{"diffuse": 0.7}]}))
    out = tmp_path / "shaded.exr"
    assert cli.main(["shade", str(f), "--config", str(tmp_path / "s.json"), "--lights", "6",
                     "--seed", "2", "-o", str(out), "-q"]) == 0
    read = pp.read_gbuffer(f)
    ref = shader.shade(read, [pp.Material(diffuse=(0.7,) * 3)],
                       frame.gbuffer_lights(read, 6, 2), ambient_light=(0.25,) * 3,
                       model="blinn-phong", background=(0.05, 0.06, 0.09))
    np.testing.assert_array_equal(read_image(out), ref)
