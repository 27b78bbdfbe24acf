"""Shared fixtures: one Shader per session, seeded random G-buffers and lights, and the
per-mode tolerances every kernel test uses (documented in the README). A test skips only for a
reason tests/skips.txt lists: any other skip is named at the end of the run and fails it in CI.

Tolerance model. Every term of the sum is >= 0, so the error is judged relative to the
reference pixel itself:  |kernel - ref| <= ATOL + (RTOL + n_max * N_RTOL) * ref,
component-wise. The n_max term is the exponent's amplification: a relative error e in the
base R.V (or N.H) becomes about n * e in base^n. In Blinn-Phong e grows as 1/|L + V| near
L = -V (H is then ill-conditioned): tests that meet such pixels pass `weighted`, the reference
with each specular term scaled by max(1, 1/|L + V|), in place of ref in the n_max term.
- float64: doubles end to end (inputs, light loop, image). Per light term a handful of
  roundings (eps = 1.1e-16) and exp2/log2 built-ins of at most 3 ulp (OpenCL's double bounds);
  blocked summation of K lights adds ~(256 + K/256) eps: RTOL = 1e-12 (~4500 eps) covers 10^5
  lights with a 10x margin. The base R.V carries a few eps of absolute error: N_RTOL = 1e-15
  (~9 eps per unit of n). ATOL = 1e-14 absorbs roundings of results near 0.
- float32: inputs are rounded to float32 (position, normal: 6e-8 each), a handful of
  roundings per dot product and a 1/sqrt of at most 1.53 ulp (IEEE 1/sqrt(x), or on AVX-512
  the hardware estimate with two Newton steps): ~1e-6 relative per light term, a few e-7 per
  unit of n on the base.
- fast: in the light loop, rsqrt for L and, in Blinn-Phong, for H: on AVX-512 the estimate
  with one Newton step (1.3e-7 rel.), elsewhere the bit trick with two (2.5e-6 rel., the
  bound this tolerance is sized for): the base carries up to ~1e-5 relative error, hence
  N_RTOL = 2e-5 (2x margin); the
  polynomial pow adds log2 7.5e-6 and exp2 2.7e-6 rel. (kernels/pow_poly.h). N and V are
  normalised with IEEE sqrt in every mode (once per pixel).
ATOL absorbs float32 rounding of results near 0 (denormals flushed) and of background colours.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import pyphongcl as pp

#: mode: (ATOL, RTOL, N_RTOL), from pyphongcl/precision.py (one source: the bounds that
#: precision="auto" promises are the ones every kernel test asserts)
TOLERANCES = {m: (e.atol, e.rtol, e.n_rtol) for m, e in pp.precision.MODE_ERRORS.items()}
PRECISIONS = tuple(TOLERANCES)


# -- skips: a test skips only for a reason tests/skips.txt lists -----------------------------------
SKIPS_FILE = Path(__file__).with_name("skips.txt")
#: PYPHONGCL_STRICT_SKIPS=1 fails a run that skips for an unlisted reason, =0 only reports it;
#: unset, a CI run (CI=true, as CI services set it and .ci/run does) fails and a local one warns
STRICT_SKIPS_ENV_VAR = "PYPHONGCL_STRICT_SKIPS"
_WHERE = ("any", "local")


def _truthy(value):
    return value.strip().lower() not in ("", "0", "false", "no", "off")


def in_ci():
    """True in a CI run: the CI environment variable is set to a true value."""
    return _truthy(os.environ.get("CI", ""))


def strict_skips():
    """True if a skip for an unlisted reason fails the run (see STRICT_SKIPS_ENV_VAR)."""
    value = os.environ.get(STRICT_SKIPS_ENV_VAR)
    return in_ci() if value is None or not value.strip() else _truthy(value)


def allowed_skips(path=SKIPS_FILE):
    """[(where, compiled pattern)] of tests/skips.txt: "WHERE PATTERN" lines, # comments."""
    allowed = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        where, _, pattern = line.replace("\t", " ").partition(" ")
        if where not in _WHERE or not pattern.strip():
            raise ValueError(f"{path}:{number}: expected 'WHERE PATTERN' with WHERE one of "
                             f"{_WHERE}, got {line!r}")
        allowed.append((where, re.compile(pattern.strip())))
    return allowed


