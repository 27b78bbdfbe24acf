"""bench.registers: the gpu export compiled by clang-19's AMDGPU backend (resource-usage
remarks) and its NVPTX backend + NVIDIA's ptxas (ptxas -v), parsed into a table; exit 0 on the
raster kernels and a float32 shade variant held to 4 waves (AMD) and 32 warps (sm_90), 1 on a
file that does not compile or a held kernel below the occupancy asked. Skipped where clang-19
is absent or the libclc-19 bitcode or ptxas cannot be had (no network)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pyphongcl import export

try:
    from bench import registers             # a source checkout or editable install
except ImportError:
    from pyphongcl.bench import registers   # the installed wheel ships bench/ inside


ROOT = Path(__file__).resolve().parents[1]
GPUS = ("gfx906", "gfx1030", "sm_90")
ROW = re.compile(r"^(?P<file>\S+)\s+(?P<gpu>gfx\w+|sm_\d+)\s+(?P<kernel>\w+)\s+(?P<vgprs>\d+)\s+"
                 r"(?P<spilled>\d+)\s+(?P<scratch>\d+)\s+(?P<occupancy>\d+|-)"
                 r"(?:\s+(?P<check>.*))?$")


@pytest.fixture(scope="module")
def tools():
    if shutil.which(registers.CLANG) is None:
        pytest.skip(f"{registers.CLANG} is not installed")
    try:
        registers.find_libclc(GPUS)
        registers.find_ptxas()
    except registers.ToolMissing as exc:
        pytest.skip(f"libclc-19 bitcode or ptxas cannot be had: {exc}")


def run(*args):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    return subprocess.run([sys.executable, "-m", "bench.registers", *map(str, args)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)


def rows(stdout):
    return [m.groupdict() for m in map(ROW.match, stdout.splitlines()) if m]


def kernels_in(cl_file):
    return set(re.findall(r"__kernel\s+void\s+(\w+)", cl_file.read_text()))


def exported(tmp_path, only):
    assert export.main(["--out", str(tmp_path), "--target", "gpu", "--only", only]) == 0
    files = sorted(tmp_path.glob("*.cl"))
    assert files
    return files


def test_parse_remarks():
    text = "\n".join(
        f"k.cl:3:1: remark: {line} [-Rpass-analysis=kernel-resource-usage]" for line in [
            "Function Name: shade", "    SGPRs: 34", "    VGPRs: 27",
            "    ScratchSize [bytes/lane]: 0", "    Dynamic Stack: False",
            "    Occupancy [waves/SIMD]: 9", "    SGPRs Spill: 0", "    VGPRs Spill: 3",
            "Function Name: helper", "    VGPRs: 12", "    VGPRs Spill: 0"])
    fns = registers.parse_remarks(text + "\n  3 | {\n    | ^\n")
    assert [(f.name, f.vgprs, f.spilled, f.scratch, f.occupancy) for f in fns] == [
        ("shade", 27, 3, 0, 9), ("helper", 12, 0, None, None)]


def test_parse_ptxas():
    text = "\n".join([
        "ptxas info    : 0 bytes gmem",
        "ptxas info    : Compiling entry function 'shade' for 'sm_90'",
        "ptxas info    : Function properties for shade",
        "    16 bytes stack frame, 8 bytes spill stores, 8 bytes spill loads",
        "ptxas info    : Used 72 registers, used 0 barriers",
        "ptxas info    : Function properties for helper",
        "    0 bytes stack frame, 0 bytes spill stores, 0 bytes spill loads"])
    fns = registers.parse_ptxas(text, "sm_90")
    assert [(f.name, f.vgprs, f.spilled, f.scratch, f.occupancy) for f in fns] == [
        ("shade", 72, 8, 16, 28), ("helper", None, 0, 0, None)]


def test_nvidia_warps():
    # sm_90: 65536 registers per SM, 256-register warp units, groups of 2 warps, 64 warps
    assert registers.nvidia_warps(32) == 64
    assert registers.nvidia_warps(64) == 32
    assert registers.nvidia_warps(65) == 28    # 72 registers a thread: 9 groups
    assert registers.nvidia_warps(80) == 24
    assert registers.nvidia_warps(255) == 8


def test_raster_export(tools, tmp_path):
    files = exported(tmp_path, "raster")
    out = run(tmp_path, "--gpu", ",".join(GPUS))
    assert out.returncode == 0, out.stdout + out.stderr
    table = rows(out.stdout)
    for f in files:
        for gpu in GPUS:
            # kernels under #if HAS_FP64 etc. (defined by pyphongcl at build time) drop out
            got = {r["kernel"] for r in table if r["file"] == f.stem and r["gpu"] == gpu}
            assert got and got <= kernels_in(f), (f.stem, gpu, got)
    assert "raster_setup" in {r["kernel"] for r in table}
    assert all(r["spilled"] == "0" for r in table)
    assert "0 failed to compile, 0 spilling" in out.stdout


def test_float32_shade_held(tools, tmp_path):
    name = "shade_phong_float32_table_point"
    (f,) = exported(tmp_path, name)
    out = run(tmp_path, "--gpu", ",".join(GPUS), "--hold", "shade_phong_float32",
              "--min-occupancy", "4")
    assert out.returncode == 0, out.stdout + out.stderr
    table = [r for r in rows(out.stdout) if r["kernel"] == "shade"]
    assert sorted(r["gpu"] for r in table) == sorted(GPUS)
    for r in table:
        assert r["file"] == name and r["spilled"] == "0"
        assert int(r["vgprs"]) > 0 and int(r["occupancy"]) >= 4 and r["check"] == "held"

    # the same kernel held to more waves than a SIMD has: exit 1, the kernel named
    out = run(tmp_path, "--gpu", "gfx906", "--hold", "shade_phong_float32",
              "--min-occupancy", "99")
    assert out.returncode == 1, out.stdout + out.stderr
    assert "FAIL" in out.stdout and "occupancy" in out.stdout and name in out.stdout

    # and to more warps than an SM holds: exit 1
    out = run(tmp_path, "--gpu", "sm_90", "--hold", "shade_phong_float32", "--min-warps", "65")
    assert out.returncode == 1, out.stdout + out.stderr
    assert "FAIL" in out.stdout and "occupancy" in out.stdout and name in out.stdout


def test_compile_failure_exits_1(tools, tmp_path):
    (tmp_path / "broken.cl").write_text("__kernel void k(__global float *x) { x[0] = y; }\n")
    (tmp_path / "broken.opts").write_text("-DNOTHING\n")
    out = run(tmp_path, "--gpu", "gfx906")
    assert out.returncode == 1, out.stdout + out.stderr
    assert "COMPILE FAILED" in out.stdout and "does not compile" in out.stdout
    assert "Traceback" not in out.stderr


def test_missing_bitcode_is_a_message(tools, tmp_path):
    (tmp_path / "k.cl").write_text("__kernel void k(__global float *x) { x[0] = 1.0f; }\n")
    out = run(tmp_path, "--gpu", "gfx906", "--libclc", tmp_path / "nowhere")
    assert out.returncode == 2
    assert "no libclc bitcode" in out.stderr and "Traceback" not in out.stderr
