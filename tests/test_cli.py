"""The `pyphongcl` command: render the demo, list devices, report errors with exit codes."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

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


_QUICK = """
import atexit, sys, threading, time
from pathlib import Path
from pyphongcl.cli import exit_quickly
out = Path(sys.argv[1])
atexit.register(lambda: (out / "atexit").write_text("ran"))
if sys.argv[2] == "thread":   # a non-daemon thread still working: the normal exit joins it
    threading.Thread(target=lambda: (time.sleep(0.3), (out / "thread").write_text("done"))).start()
sys.stdout.write("x" * 100)   # left in the buffer: flushed before the exit
exit_quickly(int(sys.argv[3]))
"""


@pytest.mark.parametrize("mode, code", [("plain", 0), ("plain", 3), ("thread", 0)])
def test_the_quick_exit_runs_exit_handlers_and_flushes(tmp_path, mode, code):
    """The command's exit (cli.exit_quickly, skipping the interpreter's finalisation) keeps
    the exit status, the buffered output and the atexit handlers (pyphongcl's cache records
    among them), and leaves a process with a working thread to the normal exit."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}   # output buffered
    res = subprocess.run([sys.executable, "-c", _QUICK, str(tmp_path), mode, str(code)],
                         capture_output=True, text=True, timeout=60, env=env)
    assert res.returncode == code, res.stderr
    assert res.stdout == "x" * 100 and res.stderr == ""
    assert (tmp_path / "atexit").read_text() == "ran"
    assert mode != "thread" or (tmp_path / "thread").read_text() == "done"