def skip_reason(report):
    """The reason of a skipped report, without pytest's "Skipped: " prefix."""
    longrepr = report.longrepr
    reason = str(longrepr[2] if isinstance(longrepr, tuple) and len(longrepr) == 3 else longrepr)
    return reason[len("Skipped: "):] if reason.startswith("Skipped: ") else reason


def unlisted_skip(reason, ci, allowed):
    """None if `reason` is allowed in this run, else why it is not."""
    matched = [where for where, pattern in allowed if pattern.search(reason)]
    if "any" in matched or (matched and not ci):
        return None
    if matched:
        return "allowed outside CI only (CI installs what it needs)"
    return f"not listed in tests/{SKIPS_FILE.name}"


_ALLOWED = allowed_skips()
_UNLISTED = []   # [(report, reason, why)]


def _check_skip(report):
    if not report.skipped or hasattr(report, "wasxfail"):   # an xfail is no skip
        return
    reason = skip_reason(report)
    why = unlisted_skip(reason, in_ci(), _ALLOWED)
    if why is not None:
        _UNLISTED.append((report, reason, why))


def pytest_runtest_logreport(report):
    _check_skip(report)


def pytest_collectreport(report):   # a whole module skipped at import
    _check_skip(report)


def pytest_terminal_summary(terminalreporter):
    if not _UNLISTED:
        return
    strict = strict_skips()
    tr = terminalreporter
    tr.write_sep("=", f"{len(_UNLISTED)} skipped for a reason tests/skips.txt does not allow",
                 red=strict, yellow=not strict, bold=True)
    for report, reason, why in _UNLISTED:
        tr.write_line(f"UNLISTED SKIP {report.nodeid}: {reason!r} ({why})")
    tr.write_line("this fails the run" if strict else
                  f"a warning here; CI (CI=true or {STRICT_SKIPS_ENV_VAR}=1) fails the run")
    tr.stats.setdefault("unlisted skip", []).extend(r for r, _, _ in _UNLISTED)


def pytest_sessionfinish(session):
    if _UNLISTED and strict_skips() and session.exitstatus in (pytest.ExitCode.OK,
                                                               pytest.ExitCode.NO_TESTS_COLLECTED):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture(scope="session")
def shader():
    return pp.Shader()


@pytest.fixture
def portable_kernels(monkeypatch):
    """The shading kernels as built for devices without AVX or AVX-512 (GPUs, other CPUs,
    Mesa's llvmpipe): kernels/common.h PYPHONGCL_PORTABLE (tests only), i.e. the bit-trick
    rsqrt in fast mode (RSQRT_KIND 3) and IEEE 1/sqrt in float32 (0). Variant.spec is
    memoised: cleared on the way in and out."""
    from pyphongcl import variants

    spec = variants.Variant._spec

    def portable(self):
        s = spec(self)
        return dataclasses.replace(s, defines=s.defines + (("PYPHONGCL_PORTABLE", None),))

    monkeypatch.setattr(variants.Variant, "_spec", portable)
    variants._spec.cache_clear()
    assert "-DPYPHONGCL_PORTABLE" in variants.Variant(has_point=True).spec().build_options()
    yield
    variants._spec.cache_clear()


@pytest.fixture(autouse=True)
def _float64_needs_doubles(request):
    """Cases parametrised with precision="float64" are skipped, with the reason, on a device
    without cl_khr_fp64 (e.g. Mesa rusticl); elsewhere they run."""
    spec = getattr(request.node, "callspec", None)
    if spec is not None and spec.params.get("precision") == "float64":
        if not request.getfixturevalue("shader").has_fp64:
            pytest.skip("precision float64: the device has no cl_khr_fp64")


# Under pytest-xdist (.ci/portability runs a worker per core) each worker gets its own
# Oclgrind log, so the diagnostics a test provokes are read by the worker that ran it.
# Oclgrind reads OCLGRIND_LOG when it creates a context, after this module is imported.
if os.environ.get("OCLGRIND_LOG") and os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ["OCLGRIND_LOG"] += "." + os.environ["PYTEST_XDIST_WORKER"]


@functools.lru_cache(maxsize=None)
def _on_oclgrind():
    """True when the tests run on the Oclgrind simulator (.ci/portability)."""
    try:
        device = pp.device.choose_device(None)
    except Exception:
        return False
    return "oclgrind" in device.platform.name.lower()


