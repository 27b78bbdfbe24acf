"""pyphongcl.export: every representative variant written as NAME.cl + NAME.opts, each one
builds on the device with its options; names are unique. The float32/fast builds
(and cull/gbuffer float, raster) are also checked by clang-19 with -Werror and without
cl_khr_fp64: no double constant may appear in them (skipped where clang-19 is absent).

The two build checks take a representative sample of the variants by default (sampled());
PYPHONGCL_ALL_VARIANTS=1 builds every one of them (CI's register job, .ci/run)."""

from __future__ import annotations

import os
import shutil
import subprocess
import types

import pyopencl as cl
import pytest

from pyphongcl import export


#: set to 1: the build checks take every exported variant, not sampled()'s
ALL_VARIANTS_ENV_VAR = "PYPHONGCL_ALL_VARIANTS"


def sampled(rows, every=None):
    """`rows` (export.entries) to build: all of them if `every` (default: whether
    PYPHONGCL_ALL_VARIANTS is set to 1), else every
    kernel other than shading and, of the shading kernels, one per model, precision and
    material set-up, with the light set-up rotated so that each precision, each model and each
    material set-up meets every light set-up (24 of the 120)."""
    if every is None:
        every = os.environ.get(ALL_VARIANTS_ENV_VAR, "").strip() not in ("", "0")
    if every:
        return list(rows)
    models = [m.replace("-", "_") for m in export.MODELS]
    lights = list(export.LIGHTS)
    keep = set()
    for mi, model in enumerate(models):
        for pi, precision in enumerate(export.PRECISIONS):
            for ai, mat in enumerate(export.MATERIALS):
                light = lights[(ai + pi + 2 * mi) % len(lights)]
                keep.add(f"shade_{model}_{precision}_{mat}_{light}")
    assert keep <= {r[0] for r in rows}, keep - {r[0] for r in rows}
    return [r for r in rows if not r[0].startswith("shade_") or r[0] in keep]


def test_sample_covers_every_setup():
    rows = export.entries("gpu")
    assert sampled(rows, every=True) == rows
    names = [r[0] for r in sampled(rows, every=False)]
    assert {r[0] for r in rows if not r[0].startswith("shade_")} <= set(names)
    shade = [n.split("_")[1:] for n in names if n.startswith("shade_")]
    shade = [(p[0] + "_" + p[1], *p[2:]) if p[0] == "blinn" else tuple(p) for p in shade]
    assert len(shade) == 24
    assert [len({s[k] for s in shade}) for k in range(4)] == [
        len(export.MODELS), len(export.PRECISIONS), len(export.MATERIALS), len(export.LIGHTS)]
    for i, j in ((1, 3), (0, 3), (2, 3), (0, 1), (1, 2)):   # precision x lights, ...
        axis_i = {s[i] for s in shade}
        axis_j = {s[j] for s in shade}
        assert {(s[i], s[j]) for s in shade} == {(a, b) for a in axis_i for b in axis_j}, (i, j)


