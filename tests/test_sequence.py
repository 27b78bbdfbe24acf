"""Frame sequences on Dask (pyphongcl.sequence): output identical to a one-process render,
--resume, a worker killed mid-run, shade-many over G-buffer files, and bad arguments."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

import distributed

import pyphongcl as pp  # noqa: E402
from pyphongcl import cli, sequence as sq  # noqa: E402
from pyphongcl.frame import gbuffer_lights  # noqa: E402
from pyphongcl.io import read_image, write_gbuffer, write_image  # noqa: E402
from pyphongcl.scene import Camera, demo_gbuffer, demo_lights, demo_materials  # noqa: E402

W, H = 48, 32


def _parser():
    parser = argparse.ArgumentParser(prog="pyphongcl")
    cli.register_cli(parser.add_subparsers(dest="command", required=True))
    return parser


def _cli(argv):
    args = _parser().parse_args(argv)
    return args.func(args)


@pytest.fixture(scope="module")
def cluster():
    c = sq.start_cluster(workers=2, pocl_threads=1)
    yield c
    c.close()


@pytest.fixture(scope="module")
def client(cluster):
    with distributed.Client(cluster) as c:
        yield c


def _frames(directory):
    return sorted(p.name for p in directory.iterdir())


def _direct_demo(shader, cam, path, lights=None):
    """The demo frame as pyphongcl render makes it, in this process: the reference."""
    gbuf, _ = demo_gbuffer(cam.width, cam.height, 9, 0, camera=cam)
    img = shader.shade(gbuf, demo_materials(), demo_lights(16, 0) if lights is None else lights,
                       ambient_light=(0.25,) * 3, model="blinn-phong", precision="float32",
                       background=(0.05, 0.06, 0.09))
    write_image(path, img)
    return path.read_bytes()


@pytest.mark.parametrize("code", [
    # import pyphongcl: no Dask, no sequence package; the sequence package: still no Dask
    "import sys, pyphongcl; bad = [m for m in ('dask', 'distributed', 'pyphongcl.sequence') "
    "if m in sys.modules]; assert not bad, bad; "
    "import pyphongcl.sequence; assert 'distributed' not in sys.modules",
    # every command builds every subcommand's parser: render-sequence's must not cost a
    # single-frame command the sequence package's imports (a first frame's time)
    "import sys, pyphongcl.cli as c; c.build_parser(); "
    "bad = [m for m in sys.modules if m.startswith('pyphongcl.sequence')]; assert not bad, bad",
], ids=["import pyphongcl", "the command parser"])
def test_imports_stay_lazy(code):
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr


def test_demo_orbit_starts_at_default_view():
    cams = sq.demo_orbit(8, W, H)
    _, default = demo_gbuffer(W, H)
    np.testing.assert_allclose(cams[0].position, default.position, atol=1e-12)
    np.testing.assert_allclose(cams[4].look_at, default.look_at)
    # half way round: mirrored through the vertical axis at look_at
    off0, off4 = cams[0].position - default.look_at, cams[4].position - default.look_at
    np.testing.assert_allclose(off4, [-off0[0], off0[1], -off0[2]], atol=1e-12)


def test_sequence_identical_to_one_process_render(tmp_path, client, shader):
    res = sq.render_sequence(out=tmp_path / "dask", frames=6, width=W, height=H, client=client,
                             progress=False)
    assert res.ok and res.rendered == 6 and res.total == 6, res.summary()
    assert sum(res.per_worker.values()) == 6 and res.fps > 0
    serial = sq.render_sequence(out=tmp_path / "serial", frames=6, width=W, height=H,
                                workers=0, progress=False)
    assert serial.ok and serial.per_worker == {"local": 6}
    names = [f"frame_{i:04d}.png" for i in range(6)]
    assert _frames(tmp_path / "dask") == names == _frames(tmp_path / "serial")
    cams = sq.demo_orbit(6, W, H)
    for i, name in enumerate(names):
        ref = _direct_demo(shader, cams[i], tmp_path / f"ref{i}.png")
        assert (tmp_path / "dask" / name).read_bytes() == ref, name
        assert (tmp_path / "serial" / name).read_bytes() == ref, name
    # the camera moves: frames differ
    first, half_way = (tmp_path / "dask" / names[0]), (tmp_path / "dask" / names[3])
    assert first.read_bytes() != half_way.read_bytes()
    # one Shader per worker process, reused for all its frames (also across runs)
    builds = client.run(lambda: __import__("pyphongcl.sequence").sequence.shader_builds)
    assert set(builds.values()) == {1}, builds
    units = {m["compute_units"] for m in res.frames.values()}
    assert units == {1}  # POCL_MAX_PTHREAD_COUNT=1 reached the workers' PoCL


def test_frame_0_is_pyphongcl_render(tmp_path):
    """The orbit starts at `pyphongcl render`'s view: same image, same bytes."""
    from pyphongcl import cli

    assert cli.main(["render", "-o", str(tmp_path / "render.png"), "--width", str(W),
                     "--height", str(H), "-q"]) == 0
    assert _cli(["render-sequence", "--frames", "3", "--width", str(W), "--height", str(H),
                 "--out", str(tmp_path / "seq"), "--workers", "0", "-q"]) == 0
    assert (tmp_path / "seq" / "frame_0000.png").read_bytes() == \
        (tmp_path / "render.png").read_bytes()