#: what pyopencl itself provokes on Oclgrind's OpenCL 1.2 device with OCLGRIND_CHECK_API=1:
#: building a program or creating a kernel queries device parameters of later OpenCL versions
#: and handles the CL_INVALID_VALUE
_BENIGN_API = re.compile(r"Oclgrind - OpenCL runtime error detected\s*\n\s*Function: "
                         r"clGetDeviceInfo\s*\n\s*Error:\s*CL_INVALID_VALUE\s*\n\s*For "
                         r"argument 'param_name'\s*\n?")
_DIAGNOSTIC = re.compile(r"Oclgrind|data race|Invalid (read|write)|[Uu]ninitiali[sz]ed|"
                         r"divergence|Kernel: ")


@pytest.fixture(autouse=True)
def _oclgrind_diagnostics_fail(request):
    """On Oclgrind, any diagnostic it reports during a test fails that test, quoting it:
    kernel errors (invalid memory accesses; data races with OCLGRIND_DATA_RACES=1) in the
    OCLGRIND_LOG file where that is set, else on stderr, and API errors (OCLGRIND_CHECK_API=1),
    which go to stderr, except pyopencl's own version probing (_BENIGN_API)."""
    if not _on_oclgrind():
        yield
        return
    path = os.environ.get("OCLGRIND_LOG")
    start = os.path.getsize(path) if path and os.path.exists(path) else 0
    capfd = None
    if not {"capsys", "capfd", "capsysbinary", "capfdbinary"} & set(request.fixturenames):
        capfd = request.getfixturevalue("capfd")
    yield
    found = []
    if capfd is not None:
        out, err = capfd.readouterr()
        sys.stdout.write(out)   # still reported with the test
        sys.stderr.write(err)
        rest = _BENIGN_API.sub("", err)
        if _DIAGNOSTIC.search(rest):
            found.append(f"on stderr:\n{rest[:3000]}")
    if path and os.path.exists(path) and os.path.getsize(path) > start:
        with open(path, errors="replace") as fh:
            fh.seek(start)
            found.append(f"in {path}:\n{fh.read(3000)}")
    if found:
        pytest.fail("Oclgrind reported diagnostics " + "\n".join(found), pytrace=False)


def device_precisions(shader):
    """PRECISIONS that `shader`'s device runs: float64 only with cl_khr_fp64. Tests that loop
    over the modes call skip_float64_if_missing(shader) after the loop."""
    return tuple(p for p in PRECISIONS if p != "float64" or shader.has_fp64)


def skip_float64_if_missing(shader):
    """After the float32/fast part of a test (e.g. a loop over device_precisions): report the
    float64 part as skipped, with the reason, where the device has no doubles."""
    if not shader.has_fp64:
        pytest.skip("float64 part skipped: the device has no cl_khr_fp64 (the test's other "
                    "parts passed)")


def tolerance(precision, rtol, atol=0.0):
    """rtol= / atol= for np.allclose-style checks of a kernel result against an exact value or
    another launch: the float32/fast figures given, and for precision="float64" that mode's own
    (TOLERANCES: RTOL 1e-12, ATOL 1e-14), as float64 results are promised to those bounds."""
    if precision == "float64":
        atol64, rtol64, _ = TOLERANCES["float64"]
        return dict(rtol=rtol64, atol=atol64)
    return dict(rtol=rtol, atol=atol)


def assert_close(img, ref, precision, n_max=0.0, what="", weighted=None, peak=None):
    """Assert the per-mode tolerance; the message reports the worst pixel. `weighted`: the
    reference with each specular term scaled by its condition number
    (pp.reference.shade_with_condition); the exponent term then scales with it. `peak`: the
    specular peak sum_k Ik * ks (times kappa for Blinn-Phong) of each pixel, a scalar or an
    array like ref: where n_max is above variants.HIGH_N_MIN the complement's sqrt(n) term
    (pyphongcl/precision.py) then applies where it is the smaller."""
    atol, rtol, n_rtol = TOLERANCES[precision]
    img = np.asarray(img, np.float64)
    ref = np.asarray(ref, np.float64)
    assert img.shape == ref.shape, (img.shape, ref.shape)
    assert np.all(np.isfinite(img)), f"{what}: non-finite output"
    cond = np.abs(ref) if weighted is None else np.asarray(weighted, np.float64)
    term = n_max * n_rtol * cond
    if peak is not None and pp.precision.uses_high_n(precision, n_max):
        e = pp.precision.MODE_ERRORS[precision]
        term = np.minimum(term, e.exponent_term(n_max, True) * np.asarray(peak, np.float64))
    bound = atol + rtol * np.abs(ref) + term
    err = np.abs(img - ref)
    worst = np.unravel_index(np.argmax(err - bound), err.shape)
    assert np.all(err <= bound), (
        f"{what} [{precision}]: error {err[worst]:.3g} > bound {bound[worst]:.3g} at {worst} "
        f"(kernel {img[worst]:.9g}, reference {ref[worst]:.9g}); max abs error {err.max():.3g}")


