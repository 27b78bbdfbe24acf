"""tests/skips.txt and conftest's skip check: a test skips only for a listed reason; a skip for
any other reason is named at the end of the run and fails a CI run (CI=true), "local" reasons
(a tool CI installs) are allowed outside CI only, an xfail is no skip."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import conftest

HERE = Path(__file__).resolve().parent

SUITE = '''
import pytest

def test_listed():
    pytest.skip("precision float64: the device has no cl_khr_fp64")

@pytest.mark.skipif(True, reason="clang-19 not installed: needed")
def test_local_only():
    pass

def test_unlisted():
    pytest.skip("the network is slow today")

@pytest.mark.xfail(strict=True, reason="a named defect")
def test_xfail():
    assert False

def test_passes():
    pass
'''


MODULE_SKIPPED = 'import pytest\npytest.importorskip("no_such_module_here")\n'


def run_suite(tmp_path, *args, **env):
    for name in ("conftest.py", "skips.txt"):
        shutil.copy(HERE / name, tmp_path / name)
    (tmp_path / "test_suite.py").write_text(SUITE)
    (tmp_path / "test_module.py").write_text(MODULE_SKIPPED)
    environ = {k: v for k, v in os.environ.items()
               if k not in ("CI", conftest.STRICT_SKIPS_ENV_VAR)}
    environ.update(env)
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *args,
                        str(tmp_path)], cwd=tmp_path, env=environ, capture_output=True,
                       text=True, timeout=300)
    head, _, unlisted = r.stdout.partition("skipped for a reason tests/skips.txt does not allow")
    return r.returncode, unlisted, r.stdout + r.stderr


def test_ci_run_fails_on_unlisted_skips_local_run_warns(tmp_path):
    rc, unlisted, out = run_suite(tmp_path, CI="true")
    assert rc == 1, out
    assert "UNLISTED SKIP test_suite.py::test_unlisted: 'the network is slow today'" in unlisted
    assert "UNLISTED SKIP test_suite.py::test_local_only" in unlisted   # CI installs clang-19
    assert "UNLISTED SKIP test_module.py: \"could not import 'no_such_module_here'" in unlisted
    assert "test_listed" not in unlisted and "test_xfail" not in unlisted, out
    assert "this fails the run" in unlisted
    rc, unlisted, out = run_suite(tmp_path)
    assert rc == 0, out
    assert "UNLISTED SKIP test_suite.py::test_unlisted" in unlisted
    assert "test_local_only" not in unlisted and "test_listed" not in unlisted, out
    assert "a warning here" in unlisted


def test_unlisted_skips_fail_a_ci_run_in_worker_processes_too(tmp_path):
    # .ci/run runs the suite with pytest-xdist (-n 2): the workers' reports reach the
    # controller, whose check must see each skip (a module skipped at import included)
    rc, unlisted, out = run_suite(tmp_path, "-n", "2", CI="true")
    assert rc == 1, out
    assert "UNLISTED SKIP test_suite.py::test_unlisted" in unlisted, out
    assert "UNLISTED SKIP test_module.py" in unlisted, out
    assert "test_listed" not in unlisted and "this fails the run" in unlisted


def test_strictness_follows_ci_unless_set(monkeypatch):
    var = conftest.STRICT_SKIPS_ENV_VAR
    for ci, strict, want in (("true", None, True), ("", None, False), ("1", "0", False),
                             ("false", "1", True), ("true", "", True)):
        monkeypatch.setenv("CI", ci)
        if strict is None:
            monkeypatch.delenv(var, raising=False)
        else:
            monkeypatch.setenv(var, strict)
        assert conftest.strict_skips() == want, (ci, strict)


def test_skips_file_lines_parse(tmp_path):
    allowed = conftest.allowed_skips()
    assert allowed and all(where in ("any", "local") for where, _ in allowed)
    bad = tmp_path / "skips.txt"
    bad.write_text("# comment\nanywhere the device has no cl_khr_fp64\n")
    try:
        conftest.allowed_skips(bad)
    except ValueError as exc:
        assert "skips.txt:2" in str(exc)
    else:
        raise AssertionError("a line with an unknown WHERE was accepted")
    assert conftest.unlisted_skip("could not import 'torch': no module", True, allowed) is None
    assert conftest.unlisted_skip("clang-19 is not installed", False, allowed) is None
    assert "outside CI" in conftest.unlisted_skip("clang-19 is not installed", True, allowed)
    assert "not listed" in conftest.unlisted_skip("because", False, allowed)
