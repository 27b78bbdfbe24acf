"""kernels/common.h and pow_poly.h: rsqrt_fast, log2_poly, exp2_poly and pow_poly, on the device,
against float64, with the bounds the header states (measured by bench/fit_pow.py)."""

from __future__ import annotations

import re

import numpy as np
import pyopencl as cl
import pytest

from pyphongcl import _cl
from pyphongcl.variants import PRECISION_OPTIONS

TEST_KERNEL = """
__kernel void eval(__global const float *x, __global const float *n, __global float *out,
                   const int which) {
    const int g = get_global_id(0);
    realv xv = vload16(g, x), nv = vload16(g, n), r;
    if (which == 0) r = log2_poly(xv);
    else if (which == 1) r = exp2_poly(xv);
    else if (which == 2) r = pow_poly(xv, nv);
    else if (which == 3) r = RSQRT(xv);
    else r = (realv)((real)RSQRT_KIND);
    vstore16(r, g, out);
}
"""


def header_bound(name):
    text = (_cl.kernel_dir() / "pow_poly.h").read_text()
    return float(re.search(rf"#define {name} ([0-9.e+-]+)", text).group(1))


@pytest.fixture(scope="module")
def evaluate(shader):
    ctx, q = shader.context, shader.queue
    programs = {}

    def run(precision, which, x, n=None, portable=False):
        key = (precision, portable)
        if key not in programs:
            opts = list(PRECISION_OPTIONS[precision]) + [f"-DPRECISION_{precision.upper()}"]
            opts += ["-DPYPHONGCL_PORTABLE"] if portable else []
            src = _cl.load_source("common.h") + TEST_KERNEL
            programs[key] = cl.Kernel(cl.Program(ctx, src).build(options=opts), "eval")
        x = np.ascontiguousarray(x, np.float32)
        size = -(-x.size // 16) * 16
        xp = np.ones(size, np.float32)
        xp[:x.size] = x
        np_ = np.ones(size, np.float32)
        if n is not None:
            np_[:x.size] = n
        mf = cl.mem_flags
        bx = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=xp)
        bn = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np_)
        out = np.empty(size, np.float32)
        bo = cl.Buffer(ctx, mf.WRITE_ONLY, out.nbytes)
        programs[key](q, (size // 16,), None, bx, bn, bo, np.int32(which))
        cl.enqueue_copy(q, out, bo)
        return out[:x.size].astype(np.float64)

    return run


MODES = {"fast": "FAST", "float32": "F32"}


@pytest.mark.parametrize("precision", MODES)
def test_log2_relative_error_bound(evaluate, precision):
    # whole binades of (0, 1]: the error after range reduction is that of u*Q(u)
    x = np.concatenate([np.linspace(2.0 ** -k, 2.0 ** (1 - k), 4001)[:-1]
                        for k in range(1, 126, 7)] + [[1.0]]).astype(np.float32)
    got = evaluate(precision, 0, x)
    exact = np.log2(x.astype(np.float64))
    bound = header_bound(f"{MODES[precision]}_LOG2_REL_ERR")
    nonzero = exact != 0
    rel = np.abs(got[nonzero] / exact[nonzero] - 1)
    # log2(x) = e + log2(m): the relative error is at most that of log2(m), plus rounding
    assert rel.max() <= bound * 1.01 + 2 ** -23
    assert got[~nonzero].max() == 0.0  # log2(1) is exactly 0
    assert evaluate(precision, 0, [0.0])[0] == -127.0  # finite for x = 0


@pytest.mark.parametrize("precision", MODES)
@pytest.mark.parametrize("portable", [False, True])
def test_exp2_relative_error_bound(evaluate, precision, portable):
    y = np.linspace(-125.0, 0.0, 200001).astype(np.float32)
    got = evaluate(precision, 1, y, portable=portable)
    exact = np.exp2(y.astype(np.float64))
    bound = header_bound(f"{MODES[precision]}_EXP2_REL_ERR")
    assert np.max(np.abs(got / exact - 1)) <= bound * 1.01 + 2 ** -23
    # results below FLT_MIN = 2^-126 are flushed to exactly 0 (-cl-denorms-are-zero), and
    # huge negative y does not wrap the exponent into garbage (the portable path's clamp)
    tiny = evaluate(precision, 1, [-126.5, -127.0, -200.0, -1e30], portable=portable)
    assert np.all(tiny == 0.0)


@pytest.mark.parametrize("precision", MODES)
def test_exp2_paths_agree(evaluate, precision):
    # AVX-512's vrndscaleps/vscalefps exp2 computes the portable path's r, f and product:
    # the same bits (one path on other devices, where this holds trivially)
    y = np.concatenate([np.linspace(-126.0, 0.0, 400001), -np.geomspace(1e-9, 126, 4001)])
    y = y.astype(np.float32)
    assert np.array_equal(evaluate(precision, 1, y), evaluate(precision, 1, y, portable=True))


@pytest.mark.parametrize("precision", MODES)
@pytest.mark.parametrize("n", [0.0, 1e-3, 1.0, 7.25, 37.5, 128.0, 1000.0, 1e4])
def test_pow_poly_error_bound(evaluate, precision, n):
    x = np.concatenate([np.linspace(0, 1, 20001), 1 - np.geomspace(1e-7, 0.5, 2000)])
    x = x.astype(np.float32)
    got = evaluate(precision, 2, x, np.full(x.size, n))
    exact = np.power(x.astype(np.float64), n)
    t = np.abs(n * np.log2(np.where(x > 0, x, 1.0).astype(np.float64)))  # |n log2 x|
    m = MODES[precision]
    # bound stated in kernels/common.h: ln2 * |n log2 x| * (LOG2_ERR + 2^-24) + EXP2_ERR
    bound = (np.log(2) * t * (header_bound(f"{m}_LOG2_REL_ERR") + 2 ** -24)
             + header_bound(f"{m}_EXP2_REL_ERR")) * 1.05 + 2 ** -22
    big = exact > 1e-30  # below that the result is flushed (subnormal) or within 1e-30
    assert np.all(np.abs(got[big] - exact[big]) <= bound[big] * exact[big])
    assert np.all(np.abs(got[~big]) <= 1e-30)
    assert got[0] == (1.0 if n == 0 else 0.0)  # pow(0, n), including 0^0 = 1
    assert np.all(got <= 1.0)  # P(0) = 1 exactly and log2(x) <= 0: S never exceeds 1
    assert got[x == 1.0].min() == 1.0


# kernels/common.h RSQRT_KIND -> (name, max relative error stated there)
RSQRT_BOUNDS = {0: ("IEEE 1/sqrt", 9.0e-8), 1: ("vrsqrt14 + 1 Newton step", 1.33e-7),
                3: ("bit trick + 2 steps", 2.47e-6),
                5: ("vrsqrtps + 1 step (correction form)", 2.92e-7),
                6: ("vrsqrtps + 2 steps (the last in correction form)", 7.5e-8),
                7: ("vrsqrt14 + 1 step in correction form", 8.94e-8)}


@pytest.mark.parametrize("portable", [False, True])
@pytest.mark.parametrize("precision", MODES)
def test_reciprocal_square_root(evaluate, precision, portable):
    # portable: the paths of devices without AVX-512 (GPUs, other CPUs), forced here
    kind = int(evaluate(precision, 4, [1.0], portable=portable)[0])
    assert kind in ((1, 3, 5) if precision == "fast" else (0, 6, 7))
    if portable:
        assert kind == (3 if precision == "fast" else 0)
    x = np.concatenate([np.geomspace(1e-37, 1e37, 100001),
                        np.linspace(1.0, 4.0, 300001)]).astype(np.float32)
    got = evaluate(precision, 3, x, portable=portable)
    rel = np.abs(got * np.sqrt(x.astype(np.float64)) - 1)
    name, bound = RSQRT_BOUNDS[kind]
    assert rel.max() <= bound, f"{name}: {rel.max():.3g}"


@pytest.mark.parametrize("precision", MODES)
def test_reciprocal_square_root_every_float_in_1_4(evaluate, precision):
    """Every float in [1, 4) (both exponent parities: any other input's relative error is one
    of these), where the header's figures come from: the hardware estimates are tables, so a
    sample can miss the worst input."""
    kind = int(evaluate(precision, 4, [1.0])[0])
    lo, hi = np.float32(1.0).view(np.int32), np.float32(4.0).view(np.int32)
    x = np.arange(lo, hi, dtype=np.int32).view(np.float32)
    rel = np.abs(evaluate(precision, 3, x) * np.sqrt(x.astype(np.float64)) - 1)
    name, bound = RSQRT_BOUNDS[kind]
    assert rel.max() <= bound, f"{name}: {rel.max():.4g}"
