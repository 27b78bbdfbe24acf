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
    # an unnamed entry replaces the material of its position; the demo's others stay
    assert mats[0] is mine[0] and len(mats) == len(demo_materials())
    assert len(_positions(lights)) == 4
    # a mesh: lights over its bounding box (x, z within 1.5x of it, y in its upper half)
    tri = np.array([[[0, 0, 0], [10, 0, 0], [0, 2, 10]]], float)
    mesh = pp.MeshScene(tri, np.tile([0.0, 0.0, 1.0], (1, 3, 1)), np.array([0]), mine)
    mats, lights = frame.mesh_materials_and_lights({}, mesh, None, seed=1)
    pos = _positions(lights)
    assert mats == mine and len(pos) == 16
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
    with pytest.raises(ValueError, match=r"ambient: .* got \[1.0, 2.0\]$"):   # no array(...)
        frame.shading({}, ambient=np.array([1.0, 2.0]))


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


def _mat(v):
    return pp.Material(diffuse=(v,) * 3)


def test_settings_materials_override_the_scene_by_name_else_by_position():
    scene_mats, names = [_mat(0.1), _mat(0.2), _mat(0.3)], ["red", "floor", "Glass"]
    red, floor = _mat(0.7), _mat(0.9)
    # named entries replace the scene's material of that name, whatever their order
    settings = {"materials": [floor, red], "material_names": ["floor", "red"]}
    mats, got_names, replaced = frame.apply_materials(settings, scene_mats, names)
    assert mats == [red, floor, scene_mats[2]] and got_names == names and replaced == {0, 1}
    # unnamed entries keep their meaning (entry i is id i); a short list keeps the rest
    mats, _, replaced = frame.apply_materials({"materials": [red]}, scene_mats, names)
    assert mats == [red] + scene_mats[1:] and replaced == {0}
    mats, _, _ = frame.apply_materials({"materials": [red, floor], "material_names":
                                        [None, "Glass"]}, scene_mats, names)
    assert mats == [red, scene_mats[1], floor]
    # a longer unnamed list: more ids, as before
    mats, got_names, _ = frame.apply_materials({"materials": [red] * 4}, scene_mats, names)
    assert len(mats) == 4 and got_names[3] == "material3"
    # an unknown name (case as written) lists the scene's names
    with pytest.raises(ValueError, match=r"s\.json: materials\[0\]\.name: the scene has no "
                                         r"material 'glass'.* 0 'red', 1 'floor', 2 'Glass'"):
        frame.apply_materials({"materials": [red], "material_names": ["glass"],
                               "source": "s.json"}, scene_mats, names)
    # two entries for one material
    with pytest.raises(ValueError, match=r"materials\[0\] and \[1\] both replace material 0"):
        frame.apply_materials({"materials": [red, floor], "material_names": [None, "red"]},
                              scene_mats, names)
    # no settings materials: the scene's; a G-buffer file (None): the list as it is, in order
    assert frame.apply_materials({}, scene_mats, names)[0] == scene_mats
    mats, got_names, _ = frame.apply_materials(settings, None)
    assert mats == [floor, red] and got_names == ["floor", "red"]
    assert frame.apply_materials({"materials": []}, None)[0] is None
    assert frame.apply_materials({}, None)[0] is None


def test_demo_materials_have_names():
    assert len(frame.DEMO_MATERIAL_NAMES) == len(demo_materials())
    floor = pp.Material(diffuse=(0.5, 0.4, 0.3))
    mats, _ = frame.demo_materials_and_lights({"materials": [floor],
                                               "material_names": ["floor"]})
    assert mats[0] is floor and len(mats) == len(demo_materials())   # the rest: the demo's
    mats, _ = frame.demo_materials_and_lights({"materials": [floor],
                                               "material_names": ["silver"]})
    assert mats[5] is floor and mats[0].diffuse.tolist() == demo_materials()[0].diffuse.tolist()