def test_mesh_frame_0_is_pyphongcl_render(tmp_path):
    """A mesh file: frame 0 of render-sequence is `pyphongcl render SCENE`'s image, lights
    (--lights N over its bounding box), materials and options included."""
    from pyphongcl import cli

    (tmp_path / "m.mtl").write_text("newmtl red\nKd 0.8 0.1 0.1\nKs 0.5 0.5 0.5\nNs 20\n")
    (tmp_path / "m.obj").write_text(
        "mtllib m.mtl\nv -2 0 -2\nv 2 0 -2\nv 2 0 2\nv -2 0 2\nv 0 1.5 0\nvn 0 1 0\n"
        "usemtl red\nf 1//1 3//1 2//1\nf 1//1 4//1 3//1\nf 1//1 3//1 5//1\n")
    opts = ["--width", str(W), "--height", str(H), "--lights", "5", "--seed", "4",
            "--ambient", "0.1", "--model", "phong", "-q"]
    assert cli.main(["render", str(tmp_path / "m.obj"), "-o", str(tmp_path / "r.png"),
                     *opts]) == 0
    assert _cli(["render-sequence", str(tmp_path / "m.obj"), "--frames", "2", "--out",
                 str(tmp_path / "seq"), "--workers", "0", *opts]) == 0
    assert (tmp_path / "seq" / "frame_0000.png").read_bytes() == \
        (tmp_path / "r.png").read_bytes()


def test_resume_skips_complete_frames(tmp_path, client):
    out = tmp_path / "frames"
    first = sq.render_sequence(out=out, frames=6, width=W, height=H, client=client,
                               progress=False)
    assert first.ok
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    for name in ("frame_0002.png", "frame_0004.png"):
        (out / name).unlink()
    # a stale temporary of a killed writer, and mtimes far in the past
    (out / ".frame_0002.png.tmp99999.png").write_bytes(b"trunc")
    stamp = 1_000_000_000
    for p in out.glob("frame_*.png"):
        os.utime(p, ns=(stamp * 10**9, stamp * 10**9))
    mtimes = {p.name: p.stat().st_mtime_ns for p in out.glob("frame_*.png")}
    res = sq.render_sequence(out=out, frames=6, width=W, height=H, client=client,
                             progress=False, resume=True)
    assert res.ok and res.skipped == 4 and res.rendered == 2, res.summary()
    assert sorted(res.frames) == [2, 4]
    for name, mtime in mtimes.items():
        assert (out / name).stat().st_mtime_ns == mtime, f"{name} was rewritten"
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # temp file removed too
    # nothing left to do
    again = sq.render_sequence(out=out, frames=6, width=W, height=H, client=client,
                               progress=False, resume=True)
    assert again.ok and again.skipped == 6 and again.rendered == 0


