"""The on-disk kernel caches (pyphongcl/cache.py): a damaged file in any of them costs a rebuild
(exit 0, the clean image, at most one warning line naming what was rebuilt), and a render on a
fresh cache prints nothing on stderr. Every render runs in a subprocess with private cache
directories: PoCL reads its cache directory once, and a bad binary poisons its process."""

import argparse
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pyphongcl import cache, cache_entries, cache_manifest

ROOT = Path(__file__).resolve().parent.parent
#: the smallest render that builds the G-buffer upload, the rsqrt probe and a shading program
RENDER = ["-m", "pyphongcl", "render", "--width", "32", "--height", "24", "--lights", "2"]


def _env(xdg):
    env = {k: v for k, v in os.environ.items()
           if k not in ("POCL_CACHE_DIR", cache.ENV_ROOT, "PYPHONGCL_COMPILER_OUTPUT",
                        "PYOPENCL_COMPILER_OUTPUT")}
    env["XDG_CACHE_HOME"] = str(xdg)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
    return env


#: the same render with pyopencl's own binary cache in use, as on a driver without a cache of
#: its own (pyopencl skips it on PoCL: told here that PoCL has none)
FORCED = ["-c", ("import sys, pyopencl.characterize as c; c.has_src_build_cache = lambda d: False;"
                 " from pyphongcl.cli import main; sys.exit(main(sys.argv[1:]))"), *RENDER[2:]]


def _render(xdg, out, forced=False):
    return subprocess.run([sys.executable, *(FORCED if forced else RENDER), "-o", str(out)],
                          env=_env(xdg), cwd=ROOT, capture_output=True, text=True, timeout=300,
                          check=False)


def _manifest(xdg, of="pocl"):
    records, found = {}, False
    for path in (xdg / "pyphongcl").glob("manifest-*/??.json"):
        body = json.loads(path.read_text())["body"]
        if Path(body["pocl_dir"]).name == of:
            records.update(body["records"])
            found = True
    if not found:
        raise AssertionError(f"no manifest for {of}")
    return records


def _good(base, forced=False):
    work, pristine = base / "work", base / "pristine"
    run = _render(work / "xdg", base / "clean.png", forced)
    assert run.returncode == 0, run.stderr
    # issue 21: a first run on a fresh cache prints its result and nothing else
    assert run.stderr == "", run.stderr
    shutil.copytree(work, pristine)
    return work, pristine, (base / "clean.png").read_bytes(), forced


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A cache filled by one render on a fresh cache (kept as a pristine copy) and its image."""
    return _good(tmp_path_factory.mktemp("cache"))


@pytest.fixture(scope="module")
def good_pyopencl(tmp_path_factory):
    """The same with pyopencl's binary cache in use."""
    return _good(tmp_path_factory.mktemp("cache-pyopencl"), forced=True)


def _restore(good):
    # the damaged copy lives at the pristine run's path: the manifest is kept per PoCL directory
    work, pristine = good[:2]
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(pristine, work)
    return work / "xdg"