def random_gbuffer(rng, h=23, w=37, *, background=0.15, n_materials=1, per_pixel=(),
                   view=False, ambient_light=False, dtype=np.float64):
    """A seeded random G-buffer: positions in a slab in front of the camera, normals of random
    length (unnormalised), some background pixels, optional per-pixel channels."""
    pos = np.dstack([rng.uniform(-2, 2, (h, w)), rng.uniform(-2, 2, (h, w)),
                     rng.uniform(-6, -3, (h, w))])
    nrm = rng.normal(size=(h, w, 3))
    nrm[..., 2] = np.abs(nrm[..., 2])  # mostly facing the camera, many grazing
    nrm *= rng.uniform(0.05, 20.0, (h, w, 1))
    ids = rng.integers(0, n_materials, (h, w)).astype(np.int32)
    if background:
        ids[rng.uniform(size=(h, w)) < background] = -1
    kw = dict(position=pos.astype(dtype), normal=nrm.astype(dtype), material_id=ids)
    if view:
        v = rng.normal(size=(h, w, 3))
        v[..., 2] = np.abs(v[..., 2]) + 0.2
        kw["view"] = v * rng.uniform(0.1, 10, (h, w, 1))
    else:
        kw["camera_position"] = np.array([0.3, -0.2, 1.0])
    if "ambient" in per_pixel:
        kw["ambient"] = rng.uniform(0, 0.3, (h, w, 3))
    if "diffuse" in per_pixel:
        kw["diffuse"] = rng.uniform(0, 1, (h, w, 3))
    if "specular" in per_pixel:
        kw["specular"] = rng.uniform(0, 1, (h, w, 3))
    if "shininess" in per_pixel:
        kw["shininess"] = rng.uniform(0, 100, (h, w))
    if ambient_light:
        kw["ambient_light"] = rng.uniform(0, 0.5, (h, w, 3))
    return pp.GBuffer(**kw)


def random_materials(rng, count, integer_n=True):
    mats = []
    for _ in range(count):
        n = float(rng.integers(1, 129)) if integer_n else float(rng.uniform(0.5, 128))
        mats.append(pp.Material(ambient=rng.uniform(0, 0.3, 3), diffuse=rng.uniform(0, 1, 3),
                                specular=rng.uniform(0, 1, 3), shininess=n))
    return mats


def random_lights(rng, n_point, n_dir):
    sets = []
    if n_point:
        p = np.column_stack([rng.uniform(-6, 6, n_point), rng.uniform(-6, 6, n_point),
                             rng.uniform(-8, 3, n_point)])
        sets.append(pp.PointLights(p, rng.uniform(0, 2.0 / n_point, (n_point, 3))))
    if n_dir:
        sets.append(pp.DirectionalLights(rng.normal(size=(n_dir, 3)),
                                         rng.uniform(0, 1.0 / n_dir, (n_dir, 3))))
    return sets


def assert_within_bound(shader, gbuf, materials, lights, ref, plain=None, what="", **kw):
    """Shade with error_bound=True (kw: Shader.shade's other parameters) and assert the
    kernel's own per-pixel bound holds: |image - ref| <= bound at every pixel, in every channel
    (pyphongcl/passes/bound.py); `plain`, the image shaded without the bound, must be
    bit-identical (the bound never changes the colour). Returns the bound."""
    img, bound = shader.shade(gbuf, materials, lights, error_bound=True, **kw)
    assert bound.shape == ref.shape[:2] and bound.dtype == np.float32
    if plain is not None:
        assert np.array_equal(img, plain), f"{what}: the bound build changed the image"
    err = np.abs(np.asarray(img, np.float64) - np.asarray(ref, np.float64)).max(axis=-1)
    worst = np.unravel_index(np.argmax(err - bound), err.shape)
    assert np.all(err <= bound), (
        f"{what}: error {err[worst]:.3g} > the kernel's bound {bound[worst]:.3g} at {worst}")
    assert shader.last_error_bound == float(bound.max())
    return bound