@pytest.fixture(scope="module", params=["cpu", "gpu"])
def exported(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(f"kernels_{request.param}")
    assert export.main(["--out", str(out), "--target", request.param]) == 0
    return types.SimpleNamespace(dir=out, target=request.param)


@pytest.mark.parametrize("target", ["cpu", "gpu"])
def test_names_unique_and_complete(target):
    rows = export.entries(target)
    names = [r[0] for r in rows]
    assert len(set(names)) == len(names)
    shade = [n for n in names if n.startswith("shade_")]
    assert len(shade) == 2 * 3 * len(export.MATERIALS) * len(export.LIGHTS) == 2 * 3 * 4 * 5
    assert "shade_phong_float32_table_point" in names
    # canonical variants: no two shade names share options
    opts = [r[2] for r in rows if r[1] == "phong.cl"]
    assert len(set(opts)) == len(opts)
    assert all(("-DTARGET_GPU" in o) == (target == "gpu") for o in opts)
    raster = ("raster/visibility.cl", "raster/shadow_depth.cl", "raster/convert.cl")
    kinds = (("cull.cl", "gbuffer.cl") if target == "cpu" else ("gbuffer.cl",)) + raster
    for kind in kinds:
        assert any(r[1] == kind for r in rows)
    if target == "gpu":   # tiled frames: one work-group per tile, lists in local memory
        tiled = [r[2] for r in rows if r[0].endswith(("_tiled", "_spot"))]
        assert tiled and all("-DTILE_LOCAL" in o for o in tiled)


def test_cli_writes_the_same(tmp_path):
    from pyphongcl import cli

    assert cli.main(["kernels", "--target", "gpu", "--only", "float32_table",
                     "--out", str(tmp_path)]) == 0
    names = sorted(p.stem for p in tmp_path.glob("*.cl"))
    assert names == sorted(r[0] for r in export.entries("gpu") if "float32_table" in r[0])


def test_files_written(exported):
    for name, fname, opts, _ in export.entries(exported.target):
        src = (exported.dir / f"{name}.cl").read_text()
        assert '#include "' not in src, f"{name}: an #include was not inlined"
        assert "__kernel" in src
        line = (exported.dir / f"{name}.opts").read_text()
        assert line.count("\n") == 1 and line.endswith("\n")
        assert line.split() == list(opts)


def test_each_builds_on_device(exported, shader):
    failed = []
    for name, _, _, precision in sampled(export.entries(exported.target)):
        if precision == "float64" and not shader.has_fp64:
            continue
        src = (exported.dir / f"{name}.cl").read_text()
        opts = (exported.dir / f"{name}.opts").read_text().split()
        try:
            prg = cl.Program(shader.context, src).build(options=opts)
            assert prg.all_kernels(), name
        except cl.RuntimeError as exc:
            failed.append(f"{name}: {exc}")
    assert not failed, "\n".join(failed)


CLANG = shutil.which("clang-19")


@pytest.mark.skipif(CLANG is None, reason="clang-19 not installed: the offline -Werror "
                    "check of the float32/fast kernels (no double constants) needs it")
def test_float_builds_clean_without_fp64(exported):
    # -cl-ext is a cc1 option: given to the driver it is unused (and fp64 stays enabled), so it
    # goes through -Xclang. The spir target ignores -cl-denorms-are-zero / -cl-mad-enable:
    # only that driver warning is silenced, every diagnostic on the source is an error.
    base = [CLANG, "-x", "cl", "-cl-std=CL1.2", "-Xclang",
            "-finclude-default-header", "-Xclang", "-cl-ext=-cl_khr_fp64",
            "-Wno-unused-command-line-argument", "-Werror", "-fsyntax-only"]
    # the check itself: a double literal in a float kernel must be rejected
    probe = exported.dir / "probe_double_literal.cl"
    probe.write_text("__kernel void k(__global float *a) { a[0] *= 0.5; }\n")
    r = subprocess.run(base + ["-target", "spir", str(probe)], capture_output=True, text=True)
    assert r.returncode != 0 and "double precision constant" in r.stderr, r.stderr
    failed = []
    for name, _, opts, precision in sampled(export.entries(exported.target)):
        if precision == "float64":
            continue
        targets = [["-target", "spir"]]
        if name.startswith("shade_") and exported.target == "cpu":   # the AVX-512 rsqrt path
            targets.append(["-target", "x86_64-unknown-linux-gnu", "-mavx512f"])
        for target in targets:
            r = subprocess.run(base + target + [*opts, str(exported.dir / f"{name}.cl")],
                               capture_output=True, text=True)
            if r.returncode != 0 or r.stderr.strip():
                failed.append(f"{name} ({' '.join(target)}):\n{r.stderr[:2000]}")
    assert not failed, f"{len(failed)} failed:\n" + "\n".join(failed[:5])