def _damage(path, how):
    data = path.read_bytes()
    if how == "half":
        path.write_bytes(data[:len(data) // 2])
    elif how == "random":
        path.write_bytes(os.urandom(len(data)))
    else:
        path.write_bytes(b"")


def _check(good, xdg, tmp_path, names=()):
    run = _render(xdg, tmp_path / "x.png", good[3])
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "x.png").read_bytes() == good[2]
    lines = run.stderr.splitlines()
    assert len(lines) <= 1, run.stderr
    for name in names:
        assert lines and name in lines[0], run.stderr
    return lines


def test_a_warm_cache_loads_quietly(good, tmp_path):
    xdg = _restore(good)
    before = _manifest(xdg)
    assert {r["label"] for r in before.values()} >= {"kernels/gbuffer.cl", "kernels/phong.cl"}
    assert _check(good, xdg, tmp_path) == []
    # nothing rebuilt: the same entries, tags and files
    assert _manifest(xdg) == before


@pytest.mark.parametrize("how, which", [("half", None), ("random", ".so"),
                                        ("empty", "program.bc")])
def test_a_damaged_pocl_entry_is_rebuilt(good, tmp_path, how, which):
    xdg = _restore(good)
    rec = next(r for r in _manifest(xdg).values() if r["label"] == "kernels/gbuffer.cl")
    entry = xdg / "pyphongcl" / "pocl" / rec["entry"]
    files = [p for p in entry.rglob("*") if p.is_file() and p.name != "last_accessed"
             and (which is None or p.name.endswith(which))]
    assert files
    for p in files:
        _damage(p, how)
    _check(good, xdg, tmp_path, names=["kernels/gbuffer.cl", "rebuilt"])
    again = next(r for r in _manifest(xdg).values() if r["label"] == "kernels/gbuffer.cl")
    assert again["tag"] != rec["tag"]


def test_pyopencl_binary_cache_is_checked(good_pyopencl, tmp_path):
    """Where pyopencl keeps the binaries itself: a warm run loads them, a damaged one (pyopencl
    alone segfaults on a truncated binary and raises on a garbled info file) is rebuilt."""
    xdg = _restore(good_pyopencl)
    before = _manifest(xdg, of="pyopencl")
    entries = {r["label"]: xdg / "pyphongcl" / "pyopencl" / r["entry"] for r in before.values()}
    stamps = {p: p.stat().st_mtime_ns for d in entries.values() for p in d.iterdir()}
    assert _check(good_pyopencl, xdg, tmp_path) == []
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps      # loaded, not rebuilt
    for name, how in (("binary", "half"), ("info", "random")):
        xdg = _restore(good_pyopencl)
        _damage(entries["kernels/gbuffer.cl"] / name, how)   # the same path after _restore
        _check(good_pyopencl, xdg, tmp_path, names=["pyopencl", "kernels/gbuffer.cl", "rebuilt"])


@pytest.mark.parametrize("how", ["half", "random", "empty"])
def test_a_damaged_invoker_cache_is_rebuilt(good, tmp_path, how):
    xdg = _restore(good)
    (db,) = (xdg / "pytools").glob("*pyopencl-invoker-cache*.sqlite")
    _damage(db, how)
    # an empty file is a valid empty sqlite database: nothing to repair, nothing to say
    lines = _check(good, xdg, tmp_path, names=[] if how == "empty" else ["invoker", "rebuilt"])
    assert how != "empty" or lines == []


def test_every_cache_damaged_at_once(good, tmp_path):
    """Every file of every cache truncated to half (the manifest too): one warning, one
    rebuild of everything."""
    xdg = _restore(good)
    for p in xdg.rglob("*"):
        if p.is_file() and not p.name.endswith(".lock"):
            _damage(p, "half")
    _check(good, xdg, tmp_path, names=["rebuild"])


def _keys_in_two_shards():
    keys = [f"k{i}" for i in range(40)]
    a = keys[0]
    b = next(k for k in keys if cache_manifest.shard_of(k) != cache_manifest.shard_of(a))
    return a, b


def _rec(tag):
    return {"tag": tag, "entry": "AA/B", "label": "x", "files": {}}


def test_manifest_checks_its_own_hash(tmp_path, monkeypatch):
    """Each shard carries its hash: a damaged one is discarded, the others stay."""
    monkeypatch.setenv(cache.ENV_ROOT, str(tmp_path / "root"))
    a, b = _keys_in_two_shards()
    kc = cache.KernelCache(tmp_path / "pocl")
    kc.manifest.write({a: _rec("t"), b: _rec("t")})
    assert cache.KernelCache(tmp_path / "pocl").manifest.all() == {a: _rec("t"), b: _rec("t")}
    shard = kc.path / f"{cache_manifest.shard_of(a)}.json"
    shard.write_text(shard.read_text().replace('"t"', '"u"'))
    assert cache.KernelCache(tmp_path / "pocl").manifest.all() == {b: _rec("t")}


def test_a_record_is_read_from_its_shard_alone(tmp_path, monkeypatch):
    """What a first frame gains: finding one program's record reads one shard, whatever the
    number of programs recorded."""
    monkeypatch.setenv(cache.ENV_ROOT, str(tmp_path / "root"))
    records = {f"k{i}": _rec(str(i)) for i in range(2000)}
    cache.KernelCache(tmp_path / "pocl").manifest.write(records)
    fresh = cache.KernelCache(tmp_path / "pocl").manifest
    assert fresh.get("k7") == _rec("7") and list(fresh.shards) == [cache_manifest.shard_of("k7")]
    assert len(list(fresh.path.glob("??.json"))) == 256 and fresh.all() == records


@pytest.mark.parametrize("order", ["head first", "hash last"])
def test_a_single_file_manifest_is_moved_into_shards(tmp_path, monkeypatch, order):
    """An older pyphongcl's one-file manifest (either key order) is read, checked, moved into
    the shards and removed: its programs stay warm."""
    import hashlib
    monkeypatch.setenv(cache.ENV_ROOT, str(tmp_path / "root"))
    a, b = _keys_in_two_shards()
    kc = cache.KernelCache(tmp_path / "pocl")
    records = {a: _rec("t"), b: _rec("s")}
    body = {"pocl_dir": str(kc.dir), "records": records}
    text = json.dumps(body, sort_keys=True)
    digest = hashlib.sha1(text.encode()).hexdigest()
    single = kc.manifest.single_file
    single.parent.mkdir(parents=True, exist_ok=True)
    single.write_text(f'{{"version": 1, "sha1": "{digest}", "body": {text}}}'
                      if order == "head first" else
                      json.dumps({"version": 1, "body": body, "sha1": digest}))
    # a record another process already wrote in the shards is the newer one: it stays
    cache.KernelCache(tmp_path / "pocl").manifest._merge({a: _rec("new")})
    assert kc.manifest.get(b) == _rec("s") and not single.exists()
    assert cache.KernelCache(tmp_path / "pocl").manifest.all() == {a: _rec("new"), b: _rec("s")}
    # a damaged one is dropped (its programs rebuild), said once
    single.write_text(single.read_text().replace('"t"', '"u"') if single.exists() else "{")
    fresh = cache.KernelCache(tmp_path / "pocl")
    assert fresh.manifest.get(a) == _rec("new") and not single.exists()


def _pyopencl_folder(directory, name):
    (directory / name).mkdir(parents=True)
    (directory / name / "binary").write_bytes(b"x" * 100)
    (directory / name / "info").write_bytes(b"y" * 10)


def test_a_folder_another_process_recorded_stays(tmp_path, monkeypatch):
    """Two processes on one pyopencl cache (test workers): a folder the other one wrote and
    recorded after this one read the manifest is loaded, not taken for a killed process's
    unrecorded one and removed (what failed a CI run's rusticl tests)."""
    monkeypatch.setenv(cache.ENV_ROOT, str(tmp_path / "root"))
    mine, other = cache.KernelCache(tmp_path / "cl"), cache.KernelCache(tmp_path / "cl")
    assert mine.manifest.get("e1") is None   # read before the other process records it
    _pyopencl_folder(tmp_path / "cl", "e1")
    other.record_entry("e1", "kernels/x.cl")
    assert mine.check_entry("e1", "kernels/x.cl") is True
    assert (tmp_path / "cl" / "e1" / "binary").exists()
    # one nobody recorded is still removed
    _pyopencl_folder(tmp_path / "cl", "e2")
    assert mine.check_entry("e2", "kernels/x.cl") is False
    assert not (tmp_path / "cl" / "e2").exists()


def test_a_folder_that_vanishes_while_recorded_is_not_recorded(tmp_path, monkeypatch):
    monkeypatch.setenv(cache.ENV_ROOT, str(tmp_path / "root"))
    kc = cache.KernelCache(tmp_path / "cl")
    _pyopencl_folder(tmp_path / "cl", "e1")
    files = cache_entries._files
    # listed, then gone before it is read: another process removed the folder meanwhile
    monkeypatch.setattr(cache_entries, "_files",
                        lambda entry: dict(files(entry), gone=(5, 0)))
    kc.record_entry("e1", "kernels/x.cl")
    assert cache.KernelCache(tmp_path / "cl").manifest.all() == {} and kc.used == {}


def test_entry_lock_holds_off_another_holder(tmp_path, monkeypatch):
    import fcntl
    monkeypatch.setenv(cache.ENV_ROOT, str(tmp_path / "root"))
    kc = cache.KernelCache(tmp_path / "cl")
    with kc.entry_lock("e1"):
        (path,) = (tmp_path / "root" / "locks").glob("*.lock")
        with open(path, "a") as other:
            with pytest.raises(BlockingIOError):
                fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
    with open(path, "a") as other:
        fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)   # released


