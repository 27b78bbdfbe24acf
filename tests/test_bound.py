"""The error bound computed with the frame (pyphongcl/passes/bound.py, kernels/bound.h) and
precision="auto" re-shading only the tiles that need it. The per-pixel guarantee itself is
asserted by the kernel tests (conftest.assert_within_bound in test_phong, test_culling,
test_extremes)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import pyphongcl as pp
from pyphongcl.variants import Variant

ROOT = Path(__file__).resolve().parent.parent
DEMO = dict(model="blinn-phong", ambient_light=0.2)


@pytest.fixture(scope="module")
def demo():
    g, mats, lights, _ = pp.scene.demo_scene(160, 100, lights=32)
    ref = pp.reference.shade(g, mats, lights, **DEMO)
    return g, mats, lights, ref


def test_kernel_figures_are_precision_py_figures():
    text = (ROOT / "kernels" / "bound.h").read_text()
    got = [(k, float(v)) for k, v in re.findall(r"#define EB_(\w+) RC\(([-0-9.e]+)\)", text)
           if k not in ("U", "KAPPA2", "RSQRT")]
    e64, e32, fast = (pp.precision.MODE_ERRORS[m] for m in ("float64", "float32", "fast"))
    acc = pp.precision.FAST_ACCURATE_RSQRT
    want = [("ATOL", e64.atol), ("RTOL", e64.rtol), ("N_RTOL", e64.n_rtol),
            ("SQRT_N_RTOL", e64.sqrt_n_rtol),
            ("ATOL", fast.atol), ("RTOL", fast.rtol), ("N_RTOL", acc.n_rtol),
            ("N_RTOL", fast.n_rtol), ("SQRT_N_RTOL", fast.sqrt_n_rtol),
            ("ATOL", e32.atol), ("RTOL", e32.rtol), ("N_RTOL", e32.n_rtol),
            ("SQRT_N_RTOL", e32.sqrt_n_rtol)]
    assert got == want
    assert pp.precision.ACCURATE_RSQRT_KINDS == (1, 4, 5)
    assert "RSQRT_KIND == 1 || RSQRT_KIND == 4 || RSQRT_KIND == 5" in text


def test_kernel_rsqrt_figures_cover_the_measured_ones():
    """kernels/bound.h EB_RSQRT per RSQRT_KIND (the spot cone's and the linear falloff's
    input error) is at least the error tests/test_pow_poly.py asserts on the device"""
    from test_pow_poly import RSQRT_BOUNDS

    text = (ROOT / "kernels" / "bound.h").read_text()
    got = {int(k): float(v) for k, v in
           re.findall(r"RSQRT_KIND == (\d)\n#define EB_RSQRT RC\(([-0-9.e]+)\)", text)}
    assert sorted(got) == [0, 1, 2, 3, 4, 5, 6]
    for kind, (name, measured) in RSQRT_BOUNDS.items():
        assert got[kind] >= measured, name
    assert got[4] >= 2 * 2.0 ** -23   # the gpu target's built-in: OpenCL's 2 ulp


def test_bound_off_is_the_plain_program():
    v = Variant(precision="fast", model="blinn-phong", has_point=True).canonical()
    assert "-DERROR_BOUND" not in v.build_options() and "-DGROUP_LIST" not in v.build_options()
    on = Variant(precision="fast", model="blinn-phong", has_point=True, error_bound=True)
    assert sorted(on.build_options()) == sorted(v.build_options() + ("-DERROR_BOUND",))


@pytest.fixture(scope="module")
def issue_demo():
    """issue 22's scene: demo_scene(480, 300, lights=32), Blinn-Phong, ambient 0.2"""
    g, mats, lights, _ = pp.scene.demo_scene(480, 300, lights=32)
    return g, mats, lights, pp.reference.shade(g, mats, lights, **DEMO)


@pytest.mark.parametrize("precision", ["fast", "float32", "float64"])
def test_demo_frame_bound_is_tight(shader, issue_demo, precision):
    g, mats, lights, ref = issue_demo
    img, bound = shader.shade(g, mats, lights, precision=precision, error_bound=True, **DEMO)
    err = np.abs(img - ref).max(axis=-1)
    assert np.all(err <= bound)
    if precision != "float64":   # issue 22's target: within 30x of the measured max error
        assert bound.max() <= 30 * err.max(), (bound.max(), err.max())


