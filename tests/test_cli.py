"""The `pyphongcl` command: render the demo, list devices, report errors with exit codes."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from pyphongcl import cli
from pyphongcl.io import read_image


def test_render_demo_png(tmp_path, capsys):
    out = tmp_path / "demo.png"
    assert cli.main(["render", "-o", str(out), "--width", "96", "--height", "64",
                     "--lights", "5"]) == 0
    img = read_image(out)
    assert img.shape == (64, 96, 3)
    # not blank: lit spheres and plane, a darker background, and some colour variation
    assert img.std() > 0.02 and img.max() > 0.5
    assert "wrote" in capsys.readouterr().out


def test_render_exr_is_linear_float(tmp_path):
    out = tmp_path / "demo.exr"
    assert cli.main(["render", "-o", str(out), "--width", "32", "--height", "16", "-q",
                     "--precision", "fast", "--model", "phong"]) == 0
    img = read_image(out)
    assert img.dtype == np.float32 and img.shape == (16, 32, 3)


def test_bad_options_exit_codes(tmp_path, capsys):
    assert cli.main(["render", "-o", str(tmp_path / "x.txt"), "--width", "8",
                     "--height", "8"]) == 1
    assert "extension" in capsys.readouterr().err
    try:
        cli.main(["render", "--width", "0"])
    except SystemExit as exc:
        assert exc.code == 2
    else:
        raise AssertionError("--width 0 accepted")


def test_devices_command_via_module():
    res = subprocess.run([sys.executable, "-m", "pyphongcl", "devices"], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "*" in res.stdout and "PYPHONGCL_DEVICE" in res.stdout


def test_bench_options_pass_through(capsys):
    # "pyphongcl bench --help" reaches the benchmark's own parser (not the top-level one)
    assert cli.main(["bench", "--help"]) == 0   # the benchmark's parser exits 0 on --help
    out = capsys.readouterr().out
    assert "--quick" in out and "python -m bench" in out


def test_shade_gbuffer_exr_with_settings(tmp_path, capsys):
    import json

    import pyphongcl as pp
    from pyphongcl.io import write_gbuffer

    gbuf, _ = pp.scene.demo_gbuffer(48, 32)
    ids = np.where(gbuf.material_id >= 0, 0, -1).astype(np.int32)
    gbuf = pp.GBuffer(position=gbuf.position, normal=gbuf.normal,
                      camera_position=gbuf.camera_position, material_id=ids)
    write_gbuffer(tmp_path / "g.exr", gbuf)
    settings = {"lights": [{"type": "point", "position": [0, 3, 0], "intensity": [1, 0.9, 0.8]}],
                "materials": [{"diffuse": [0.6, 0.5, 0.4], "specular": 0.5, "shininess": 20}],
                "ambient_light": 0.1, "background": [0.2, 0.3, 0.4]}
    (tmp_path / "s.json").write_text(json.dumps(settings))
    out = tmp_path / "shaded.exr"
    assert cli.main(["shade", str(tmp_path / "g.exr"), "--config", str(tmp_path / "s.json"),
                     "-o", str(out), "--model", "phong"]) == 0
    img = read_image(out)
    mats = [pp.Material(diffuse=(0.6, 0.5, 0.4), specular=(0.5,) * 3, shininess=20)]
    ref = pp.reference.shade(gbuf, mats, pp.PointLights([(0, 3, 0)], [(1, 0.9, 0.8)]),
                             ambient_light=(0.1,) * 3, background=(0.2, 0.3, 0.4))
    np.testing.assert_allclose(img, ref, atol=2e-5)
    assert "wrote" in capsys.readouterr().out
    # no lights in the settings: a clear error, exit code 1
    (tmp_path / "empty.json").write_text("{}")
    assert cli.main(["shade", str(tmp_path / "g.exr"), "--config",
                     str(tmp_path / "empty.json"), "-o", str(out)]) == 1
    assert "lights" in capsys.readouterr().err
    # --lights N scatters lights over the G-buffer instead
    assert cli.main(["shade", str(tmp_path / "g.exr"), "--lights", "8", "-o", str(out),
                     "-q"]) == 0
    assert read_image(out).max() > 0.1
    assert cli.main(["shade", str(tmp_path / "missing.exr"), "-o", str(out)]) == 1
    assert "missing.exr" in capsys.readouterr().err


def test_render_mesh_file_with_its_materials(tmp_path, capsys):
    # a red quad on the ground, seen from above: the MTL colour reaches the image
    (tmp_path / "quad.mtl").write_text("newmtl red\nKa 0 0 0\nKd 0.8 0.05 0.05\nKs 0 0 0\n")
    (tmp_path / "quad.obj").write_text(
        "mtllib quad.mtl\nv -1 0 -1\nv 1 0 -1\nv 1 0 1\nv -1 0 1\nvn 0 1 0\n"
        "usemtl red\nf 1//1 3//1 2//1\nf 1//1 4//1 3//1\n")
    out = tmp_path / "quad.exr"
    assert cli.main(["render", str(tmp_path / "quad.obj"), "-o", str(out), "--width", "40",
                     "--height", "30", "--camera-position", "0,3,0.01", "--look-at", "0,0,0",
                     "--lights", "4", "--ambient", "0"]) == 0
    img = read_image(out)
    centre = img[15, 20]
    # kd is 16x redder than green or blue; the scattered lights are coloured (up to ~3x apart)
    assert centre[0] > 0.05 and centre[0] > 5 * max(centre[1], centre[2])  # red, lit
    assert "2 triangles" in capsys.readouterr().out
    assert cli.main(["render", str(tmp_path / "nothing.obj"), "-o", str(out)]) == 1
    assert "nothing.obj" in capsys.readouterr().err


def test_options_win_over_the_settings_camera(tmp_path):
    import json

    settings = tmp_path / "cam.json"
    settings.write_text(json.dumps({"camera": {"position": [0, 3, 5], "look_at": [0, 0, -2],
                                               "width": 40, "height": 30, "fov_y": 30}}))
    out = tmp_path / "a.exr"
    assert cli.main(["render", "-o", str(out), "--config", str(settings), "-q"]) == 0
    settings_img = read_image(out)
    assert settings_img.shape == (30, 40, 3)                 # the settings file's size
    assert cli.main(["render", "-o", str(out), "--config", str(settings), "--width", "64",
                     "--height", "48", "-q"]) == 0
    assert read_image(out).shape == (48, 64, 3)              # options win
    assert cli.main(["render", "-o", str(out), "--config", str(settings), "--fov", "60",
                     "-q"]) == 0
    wide = read_image(out)
    assert wide.shape == (30, 40, 3) and not np.array_equal(wide, settings_img)
    # the demo's own camera follows --fov too
    assert cli.main(["render", "-o", str(out), "--width", "32", "--height", "20", "-q",
                     "--fov", "20"]) == 0
    narrow = read_image(out)
    assert cli.main(["render", "-o", str(out), "--width", "32", "--height", "20", "-q",
                     "--fov", "100"]) == 0
    assert not np.array_equal(narrow, read_image(out))
    # a camera looking straight down needs --up
    assert cli.main(["render", "-o", str(out), "--width", "16", "--height", "16", "-q",
                     "--camera-position", "0,3,0", "--look-at", "0,0,0", "--up", "0,0,-1"]) == 0
    try:
        cli.main(["render", "--camera-position", "0,1,0", "-o", str(out)])
    except SystemExit as exc:
        assert exc.code == 2
    else:
        raise AssertionError("--camera-position without --look-at accepted")