def test_elf_check(tmp_path):
    so = tmp_path / "x.so"
    so.write_bytes(Path(sys.executable).resolve().read_bytes())
    assert cache._elf_ok(so)
    _damage(so, "half")
    assert not cache._elf_ok(so)
    so.write_bytes(b"")
    assert not cache._elf_ok(so)


def test_cache_command_shows_and_clears(tmp_path, monkeypatch):
    monkeypatch.setenv(cache.ENV_ROOT, str(tmp_path / "root"))
    monkeypatch.setenv("POCL_CACHE_DIR", str(tmp_path / "root" / "pocl"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    (tmp_path / "root" / "pocl" / "AA").mkdir(parents=True)
    (tmp_path / "root" / "pocl" / "AA" / "f").write_bytes(b"x" * 1000)
    parser = argparse.ArgumentParser()
    cache.add_cli(parser.add_subparsers(dest="command"))
    out = io.StringIO()
    assert cache.run_cli(parser.parse_args(["cache"]), out=out) == 0
    text = out.getvalue()
    assert str(tmp_path / "root" / "pocl") in text and "PoCL kernels" in text
    (tmp_path / "root" / "libclc-19").mkdir()        # bench.registers' download: kept
    (tmp_path / "root" / "manifest-x.json").write_text("{}")
    out = io.StringIO()
    assert cache.run_cli(parser.parse_args(["cache", "--clear"]), out=out) == 0
    assert sorted(p.name for p in (tmp_path / "root").iterdir()) == ["libclc-19", "pocl"]
    assert list((tmp_path / "root" / "pocl").iterdir()) == []
    assert "removed 2 cache entries" in out.getvalue()


def test_a_failed_build_carries_the_compiler_log(shader):
    from pyphongcl import _cl, spec

    bad = spec.ProgramSpec("broken.cl", text="__kernel void f(__global int *x) { x[0] = y; }")
    with pytest.raises(RuntimeError, match="undeclared identifier 'y'"):
        _cl.program(shader.context, bad)


def test_compiler_output_on_request(shader, monkeypatch, caplog):
    from pyphongcl import _cl, spec

    text = "#warning pyphongcl-test-warning\n__kernel void f(__global int *x) { x[0] = 1; }"
    with caplog.at_level("DEBUG", logger="pyphongcl.build"):
        _cl.program(shader.context, spec.ProgramSpec("quiet.cl", text=text))
        assert "pyphongcl-test-warning" not in caplog.text      # -w: no warnings at all
        monkeypatch.setenv(_cl.ENV_COMPILER_OUTPUT, "1")
        _cl.program(shader.context, spec.ProgramSpec("loud.cl", text=text))
    assert any(r.levelname == "WARNING" and "pyphongcl-test-warning" in r.getMessage()
               for r in caplog.records)


def test_build_listeners_hear_cold_and_warm_builds(shader):
    import pyopencl as cl

    from pyphongcl import _cl, spec

    heard = []
    # a kernel name no other build uses: other processes may build into the same cache now
    name = f"listened_{os.getpid()}_{os.urandom(6).hex()}"
    s = spec.ProgramSpec("listened.cl",
                         text=f"__kernel void {name}(__global int *x) {{ x[0] = 1; }}")

    def listener(label, cold):
        heard.append((label, cold))

    _cl.add_build_listener(listener)
    try:
        _cl.program(shader.context, s)
        other = cl.Context([shader.device])
        _cl.program(other, s)   # another context: loads the entry the first build wrote
    finally:
        _cl.remove_build_listener(listener)
    assert heard == [("kernels/listened.cl", True), ("kernels/listened.cl", False)]


def test_pocl_dir_is_moved_only_before_pyopencl_is_imported(tmp_path):
    code = "import os, {}; print(os.environ.get('POCL_CACHE_DIR'))"
    for first, expected in (("pyphongcl", str(tmp_path / "xdg" / "pyphongcl" / "pocl")),
                            ("pyopencl, pyphongcl", "None")):
        run = subprocess.run([sys.executable, "-c", code.format(first)],
                             env=_env(tmp_path / "xdg"), capture_output=True, text=True,
                             timeout=120, cwd=ROOT, check=False)
        assert run.returncode == 0, run.stderr
        assert run.stdout.strip() == expected


#: a render run in-process that prints how each program was made (build listeners, how=True)
HEARD = ["-c", ("import json, sys; from pyphongcl import _cl; heard = [];"
                " _cl.add_build_listener(lambda *a: heard.append(a), how=True);"
                " from pyphongcl.cli import main; status = main(sys.argv[1:]);"
                " print('HEARD', json.dumps(heard)); sys.exit(status)"), *RENDER[2:]]


def _heard(xdg, out):
    run = subprocess.run([sys.executable, *HEARD, "-o", str(out)], env=_env(xdg), cwd=ROOT,
                         capture_output=True, text=True, timeout=300, check=False)
    assert run.returncode == 0, run.stderr
    line = next(s for s in run.stdout.splitlines() if s.startswith("HEARD "))
    return run, json.loads(line[len("HEARD "):])


def test_a_warm_process_builds_nothing_from_source(good, tmp_path):
    """Issue 20: a second process on a warm cache creates every program from its saved binary
    (PoCL is given no source to preprocess), with the same image and manifest."""
    xdg = _restore(good)
    before = _manifest(xdg)
    assert all("binary" in r for r in before.values()), before
    run, heard = _heard(xdg, tmp_path / "x.png")
    assert run.stderr == "", run.stderr
    assert (tmp_path / "x.png").read_bytes() == good[2]
    assert heard and all(how == "binary" and cold is False for _, cold, how in heard), heard
    assert {label for label, _, _ in heard} >= {"kernels/gbuffer.cl", "kernels/phong.cl"}
    assert _manifest(xdg) == before


@pytest.mark.parametrize("how", ["half", "random", "empty"])
def test_a_damaged_saved_binary_is_rebuilt(good, tmp_path, how):
    xdg = _restore(good)
    bins = sorted((xdg / "pyphongcl" / "binaries").rglob("*.bin"))
    assert bins
    for p in bins:
        _damage(p, how)
    _check(good, xdg, tmp_path, names=["saved binary", "rebuilt"])
    # built from the source (PoCL's entries load), the binaries saved again: the next is warm
    run, heard = _heard(xdg, tmp_path / "y.png")
    assert run.stderr == "" and all(h == "binary" for _, _, h in heard), (run.stderr, heard)