def test_killed_worker_loses_no_frame(tmp_path):
    """A worker process SIGKILLed mid-run: its frames are rerun on the other worker (or its
    restarted replacement); every frame present and byte-identical to a serial render."""
    kw = dict(frames=16, width=320, height=200, lights=256, progress=False)
    with sq.start_cluster(workers=2, pocl_threads=1) as cluster, \
            distributed.Client(cluster) as client:
        pids = client.run(os.getpid)
        killed = {}

        def kill_one(meta):
            if killed:
                return
            busy = {w: keys for w, keys in client.processing().items() if keys and w in pids}
            if not busy:
                return  # try again after the next frame
            victim = next((w for w in busy if w != meta["worker"]), None) or next(iter(busy))
            killed.update(worker=victim, keys=list(busy[victim]))
            os.kill(pids[victim], signal.SIGKILL)

        res = sq.render_sequence(out=tmp_path / "dask", client=client, on_frame=kill_one, **kw)
    assert killed, "no worker was busy: frames too fast to kill one mid-run"
    assert res.ok and res.rendered == 16, res.summary()
    # the frames the victim held were finished by someone else
    lost = [int(k.split("-")[2]) for k in killed["keys"]]
    assert lost and all(res.frames[i]["worker"] != killed["worker"] for i in lost), (killed, res)
    serial = sq.render_sequence(out=tmp_path / "serial", workers=0, **kw)
    assert serial.ok
    names = _frames(tmp_path / "serial")
    assert len(names) == 16 and _frames(tmp_path / "dask") == names  # no temp files left
    for name in names:
        assert (tmp_path / "dask" / name).read_bytes() == \
            (tmp_path / "serial" / name).read_bytes(), name


def test_path_file_cameras_and_lights_via_scheduler(tmp_path, cluster, shader, capsys):
    cam = {"position": [1.0, 2.5, 4.0], "look_at": [0.0, 0.3, -2.0], "fov_y": 40}
    lights = [{"type": "point", "position": [1, 4, 0], "intensity": [0.8, 0.7, 0.6]}]
    path = tmp_path / "path.json"
    path.write_text(json.dumps({"frames": [{"camera": cam}, {"camera": cam, "lights": lights},
                                           {}]}))
    out = tmp_path / "out"
    rc = _cli(["render-sequence", "--path", str(path), "--out", str(out), "--width", str(W),
               "--height", str(H), "--scheduler", cluster.scheduler_address])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "3 frame(s) rendered" in captured.out and "frames/s" in captured.out
    assert _frames(out) == ["frame_0000.png", "frame_0001.png", "frame_0002.png"]
    c = Camera(cam["position"], cam["look_at"], fov_y=40, width=W, height=H)
    _, d = demo_gbuffer(W, H)  # frames without a camera: the demo's fixed view
    own = [pp.PointLights([(1, 4, 0)], [(0.8, 0.7, 0.6)])]
    for i, (camera, lts) in enumerate([(c, None), (c, own), (d, None)]):
        ref = _direct_demo(shader, camera, tmp_path / f"ref{i}.png", lts)
        assert (out / f"frame_{i:04d}.png").read_bytes() == ref, i


