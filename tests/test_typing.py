"""The typed public modules: a py.typed marker ships in the package, and mypy (the test
extra installs it) finds no error in the modules pyproject.toml's [tool.mypy] lists."""

from __future__ import annotations

from pathlib import Path

import pyphongcl

ROOT = Path(__file__).resolve().parent.parent


def test_py_typed_marker():
    assert (Path(pyphongcl.__file__).parent / "py.typed").is_file()


def test_mypy_clean_on_the_typed_modules():
    from mypy import api   # the test extra installs it

    out, err, status = api.run(["--config-file", str(ROOT / "pyproject.toml"),
                                "--no-incremental"] + [str(ROOT / p) for p in (
        "pyphongcl/io", "pyphongcl/meshes", "pyphongcl/config.py", "pyphongcl/materials.py",
        "pyphongcl/gbuffer.py", "pyphongcl/lights.py", "pyphongcl/shader.py",
        "pyphongcl/_types.py", "pyphongcl/precision.py", "pyphongcl/culling.py",
        "pyphongcl/scene.py", "pyphongcl/reference.py", "pyphongcl/color.py",
        "pyphongcl/tonemap.py", "pyphongcl/device.py", "pyphongcl/shadows.py",
        "pyphongcl/variants.py", "pyphongcl/passes/upload.py", "pyphongcl/passes/shading.py",
        "pyphongcl/passes/raster_gbuffer.py")])
    assert status == 0, out + err