def test_no_materials_is_the_default_material(shader):
    """materials=None (a G-buffer file shaded without a materials file) is pp.Material() for
    every pixel, whatever its id: the frame passes None on, and the API covers every id."""
    gbuf, _ = demo_gbuffer(8, 6)                 # ids 0..5
    lights = [pp.PointLights([(0, 2, 3)], [(1, 1, 1)])]
    opts = frame.Shading()
    one = [pp.Material()] * (int(gbuf.material_id.max()) + 1)
    np.testing.assert_array_equal(frame.shade_with_options(shader, gbuf, None, lights, opts),
                                  frame.shade_with_options(shader, gbuf, one, lights, opts))


def test_describe_lights_and_materials():
    assert frame.describe_lights(demo_lights(16, 0), demo_sun=True) == \
        "16 lights + the demo's sun"
    assert frame.describe_lights(demo_lights(16, 0)) == "16 point + 1 directional lights"
    assert frame.describe_lights([pp.PointLights([(0, 1, 0)], [(1, 1, 1)])]) == "1 light"
    assert frame.describe_lights([]) == "0 lights"
    assert frame.describe_materials(["a", "b"], {1}) == \
        "2 materials (a, b*; * from the settings file)"
    assert frame.describe_materials([f"m{i}" for i in range(10)], limit=3) == \
        "10 materials (m0, m1, m2, +7 more)"


def test_tone_options_reach_write_image(tmp_path, monkeypatch):
    """--exposure, --tonemap and --alpha go to write_image as keywords (alpha: the
    G-buffer's coverage); left at their defaults, they are not passed at all."""
    calls = []

    def fake_write_image(path, img, **kw):
        calls.append(kw)
        return path

    monkeypatch.setattr(pp.io, "write_image", fake_write_image)
    base = ["render", "-o", str(tmp_path / "x.png"), "--width", "12", "--height", "8", "-q",
            "--lights", "2"]
    assert cli.main(base) == 0
    assert calls[-1] == {"encoding": "srgb", "half": False}
    assert cli.main(base + ["--exposure", "-1.5", "--tonemap", "aces", "--alpha"]) == 0
    kw = calls[-1]
    assert kw["exposure"] == -1.5 and kw["tonemap"] == "aces"
    cam = pp.scene.demo_camera(9, 0, 12, 8, 50.0)
    valid = demo_gbuffer(12, 8, camera=cam)[0].valid_mask()
    assert not valid.all() and valid.any()
    np.testing.assert_array_equal(kw["alpha"], valid.astype(np.float32))
    # shade takes them too
    gbuf, _ = demo_gbuffer(12, 8)
    f = write_gbuffer(tmp_path / "g.exr", gbuf)
    assert cli.main(["shade", str(f), "--lights", "2", "-q", "-o", str(tmp_path / "s.png"),
                     "--tonemap", "reinhard", "--alpha"]) == 0
    assert calls[-1]["tonemap"] == "reinhard" and "exposure" not in calls[-1]
    np.testing.assert_array_equal(calls[-1]["alpha"], gbuf.valid_mask().astype(np.float32))


@pytest.mark.parametrize("path, precision, encoding, tone, output", [
    ("a.png", "fast", "srgb", {}, "srgb8"),
    ("a.TIF", "float32", "linear", {}, "linear8"),
    ("a.png", "float64", "srgb", {}, "float"),       # the device would round to float32 first
    ("a.png", "auto", "srgb", {}, "float"),          # encoded outputs take auto's a-priori mode
    ("a.exr", "fast", "srgb", {}, "float"),
    ("a.png", "fast", "srgb", {"exposure": 0.5}, "float"),
    ("a.png", "fast", "srgb", {"tonemap": "reinhard"}, "float")])
def test_device_output_only_where_it_is_the_host_encoding(path, precision, encoding, tone,
                                                          output):
    options = frame.shading({}, precision=precision, linear=encoding == "linear")
    assert frame.device_output(path, options, **tone) == output
