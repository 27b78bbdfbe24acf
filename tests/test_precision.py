"""pyphongcl/precision.py: the a-priori error bounds and precision="auto" (the tolerance dial)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import pyphongcl as pp
from conftest import random_gbuffer
from test_properties import SETTINGS, scenes


def bounded_pixels(g, lights, model):
    """(H, W) mask of the pixels the scene bound covers (pyphongcl/precision.py): no light
    within 1e-4 of the horizon (|N.L| < 1e-4: the model's step there is decided by rounding),
    and for Blinn-Phong |L + V| >= 1 / BLINN_KAPPA for every lit light."""
    valid = g.valid_mask().reshape(-1)
    P = g.position.reshape(-1, 3)
    N = g.normal.reshape(-1, 3) / np.maximum(
        np.linalg.norm(g.normal.reshape(-1, 3), axis=1, keepdims=True), 1e-300)
    V = g.camera_position - P
    V /= np.maximum(np.linalg.norm(V, axis=1, keepdims=True), 1e-300)
    ok = np.ones(len(P), bool)
    for s in lights:
        if isinstance(s, pp.PointLights):
            L = s.position[None, :, :] - P[:, None, :]
            L /= np.maximum(np.linalg.norm(L, axis=-1, keepdims=True), 1e-300)
        else:
            L = np.broadcast_to(s.to_light[None], (len(P), len(s), 3))
        ndl = np.einsum("pkc,pc->pk", L, N)
        ok &= np.all(np.abs(ndl) > 1e-4, axis=1)
        if model != "phong":
            half = np.linalg.norm(L + V[:, None, :], axis=-1)
            ok &= np.all((ndl <= 0) | (half >= 1.0 / pp.precision.BLINN_KAPPA), axis=1)
    return (ok | ~valid).reshape(g.height, g.width)


@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
@pytest.mark.parametrize("precision", ["fast", "float32", "float64", "auto"])
@SETTINGS
@given(scene=scenes(), n=st.sampled_from([0.0, 5.0, 37.5, 200.0, 1500.0, 1e4, 1e6]),
       tolerance=st.sampled_from([1e-1, 0.5 / 255, 1e-5, 1e-9]))
def test_the_error_never_exceeds_the_reported_bound(shader, model, precision, scene, n,
                                                    tolerance):
    g, mat, lights, _ = scene
    mat = pp.Material(ambient=mat.ambient, diffuse=mat.diffuse, specular=mat.specular,
                      shininess=n)
    kw = dict(ambient_light=(1, 1, 1), model=model)
    try:
        img = shader.shade(g, mat, lights, precision=precision, **kw,
                           **({"tolerance": tolerance} if precision == "auto" else {}))
    except ValueError as e:   # an unreachable tolerance: every mode's bound above it
        assert precision == "auto" and "tolerance" in str(e)
        return
    bound = shader.last_error_bound
    assert bound is not None
    # "auto" re-shading tiles says so: "fast+float32 on 12% of tiles+float64 on 0.2% of tiles"
    modes = [part.split(" on ")[0] for part in shader.last_precision.split("+")]
    assert all(m in pp.PRECISIONS for m in modes), shader.last_precision
    if precision == "auto":
        assert bound <= tolerance
    else:
        assert shader.last_precision == precision
    ref = pp.reference.shade(g, mat, lights, **kw)
    err = np.abs(np.asarray(img, np.float64) - ref)[bounded_pixels(g, lights, model)]
    assert np.all(err <= bound), (f"{shader.last_precision}: error {err.max():.3g} > bound "
                                  f"{bound:.3g}")


def _typical(rng, n, model_lights=8):
    """A unit-size scene, lights summing to 1, materials <= 1: what the defaults are for."""
    g = random_gbuffer(rng, 16, 16)
    lights = [pp.PointLights(rng.uniform(-3, 3, (model_lights, 3)),
                             np.full((model_lights, 3), 1.0 / model_lights))]
    mat = pp.Material(ambient=(0.1,) * 3, diffuse=(0.6,) * 3, specular=(0.3,) * 3, shininess=n)
    return g, mat, lights


@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
@pytest.mark.parametrize("n", [1.0, 32.0, 100.0])
def test_half_an_8bit_level_picks_fast_up_to_n_100(shader, model, n):
    """Phong: fast on every device. Blinn-Phong's bound carries BLINN_KAPPA = 16 on the
    exponent term: fast where the device's fast rsqrt is accurate (AVX-512, gpu target), else
    float32 from n = 32 on (the portable fast rsqrt's 2.5e-6 is 16x amplified near L = -V)."""
    g, mat, lights = _typical(np.random.default_rng(1), n)
    img = shader.shade(g, mat, lights, model=model, precision="auto")  # default tolerance
    # the bound computed with the frame (passes/bound.py) decides per tile: fast everywhere
    assert shader.last_precision == "fast"
    assert shader.last_error_bound <= pp.precision.DEFAULT_TOLERANCE == 0.5 / 255
    ref = pp.reference.shade(g, mat, lights, model=model)
    assert np.abs(img - ref).max() <= shader.last_error_bound


def test_tight_tolerances_need_float32_then_float64(shader):
    g, mat, lights = _typical(np.random.default_rng(2), 32.0)
    # the frame's own bound: fast meets 1e-4 here; below fast's atol (1e-5) every tile is
    # shaded again in float32
    shader.shade(g, mat, lights, precision="auto", tolerance=1e-4)
    assert shader.last_precision.startswith("fast") and "float64" not in shader.last_precision
    shader.shade(g, mat, lights, precision="auto", tolerance=5e-6)
    assert shader.last_precision.startswith("fast+float32 on 100% of tiles")
    if not shader.has_fp64:
        with pytest.raises(ValueError, match="tolerance"):
            shader.shade(g, mat, lights, precision="auto", tolerance=1e-8)
        pytest.skip("float64 part: the device has no cl_khr_fp64")
    img = shader.shade(g, mat, lights, precision="auto", tolerance=1e-8)
    assert shader.last_precision == "float64" and img.dtype == np.float64
    ref = pp.reference.shade(g, mat, lights)
    assert np.abs(img - ref).max() <= shader.last_error_bound <= 1e-8


def test_unreachable_and_invalid_tolerances(shader):
    g, mat, lights = _typical(np.random.default_rng(3), 32.0)
    with pytest.raises(ValueError, match=r"tolerance: 1e-30 is below every available mode"):
        shader.shade(g, mat, lights, precision="auto", tolerance=1e-30)
    for bad in (0, -1.0, float("nan"), "small", True, np.float64(-2.0)):
        with pytest.raises(ValueError, match="tolerance: expected a number > 0"):
            shader.shade(g, mat, lights, precision="auto", tolerance=bad)
    with pytest.raises(ValueError, match=r"got -2\.0"):   # a plain number in the message
        shader.shade(g, mat, lights, precision="auto", tolerance=np.float64(-2.0))
    with pytest.raises(ValueError, match="tolerance: only with precision='auto'"):
        shader.shade(g, mat, lights, precision="fast", tolerance=1e-3)
    with pytest.raises(ValueError, match="precision"):
        shader.shade(g, mat, lights, precision="float16")


def test_explicit_modes_report_their_bound(shader):
    g, mat, lights = _typical(np.random.default_rng(4), 37.5)
    bounds = {}
    for mode in pp.precision.BY_COST:
        if mode == "float64" and not shader.has_fp64:
            continue
        shader.shade(g, mat, lights, precision=mode)
        assert shader.last_precision == mode
        bounds[mode] = shader.last_error_bound
    assert bounds["float32"] < bounds["fast"]
    assert bounds.get("float64", 0) < bounds["float32"]


def test_bound_grows_with_the_exponent_as_the_error_model_says(shader):
    """Classic base: n * n_rtol; above HIGH_N_MIN the complement's sqrt(n) * sqrt_n_rtol."""
    rng = np.random.default_rng(5)
    g = random_gbuffer(rng, 4, 4)
    lights = [pp.DirectionalLights([(0, 0, -1)], [(1, 1, 1)])]
    e = pp.precision.MODE_ERRORS["float32"]
    for n in (10.0, 1e4, 1e6):
        mat = pp.Material(ambient=(0, 0, 0), diffuse=(0, 0, 0), specular=(1, 1, 1), shininess=n)
        shader.shade(g, mat, lights, precision="float32")
        high = n > pp.variants.HIGH_N_MIN["float32"]
        want = e.atol + e.rtol + (np.sqrt(n) * e.sqrt_n_rtol if high else n * e.n_rtol)
        assert shader.last_error_bound == pytest.approx(want, rel=1e-12)


def test_per_pixel_channels_enter_the_bound_by_their_maxima(shader):
    rng = np.random.default_rng(6)
    g = random_gbuffer(rng, 8, 8, per_pixel=("diffuse", "specular", "shininess"))
    lights = [pp.DirectionalLights([(0, 0, -1)], [(1, 1, 1)])]
    dev = shader.upload(g)
    top = dev.planes(np.float32).maximum
    for channel in ("diffuse", "specular", "shininess"):
        arr = getattr(g, channel)[g.valid_mask()]
        assert arr.max() <= top[channel] <= arr.max() * (1 + 2.0 ** -22)
    img = shader.shade(dev, None, lights, precision="auto", tolerance=0.1)
    ref = pp.reference.shade(g, None, lights)
    assert np.abs(img - ref).max() <= shader.last_error_bound