def test_shade_many_gbuffer_files(tmp_path, client, shader):
    from pyphongcl import io
    files = []
    for i, cam in enumerate(sq.demo_orbit(3, W, H)):
        gbuf, _ = demo_gbuffer(W, H, camera=cam)
        files.append(io.write_gbuffer(tmp_path / f"g{i}.exr", gbuf))
    settings = {"materials": demo_materials(), "lights": demo_lights(16, 0)}
    res = sq.shade_many(files, out=tmp_path / "out", client=client, progress=False,
                        format="exr", config=settings)
    assert res.ok and res.rendered == 3, res.summary()
    for i, f in enumerate(files):
        ref = shader.shade(io.read_gbuffer(f), demo_materials(), demo_lights(16, 0),
                           ambient_light=(0.25,) * 3, model="blinn-phong",
                           background=(0.05, 0.06, 0.09))
        got = read_image(tmp_path / "out" / f"frame_{i:04d}.exr")
        np.testing.assert_array_equal(got, ref)
    # the CLI, an embedded one-worker cluster, names from the inputs, a failing file
    bad = tmp_path / "bad.exr"
    bad.write_text("not an EXR file")
    mats = [{"ambient": [float(v) for v in m.ambient], "diffuse": [float(v) for v in m.diffuse],
             "specular": [float(v) for v in m.specular], "shininess": m.shininess}
            for m in demo_materials()]
    (tmp_path / "settings.json").write_text(json.dumps({"materials": mats}))
    rc = _cli(["shade-many", *map(str, files), str(bad), "--out", str(tmp_path / "cli"),
               "--config", str(tmp_path / "settings.json"), "--lights", "16",
               "--workers", "1", "--names", "stem", "--retries", "0", "-q"])
    assert rc == 1  # bad.exr failed ...
    assert _frames(tmp_path / "cli") == ["g0.png", "g1.png", "g2.png"]  # ... the rest did not
    for i, f in enumerate(files):  # --lights 16: scattered over each file's G-buffer
        gbuf = io.read_gbuffer(f)
        ref = shader.shade(gbuf, demo_materials(), gbuffer_lights(gbuf, 16, 0),
                           ambient_light=(0.25,) * 3, model="blinn-phong",
                           background=(0.05, 0.06, 0.09))
        assert (tmp_path / "cli" / f"g{i}.png").read_bytes() == \
            write_image(tmp_path / f"ref{i}.png", ref).read_bytes(), i
    res = sq.shade_many([*files, bad], out=tmp_path / "api", workers=0, progress=False,
                        retries=0, config=settings)
    assert sorted(res.failed) == [3] and "bad.exr" in res.failed[3] and res.rendered == 3
    assert "FAILED frame 3" in res.summary()


def test_shade_many_lights_n_as_shade(tmp_path):
    """--lights N lights a file in shade-many as in `pyphongcl shade FILE --lights N`: N
    lights scattered over that file's G-buffer (shade-many used to put the demo's N lights,
    placed for the demo, over every file whatever its scene)."""
    from pyphongcl import cli

    files = []
    for i, scale in enumerate((1.0, 20.0)):  # the demo, and the demo 20x larger
        gbuf, _ = demo_gbuffer(W, H)
        gbuf = pp.GBuffer(position=gbuf.position * scale, normal=gbuf.normal,
                          camera_position=gbuf.camera_position * scale,
                          material_id=np.minimum(gbuf.material_id, 0))
        files.append(write_gbuffer(tmp_path / f"g{i}.exr", gbuf))
    (tmp_path / "s.json").write_text(json.dumps({"materials": [{"diffuse": 0.6,
                                                                  "specular": 0.3}]}))
    common = ["--lights", "8", "--seed", "3", "--config", str(tmp_path / "s.json"), "-q"]
    assert _cli(["shade-many", *map(str, files), "--out", str(tmp_path / "many"),
                 "--workers", "0", *common]) == 0
    for i, f in enumerate(files):
        ref = tmp_path / f"shade{i}.png"
        assert cli.main(["shade", str(f), "-o", str(ref), *common]) == 0
        assert (tmp_path / "many" / f"frame_{i:04d}.png").read_bytes() == ref.read_bytes(), i
        assert read_image(ref).std() > 0.02  # lit, not a flat ambient image


def test_mesh_scene_orbit(tmp_path):
    from pyphongcl.meshes import MeshScene

    quad = np.array([[[-2, 0, -2], [-2, 0, 2], [2, 0, 2]], [[-2, 0, -2], [2, 0, 2], [2, 0, -2]],
                     [[-0.5, 0, 0], [0.5, 0, 0], [0, 1, 0]]], float)
    normals = np.tile(np.array([0.0, 1.0, 0.0]), (3, 3, 1))
    normals[2] = (0.0, 0.0, 1.0)
    mesh = MeshScene(quad, normals, np.array([0, 0, 1]),
                     [pp.Material(diffuse=(0.6, 0.6, 0.6)),
                      pp.Material(diffuse=(0.8, 0.2, 0.1), specular=(0.5,) * 3)])
    res = sq.render_sequence(mesh, out=tmp_path, frames=3, width=W, height=H, workers=0,
                             progress=False)
    assert res.ok and res.rendered == 3, res.summary()
    imgs = [read_image(tmp_path / f"frame_{i:04d}.png") for i in range(3)]
    assert all(im.shape == (H, W, 3) and im.std() > 0.01 for im in imgs)
    assert not np.array_equal(imgs[0], imgs[1])