def test_command_exit_statuses_via_module(tmp_path):
    bad = subprocess.run([sys.executable, "-m", "pyphongcl", "render", "--width", "0"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--width" in bad.stderr
    missing = subprocess.run([sys.executable, "-m", "pyphongcl", "shade",
                              str(tmp_path / "none.exr"), "-o", str(tmp_path / "x.png")],
                             capture_output=True, text=True, timeout=120)
    assert missing.returncode == 1 and "none.exr" in missing.stderr


def test_bench_options_pass_through(capsys):
    # "pyphongcl bench --help" reaches the benchmark's own parser (not the top-level one),
    # named as it was called, with its default output folder stated
    assert cli.main(["bench", "--help"]) == 0   # the benchmark's parser exits 0 on --help
    out = capsys.readouterr().out
    assert "--quick" in out and "usage: pyphongcl bench" in out
    assert "python -m bench" not in out and "pyphongcl-bench-results" in " ".join(out.split())
    try:
        from bench.__main__ import build_parser
    except ImportError:
        from pyphongcl.bench.__main__ import build_parser
    assert build_parser("pyphongcl bench").get_default("out") == "pyphongcl-bench-results"
    plain = build_parser()
    assert plain.prog == "python -m bench" and plain.get_default("out").endswith("results")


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


def _two_quads(tmp_path):
    """Two quads on the ground, x < 0 and x > 0, with materials 'red' and 'floor'."""
    (tmp_path / "two.mtl").write_text("newmtl red\nKd 0.8 0.05 0.05\nKs 0 0 0\n"
                                      "newmtl floor\nKd 0.5 0.5 0.5\nKs 0 0 0\n")
    (tmp_path / "two.obj").write_text(
        "mtllib two.mtl\nv -2 0 -1\nv 0 0 -1\nv 0 0 1\nv -2 0 1\nv 2 0 -1\nv 2 0 1\n"
        "vn 0 1 0\nusemtl red\nf 1//1 3//1 2//1\nf 1//1 4//1 3//1\n"
        "usemtl floor\nf 2//1 6//1 5//1\nf 2//1 3//1 6//1\n")
    return tmp_path / "two.obj"


def _render_two(tmp_path, *extra):
    out = tmp_path / "two.exr"
    code = cli.main(["render", str(_two_quads(tmp_path)), "-o", str(out), "--width", "40",
                     "--height", "20", "--camera-position", "0,4,0.01", "--look-at", "0,0,0",
                     "--ambient", "1", "--lights", "0", *extra])
    return code, out


def test_settings_materials_match_scene_materials_by_name(tmp_path, capsys):
    import json

    import pyphongcl as pp

    names = pp.load_scene(_two_quads(tmp_path)).material_names
    assert sorted(names) == ["floor", "red"]
    # the settings file names them in the other order than the scene's: each still gets its own
    colours = {"red": [0.9, 0.0, 0.0], "floor": [0.0, 0.0, 0.9]}
    entries = [{"name": n, "ambient": colours[n], "diffuse": 0} for n in reversed(names)]
    (tmp_path / "s.json").write_text(json.dumps({"materials": entries}))
    code, out = _render_two(tmp_path, "--config", str(tmp_path / "s.json"))
    assert code == 0
    img = read_image(out)   # ambient only: Ia (1) * ka, exactly; x < 0 is red, x > 0 floor
    np.testing.assert_allclose(img[10, 12], colours["red"], atol=1e-6)
    np.testing.assert_allclose(img[10, 27], colours["floor"], atol=1e-6)
    summary = capsys.readouterr().out
    assert f"2 materials ({names[0]}*, {names[1]}*; * from the settings file)" in summary
    # an unknown name is an error that lists the scene's names (case as written)
    (tmp_path / "bad.json").write_text(json.dumps({"materials": [{"name": "Floor"}]}))
    code, _ = _render_two(tmp_path, "--config", str(tmp_path / "bad.json"))
    err = capsys.readouterr().err
    assert code == 1 and "bad.json: materials[0].name" in err and "'Floor'" in err
    assert f"0 {names[0]!r}, 1 {names[1]!r}" in err
    # an unnamed, short list replaces material 0 and keeps the others
    (tmp_path / "one.json").write_text(json.dumps({"materials": [{"ambient": 0.5,
                                                                  "diffuse": 0}]}))
    assert _render_two(tmp_path, "--config", str(tmp_path / "one.json"), "-q")[0] == 0
    # --alpha on a rasterised scene: its coverage (the quads end at x = +-2, inside the view)
    assert _render_two(tmp_path, "--alpha", "-q")[0] == 0
    alpha = read_image(out)[..., 3]
    assert alpha[10, 12] == 1 and alpha[10, 27] == 1 and alpha[10, 0] == 0
    assert set(np.unique(alpha)) == {0.0, 1.0}


def test_list_materials(tmp_path, capsys):
    import json

    out = tmp_path / "never.png"
    assert cli.main(["render", "--list-materials", "-o", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[:2] for line in lines] == [
        [str(i), n] for i, n in enumerate(["floor", "red", "green", "blue", "gold", "silver"])]
    assert not out.exists()
    (tmp_path / "s.json").write_text(json.dumps({"materials": [{"name": "gold",
                                                                "diffuse": 0.25}]}))
    assert cli.main(["render", str(_two_quads(tmp_path)), "--list-materials"]) == 0
    assert sorted(line.split()[1] for line in capsys.readouterr().out.splitlines()) == [
        "floor", "red"]
    assert cli.main(["render", "--list-materials", "--config", str(tmp_path / "s.json")]) == 0
    gold = capsys.readouterr().out.splitlines()[4]
    assert gold.split()[:4] == ["4", "gold", "diffuse", "0.25,0.25,0.25"]
    assert gold.endswith("(settings file)")


def test_readme_settings_example_renders_the_demo(tmp_path, capsys):
    # the settings object of the README's "Command line" section, on the demo
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    blocks = re.findall(r"```json\n(.*?)```", readme, re.S)
    assert blocks
    for i, block in enumerate(blocks):
        (tmp_path / f"s{i}.json").write_text(block)
        assert cli.main(["render", "-o", str(tmp_path / "r.png"), "--config",
                         str(tmp_path / f"s{i}.json"), "--width", "24", "--height", "16",
                         "-q"]) == 0, capsys.readouterr().err


def test_shade_without_materials_uses_the_default_material(tmp_path, shader):
    """A G-buffer as write_gbuffer writes it (ids 0 and 1), no settings file: every pixel
    gets the default material pp.Material(), as the API's materials=None does."""
    import pyphongcl as pp
    from pyphongcl.io import write_gbuffer

    gbuf, _ = pp.scene.demo_gbuffer(24, 16)
    gbuf = pp.GBuffer(position=gbuf.position, normal=gbuf.normal,
                      camera_position=gbuf.camera_position,
                      material_id=np.minimum(gbuf.material_id, 1))
    assert gbuf.material_id.max() == 1
    f = write_gbuffer(tmp_path / "g.exr", gbuf)
    out = tmp_path / "s.exr"
    assert cli.main(["shade", str(f), "--lights", "3", "-o", str(out), "-q"]) == 0
    from pyphongcl import frame

    read = pp.read_gbuffer(f)
    one = pp.GBuffer(position=read.position, normal=read.normal,
                     camera_position=read.camera_position,
                     material_id=np.minimum(read.material_id, 0))
    ref = shader.shade(one, None, frame.gbuffer_lights(read, 3, 0), ambient_light=(0.25,) * 3,
                       model="blinn-phong", background=(0.05, 0.06, 0.09))
    np.testing.assert_array_equal(read_image(out), ref)


def test_device_option_and_summary(tmp_path, capsys):
    out = tmp_path / "d.png"
    assert cli.main(["render", "-o", str(out), "--width", "16", "--height", "12",
                     "--lights", "16", "--device", "cpu"]) == 0
    summary = capsys.readouterr().out
    assert "16 lights + the demo's sun" in summary and "17 lights" not in summary
    assert "6 materials (floor, red, green, blue, gold, silver)" in summary
    assert cli.main(["render", "-o", str(out), "--width", "8", "--height", "8",
                     "--device", "no such device xyz"]) == 1
    assert "no such device xyz" in capsys.readouterr().err


def test_help_states_defaults(capsys):
    for command, default in (("render", "demo.png"), ("shade", "shaded.png")):
        try:
            cli.main([command, "--help"])
        except SystemExit as exc:
            assert exc.code == 0
        text = " ".join(capsys.readouterr().out.split())
        assert f"default: {default}" in text and "--device" in text
        assert "PYPHONGCL_DEVICE" in text and "--exposure" in text and "--alpha" in text
    from pyphongcl import sequence
    with pytest.raises(SystemExit) as exc:
        cli.main(["render-sequence", "--help"])
    assert exc.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert f"else {sequence.DEFAULT_FRAMES})" in text and sequence.DEFAULT_FRAMES == 64


@pytest.mark.parametrize("argv, message", [
    (["render", "--width", "0"], "--width: must be >= 1"),
    (["render", "--spheres", "0"], "--spheres: must be >= 1"),
    (["render", "--fov", "400"], "--fov: must be in (0, 180)"),
    (["render", "--camera-position", "0,1,0"], "--camera-position and --look-at"),
    (["shade", "g.exr", "--lights", "-1"], "--lights: must be >= 0"),
    (["shade", "g.exr", "--exposure", "nan"], "--exposure: must be in [-32, 32]"),
    (["render", "--exposure", "40"], "--exposure: must be in [-32, 32], got 40"),
])
def test_option_errors_print_the_subcommand_usage(argv, message, capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"usage: pyphongcl {argv[0]} " in err and message in err


def test_exposure_tonemap_and_alpha(tmp_path):
    """--exposure, --tonemap and --alpha reach the written file (pyphongcl.io.write_image)."""
    size = ["--width", "24", "--height", "16", "--lights", "3", "-q"]

    def render(name, *extra):
        assert cli.main(["render", "-o", str(tmp_path / name), *size, *extra]) == 0
        return read_image(tmp_path / name)

    plain = render("plain.exr")
    np.testing.assert_allclose(render("bright.exr", "--exposure", "1"), 2 * plain, rtol=1e-6)
    np.testing.assert_allclose(render("soft.exr", "--tonemap", "reinhard"),
                               plain / (1 + plain), rtol=1e-5, atol=1e-7)
    rgba = render("cut.png", "--alpha")
    assert rgba.shape == (16, 24, 4)
    import pyphongcl as pp

    cam = pp.scene.demo_camera(9, 0, 24, 16, 50.0)
    valid = pp.scene.demo_gbuffer(24, 16, camera=cam)[0].valid_mask()
    assert valid.any() and not valid.all()                  # sky at the top
    np.testing.assert_array_equal(rgba[..., 3], valid.astype(np.float32))
    np.testing.assert_array_equal(rgba[..., :3], render("cut3.png"))


def test_settings_materials_reach_the_rasteriser_of_a_textured_mesh(tmp_path):
    """A settings entry for a textured material changes its diffuse colour, which the
    rasteriser multiplies into the texture: rendered with Kd halved, the image is darker."""
    import json

    from test_texture import write_image as write_texture, write_quad_obj

    write_texture(tmp_path / "tex.png", np.full((4, 4, 3), 200, np.uint8))
    obj = write_quad_obj(tmp_path, kd="Kd 1 1 1")
    outs = []
    for kd in (1.0, 0.5):
        cfg = tmp_path / f"s{kd}.json"
        cfg.write_text(json.dumps({"materials": [{"name": "tex", "diffuse": [kd] * 3,
                                                  "specular": [0, 0, 0]}]}))
        out = tmp_path / f"r{kd}.exr"
        assert cli.main(["render", str(obj), "-o", str(out), "--width", "24", "--height", "16",
                         "--config", str(cfg), "-q"]) == 0
        outs.append(np.asarray(__import__("pyphongcl").read_image(str(out)), np.float64))
    bg = outs[0][0, 0, :3]                       # the corner: background
    lit = np.broadcast_to(np.any(np.abs(outs[0][..., :3] - bg) > 1e-6, axis=-1)[..., None],
                          outs[0][..., :3].shape)
    assert lit.any()
    np.testing.assert_allclose(outs[1][..., :3][lit], 0.5 * outs[0][..., :3][lit], rtol=1e-5)


def test_version(capsys):
    import pyphongcl as pp
    from pyphongcl._version import _from_pyproject

    assert isinstance(pp.__version__, str) and pp.__version__[0].isdigit()
    # a source checkout: the version is its pyproject.toml's
    from pathlib import Path
    root = Path(pp.__file__).resolve().parent.parent
    if (root / "pyproject.toml").exists():
        assert pp.__version__ == _from_pyproject(root / "pyproject.toml")
    with pytest.raises(SystemExit) as info:
        cli.main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"pyphongcl {pp.__version__}"


def test_precision_auto_and_tolerance(tmp_path, capsys):
    out = tmp_path / "auto.png"
    assert cli.main(["render", "-o", str(out), "--width", "32", "--height", "16",
                     "--lights", "3", "--precision", "auto", "--tolerance", "0.01"]) == 0
    line = capsys.readouterr().out
    assert "auto: " in line and "(tolerance 0.01)" in line, line
    ran = line.split("auto: ")[1].split(",")[0].split(" ")[0]
    assert ran in ("float64", "float32", "fast"), line
    assert read_image(out).shape == (16, 32, 3)
    # the default tolerance, quiet: nothing printed
    assert cli.main(["render", "-o", str(out), "--width", "32", "--height", "16", "-q",
                     "--precision", "auto"]) == 0
    assert capsys.readouterr().out == ""
    # --tolerance needs auto; and a number > 0
    assert cli.main(["render", "-o", str(out), "--width", "8", "--height", "8",
                     "--precision", "fast", "--tolerance", "0.01"]) == 1
    assert "tolerance: only with precision 'auto'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        cli.main(["render", "--precision", "auto", "--tolerance", "0"])
    assert info.value.code == 2
    assert "--tolerance" in capsys.readouterr().err


def test_shade_precision_auto(tmp_path, capsys):
    import pyphongcl as pp
    from pyphongcl.io import write_gbuffer

    gbuf, _ = pp.scene.demo_gbuffer(24, 16)
    write_gbuffer(tmp_path / "g.exr", gbuf)
    assert cli.main(["shade", str(tmp_path / "g.exr"), "--lights", "4", "-o",
                     str(tmp_path / "s.png"), "--precision", "auto", "--tolerance",
                     "0.002"]) == 0
    assert "auto: " in capsys.readouterr().out


def test_shade_reads_an_index_pass_and_mapped_channels(tmp_path, capsys):
    """A file with user-chosen channel names (--channel) and an index pass: the settings
    file's materials are selected by it (issue 21: auto used to put every pixel on 0); the
    same file without the index and several materials is an error naming material."""
    import json

    import OpenImageIO as oiio

    import pyphongcl as pp

    gbuf, _ = pp.scene.demo_gbuffer(24, 16)
    ids = np.where(gbuf.material_id >= 0, gbuf.material_id % 2, -1)
    planes = {"pp": gbuf.position, "nn": gbuf.normal}
    names, data = [], []
    for prefix, arr in planes.items():
        for c, comp in enumerate("XYZ"):
            names.append(f"{prefix}.{comp}")
            data.append(arr[..., c])
    names.append("mi")
    data.append(np.maximum(ids, 0))
    names.append("dd.Y")
    data.append(np.where(ids < 0, 1e10, 1.0))
    spec = oiio.ImageSpec(24, 16, len(names), "float")
    spec.channelnames = tuple(names)
    path = tmp_path / "aov.exr"
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec)
    assert out.write_image(np.ascontiguousarray(np.stack(data, -1), np.float32))
    out.close()
    mats = [{"diffuse": [0.9, 0.1, 0.1]}, {"diffuse": [0.1, 0.1, 0.9]}]
    lights = [{"type": "point", "position": [0, 3, 2], "intensity": 1.0}]
    (tmp_path / "s.json").write_text(json.dumps({"materials": mats, "lights": lights,
                                                 "camera": {"position": [0, 1, 4],
                                                            "look_at": [0, 0, 0]}}))
    common = ["shade", str(path), "--config", str(tmp_path / "s.json"), "-o",
              str(tmp_path / "o.exr"), "-q", "--channel", "position=pp", "--channel",
              "normal=nn", "--channel", "depth=dd"]
    assert cli.main(common + ["--channel", "material_index=mi"]) == 0, capsys.readouterr().err
    img = read_image(tmp_path / "o.exr")
    fg = ids >= 0
    red = fg & (ids == 0) & (img[..., 0] > 0.05)
    blue = fg & (ids == 1) & (img[..., 2] > 0.05)
    assert red.any() and blue.any()
    assert np.all(img[red][:, 0] > img[red][:, 2]) and np.all(img[blue][:, 2] > img[blue][:, 0])
    assert cli.main(common) == 1
    assert "material: " in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(common + ["--channel", "albedo=x"])


def test_cache_command_shows_and_clears(tmp_path, monkeypatch, capsys):
    """`pyphongcl cache` lists the cache locations under the library's root; --clear empties
    them (here a private root, so the user's caches are not touched)."""
    from pyphongcl import cache, cli

    monkeypatch.setenv(cache.ENV_ROOT, str(tmp_path))
    monkeypatch.setenv("POCL_CACHE_DIR", str(tmp_path / "pocl"))   # as configure() sets it
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))     # pyopencl's invoker file
    pocl = cache.pocl_dir()
    assert pocl == tmp_path / "pocl"
    entry = pocl / "ab" / "cdef0123"   # PoCL's layout: build-hash folders under XX/
    entry.mkdir(parents=True)
    (entry / "program.bc").write_bytes(b"x" * 10)
    assert cli.main(["cache"]) == 0
    shown = capsys.readouterr().out
    assert str(tmp_path) in shown
    assert cli.main(["cache", "--clear"]) == 0
    assert "removed" in capsys.readouterr().out
    assert not (pocl / "ab").exists()
