"""The typed public modules: a py.typed marker ships in the package, and mypy (where it is
installed; CI runs it) finds no error in the modules pyproject.toml's [tool.mypy] lists."""

from __future__ import annotations

from pathlib import Path

import pytest

import pyphongcl

ROOT = Path(__file__).resolve().parent.parent


def test_py_typed_marker():
    assert (Path(pyphongcl.__file__).parent / "py.typed").is_file()


def test_mypy_clean_on_the_typed_modules():
    api = pytest.importorskip("mypy.api")
    out, err, status = api.run(["--config-file", str(ROOT / "pyproject.toml"),
                                "--no-incremental"] + [str(ROOT / p) for p in (
        "pyphongcl/io", "pyphongcl/meshes", "pyphongcl/config.py", "pyphongcl/materials.py",
        "pyphongcl/gbuffer.py")])
    assert status == 0, out + err