def test_bad_path_files(tmp_path):
    def write(obj):
        p = tmp_path / "p.json"
        p.write_text(json.dumps(obj))
        return p

    from pyphongcl.config import ConfigError

    cases = [({"frames": [], "fps": 24}, "'fps'"), ({"frames": []}, "non-empty"),
             ({"frames": [{"camera": {"position": [0, 1, 2], "look_at": [0, 0, 0]},
                           "exposure": 1}]}, "frames[0]: unknown key(s) 'exposure'"),
             ({"frames": [{}, {"camera": {"position": [0, 1, 2]}}]}, "frames[1].camera.look_at"),
             ({"frames": [{"lights": [{"type": "area"}]}]}, "frames[0].lights[0].type"),
             ({"frames": [{"lights": [{"type": "spot"}]}]}, "frames[0].lights[0].position: required")]
    for obj, message in cases:
        with pytest.raises(ConfigError, match=None) as info:
            sq.load_path(write(obj), W, H)
        assert message in str(info.value) and "p.json" in str(info.value), str(info.value)
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(ConfigError, match="not valid JSON"):
        sq.load_path(tmp_path / "broken.json", W, H)


def test_bad_command_lines(tmp_path, capsys):
    out = str(tmp_path / "o")
    for argv in (["render-sequence", "--out", out, "--workers", "-1"],
                 ["render-sequence", "--out", out, "--frames", "0"],
                 ["render-sequence", "--out", out, "--workers", "2", "--scheduler", "tcp://x:1"],
                 ["render-sequence", "--frames", "3"],  # no --out
                 ["shade-many", "--out", out],  # no files
                 ["render-sequence", "--out", out, "--format", "jpg"]):
        with pytest.raises(SystemExit) as info:
            _cli(argv)
        assert info.value.code == 2, argv
    capsys.readouterr()
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"frames": [{"lights": []}], "fps": 24}))
    assert _cli(["render-sequence", "--out", out, "--path", str(path), "--workers", "0"]) == 1
    assert "unknown key(s) 'fps'" in capsys.readouterr().err
    path.write_text(json.dumps({"frames": [{}, {}]}))
    assert _cli(["render-sequence", "--out", out, "--path", str(path), "--frames", "3",
                 "--workers", "0"]) == 1
    assert "has 2" in capsys.readouterr().err
    assert _cli(["shade-many", str(tmp_path / "missing.exr"), "--out", out]) == 1
    assert "missing.exr" in capsys.readouterr().err
    (tmp_path / "g.exr").write_bytes(b"x")
    assert _cli(["shade-many", str(tmp_path / "g.exr"), "--out", out, "--workers", "0"]) == 1
    assert "needs lights" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert _cli(["render-sequence", "--out", str(tmp_path / "file"), "--workers", "0"]) == 1
    assert "not a directory" in capsys.readouterr().err
    assert _cli(["render-sequence", "--out", out, "--scheduler", "tcp://127.0.0.1:1",
                 "--pocl-threads", "1"]) == 1
    assert "--pocl-threads" in capsys.readouterr().err
    with pytest.raises(ValueError, match="not both"):
        sq.run_job(sq.sequence_job(out=out, frames=1), client=object(), scheduler="tcp://x:1")


def test_unreachable_scheduler(tmp_path):
    job = sq.sequence_job(out=tmp_path, frames=1, width=W, height=H)
    with pytest.raises(OSError):
        sq.run_job(job, scheduler="tcp://127.0.0.1:1", progress=False, connect_timeout=1)