def test_auto_default_tolerance_runs_a_float32_mode(shader, demo):
    g, mats, lights, ref = demo
    img = shader.shade(g, mats, lights, precision="auto", **DEMO)
    assert shader.last_precision.split("+")[0] == "fast"
    assert "float64" not in shader.last_precision
    assert shader.last_error_bound <= pp.precision.DEFAULT_TOLERANCE
    assert np.abs(img - ref).max() <= shader.last_error_bound


@pytest.mark.parametrize("tolerance", [1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9])
def test_auto_never_exceeds_the_tolerance(shader, demo, tolerance):
    g, mats, lights, ref = demo
    img = shader.shade(g, mats, lights, precision="auto", tolerance=tolerance, **DEMO)
    assert np.abs(np.asarray(img, np.float64) - ref).max() <= tolerance, shader.last_precision
    assert shader.last_error_bound <= tolerance


def test_auto_escalates_tiles_and_says_so(shader, demo):
    g, mats, lights, ref = demo
    shader.shade(g, mats, lights, precision="auto", tolerance=1e-4, **DEMO)
    assert re.fullmatch(r"fast(\+float(32|64) on [0-9.]+% of tiles)+", shader.last_precision)


def test_groups_of_tiles():
    from pyphongcl.passes.bound import groups_of_tiles

    # 20x5 image, 8x4 tiles (3 x 2), 16-pixel groups: tile 1 is x 8..15, y 0..3
    g = groups_of_tiles([1], 3, (8, 4), 20, 5, 16, False)
    want = sorted({(y * 20 + x) // 16 for y in range(4) for x in range(8, 16)})
    assert g.tolist() == want
    assert groups_of_tiles([4], 3, (8, 4), 20, 5, 1, False).tolist() == [88 + i for i in range(8)]
    assert groups_of_tiles([2, 5], 3, (8, 4), 20, 5, 1, True).tolist() == [2, 5]


def test_error_bound_arguments(shader, demo):
    g, mats, lights, _ = demo
    with pytest.raises(ValueError, match="error_bound"):
        shader.shade(g, mats, lights, error_bound=True, output="srgb8")
    with pytest.raises(TypeError, match="error_bound"):
        shader.shade(g, mats, lights, error_bound="yes")


@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
def test_auto_escalates_culled_frames(shader, model):
    """Tiled culling (cpu: the culling pass's lists; gpu target: one work-group per tile
    building its list) re-shading listed tiles in float32 and float64."""
    g, mats, _, cam = pp.scene.demo_scene(96, 64, lights=4)
    rng = np.random.default_rng(3)
    centre = np.asarray(cam.look_at, np.float64)
    pos = centre + rng.uniform(-3, 3, (48, 3))
    ranged = pp.PointLights(pos, rng.uniform(0.02, 0.1, (48, 3)), range=np.full(48, 4.0))
    kw = dict(model=model, ambient_light=0.2)
    ref = pp.reference.shade(g, mats, ranged, **kw)
    for tol in (1e-4, 1e-5, 2e-6):
        img = shader.shade(g, mats, ranged, precision="auto", tolerance=tol, culling=True, **kw)
        assert shader.last_culling_stats is not None
        assert np.abs(np.asarray(img, np.float64) - ref).max() <= shader.last_error_bound <= tol
    assert "float64" in shader.last_precision or not shader.has_fp64


@pytest.mark.parametrize("portable", [False, True])
@pytest.mark.parametrize("precision", ["fast", "float32"])
def test_bound_holds_on_attenuation_ramps(shader, request, precision, portable):
    """Spot cones with narrow soft rims (inner 20, outer 20.5 to 22 degrees: spot_scale up to
    330) and linear falloffs ending within 1% of the range, lights close to the surface: the
    ramps multiply the absolute error of cos_t and d (the light loop's rsqrt, the positions'
    rounding), which no relative figure covers at a rim's outer end (kernels/bound.h
    eb_spot, eb_linear). portable: the kernels of devices without AVX (RSQRT_KIND 3 in fast
    mode: Mesa's llvmpipe exceeded the bound by 1.6x before the ramps had a term)."""
    if portable:
        request.getfixturevalue("portable_kernels")
    from conftest import assert_within_bound

    g, _ = pp.scene.demo_gbuffer(90, 52, spheres=9, seed=0)
    rng = np.random.default_rng(12)
    valid = np.argwhere(g.material_id >= 0)
    pick = valid[rng.integers(0, len(valid), 60)]
    pos = g.position[pick[:, 0], pick[:, 1]] + g.normal[pick[:, 0], pick[:, 1]] * \
        rng.uniform(0.05, 1.0, (60, 1))
    down = -g.normal[pick[:, 0], pick[:, 1]] + rng.normal(0, 0.3, (60, 3))
    inner = np.full(60, 20.0)
    outer = inner + rng.uniform(0.5, 2.0, 60)
    inten = rng.uniform(0.1, 1.0, (60, 3))
    r = rng.uniform(0.5, 2.0, 60)
    lights = [pp.SpotLights(pos[:30], down[:30], inten[:30], inner[:30], outer[:30]),
              pp.SpotLights(pos[30:], down[30:], inten[30:], inner[30:], outer[30:],
                            range=r[30:], falloff="linear", falloff_start=0.99 * r[30:])]
    mats = pp.scene.demo_materials()
    for model in ("phong", "blinn-phong"):
        ref = pp.reference.shade(g, mats, lights, model=model)
        plain = shader.shade(g, mats, lights, model=model, precision=precision)
        assert_within_bound(shader, g, mats, lights, ref, plain, what=model, model=model,
                            precision=precision)


def _tile_max(plane, tile):
    """(tiles_y, tiles_x) maxima of an (H, W) plane over tiles of (tile_w, tile_h)."""
    (h, w), (tw, th) = plane.shape, tile
    ty, tx = -(-h // th), -(-w // tw)
    pad = np.zeros((ty * th, tx * tw), np.float32)
    pad[:h, :w] = plane
    return pad.reshape(ty, th, tx, tw).max(axis=(1, 3))


@pytest.mark.parametrize("precision", ["fast", "float32", "float64"])
def test_tile_maxima_are_the_planes(shader, precision):
    """The shading launch raises each tile's maximum (kernels/phong.cl raise_tile_maxima):
    equal to the plane's own maxima per tile, for widths that split a work-item's lanes
    across rows and tiles, tiles narrower and wider than the lanes, a frame split across
    launches (the later launches raise the sums), and the frame's bound their largest."""
    if precision == "float64" and not shader.has_fp64:
        pytest.skip("no float64 on this device (fp64)")
    for (w, h, tile, per_launch) in [(100, 37, (8, 4), None), (97, 61, (24, 16), None),
                                     (53, 29, (16, 16), 3)]:
        g, mats, lights, _ = pp.scene.demo_scene(w, h, lights=8)
        s = shader if per_launch is None else pp.Shader(shader.queue,
                                                        max_lights_per_launch=per_launch)
        event, image = s.enqueue_shade(g, mats, lights, precision=precision, tile=tile,
                                       error_bound=True, **DEMO)
        plane, tiles = image.bound.get(s.queue), image.bound.tile_maxima(s.queue)
        what = f"{w}x{h} tile {tile}, lights per launch {per_launch}"
        assert np.array_equal(tiles, _tile_max(plane, tile)), what
        assert s.last_error_bound == float(plane.max()) > 0, what


def test_auto_keeps_the_tiles_it_did_not_reshade(shader, demo):
    """After a re-shading pass the frame's bound is the largest over the tiles: the re-shaded
    tiles' new maxima, the others' own (160 pixels a row: no work-item straddles two tiles,
    so it is the final plane's maximum exactly), and the image meets it."""
    g, mats, lights, ref = demo
    event, image = shader.enqueue_shade(g, mats, lights, precision="auto", tolerance=1e-4,
                                        **DEMO)
    assert "+" in shader.last_precision   # some tiles were re-shaded
    plane = image.bound.get(shader.queue)
    assert shader.last_error_bound == float(plane.max()) <= 1e-4
    img = np.asarray(image.get(), np.float64)
    assert (np.abs(img - ref).max(axis=-1) <= plane).all()
    _, fast = shader.shade(g, mats, lights, precision="fast", error_bound=True, **DEMO)
    assert fast.max() > 1e-4 and (plane <= fast).sum() > 0.9 * plane.size
