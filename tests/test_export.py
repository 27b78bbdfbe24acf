"""pyphongcl.export: every representative variant written as NAME.cl + NAME.opts, each one
builds on the device with its options; names are unique."""

from __future__ import annotations

import pyopencl as cl
import pytest

from pyphongcl import export


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("kernels")
    assert export.main(["--out", str(out)]) == 0
    return out


def test_names_unique_and_complete():
    rows = export.entries()
    names = [r[0] for r in rows]
    assert len(set(names)) == len(names)
    shade = [n for n in names if n.startswith("shade_")]
    assert len(shade) == 2 * 3 * 3 * 5
    assert "shade_phong_float32_table_point" in names
    # canonical variants: no two shade names share options
    opts = [r[2] for r in rows if r[1] == "phong.cl"]
    assert len(set(opts)) == len(opts)
    for kind in ("cull.cl", "gbuffer.cl", "raster.cl"):
        assert any(r[1] == kind for r in rows)


def test_files_written(exported):
    for name, fname, opts, _ in export.entries():
        src = (exported / f"{name}.cl").read_text()
        assert '#include "' not in src, f"{name}: an #include was not inlined"
        assert "__kernel" in src
        line = (exported / f"{name}.opts").read_text()
        assert line.count("\n") == 1 and line.endswith("\n")
        assert line.split() == list(opts)


def test_each_builds_on_device(exported, shader):
    failed = []
    for name, _, _, precision in export.entries():
        if precision == "float64" and not shader.has_fp64:
            continue
        src = (exported / f"{name}.cl").read_text()
        opts = (exported / f"{name}.opts").read_text().split()
        try:
            prg = cl.Program(shader.context, src).build(options=opts)
            assert prg.all_kernels(), name
        except cl.RuntimeError as exc:
            failed.append(f"{name}: {exc}")
    assert not failed, "\n".join(failed)
