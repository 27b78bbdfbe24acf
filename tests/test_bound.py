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
    assert sorted(got) == [0, 1, 3, 4, 5, 6, 7]
    for kind, (name, measured) in RSQRT_BOUNDS.items():
        assert got[kind] >= measured, name
    assert got[4] >= 2 * 2.0 ** -23   # the gpu target's built-in: OpenCL's 2 ulp


def test_bound_off_is_the_plain_program():
    v = Variant(precision="fast", model="blinn-phong", has_point=True).canonical()
    assert "-DERROR_BOUND" not in v.build_options() and "-DSELECT_TILES" not in v.build_options()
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


def test_select_bits():
    """SELECT_TILES's threshold: the largest float32 at most the tolerance, as int bits."""
    from pyphongcl.passes.bound import select_bits

    for tol in (1.5e-4, 2e-3, 1e-6, 0.1, 1.0, 2.0 ** -20):
        t = np.array([select_bits(tol)], np.int32).view(np.float32)[0]
        assert float(t) <= tol < float(np.nextafter(t, np.float32(np.inf)))
    with pytest.raises(ValueError, match="select_tiles"):
        Variant(precision="float32", has_point=True, select_tiles=True).canonical()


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


def _selected(tiles_over, w, h, tile, lanes):
    """(h, w) bool: the pixels of the work-items (`lanes` consecutive pixels) that lie in a
    tile of `tiles_over` ((tiles_y, tiles_x) bool): those SELECT_TILES re-shades."""
    tw, th = tile
    y, x = np.divmod(np.arange(w * h), w)
    hit = tiles_over[y // th, x // tw]
    groups = np.zeros(-(-w * h // lanes), bool)
    np.logical_or.at(groups, np.arange(w * h) // lanes, hit)
    return groups[np.arange(w * h) // lanes].reshape(h, w)


def _auto_twice(shader, dev, mats, lights, tol, kw, monkeypatch):
    """[(image, bound plane, blocking reads of the tile maxima)] of two "auto" frames of a
    fresh Shader on `shader`'s queue: the first reads the maxima before each re-shading
    pass, the second enqueues as many at once as the first ran (passes/plan.py)."""
    from pyphongcl.passes.bound import BoundPlanes

    s, reads, out = pp.Shader(shader.queue), [], []
    real = BoundPlanes.tile_maxima
    monkeypatch.setattr(BoundPlanes, "tile_maxima",
                        lambda self, *a, **k: reads.append(1) or real(self, *a, **k))
    for _ in range(2):
        reads.clear()
        event, image = s.enqueue_shade(dev, mats, lights, precision="auto", tolerance=tol, **kw)
        out.append((image.get(), image.bound.get(s.queue), len(reads), s.last_precision,
                    s.last_error_bound))
    return out


@pytest.mark.parametrize("w,h,tile", [(97, 61, (24, 16)), (100, 37, (8, 4)), (160, 100, (16, 16))])
def test_auto_first_pass_selects_its_tiles(shader, w, h, tile, monkeypatch):
    """auto's float32 pass re-shades exactly the work-items in a tile whose fast bound is
    above the tolerance (kernels/phong.cl tiles_over; widths whose work-items straddle tiles
    and rows), enqueued after a read (over the rows of those tiles) or at once (over the
    frame): there the image is float32's, elsewhere fast's, bit for bit; the frame's bound
    covers the final plane and meets the tolerance."""
    g, mats, lights, _ = pp.scene.demo_scene(w, h, lights=16)
    kw = dict(DEMO, tile=tile)
    fast, fast_b = shader.shade(g, mats, lights, precision="fast", error_bound=True, **kw)
    f32, f32_b = shader.shade(g, mats, lights, precision="float32", error_bound=True, **kw)
    over = _tile_max(fast_b, tile)
    tol = float(f32_b.max()) * 1.01   # float32 meets it everywhere: no float64 pass
    assert (over > tol).any() and not (over > tol).all()
    lanes = Variant(precision="float32", target=shader.target).lanes
    sel = _selected(over > tol, w, h, tile, lanes)
    assert not np.array_equal(fast[sel], f32[sel])   # the test can tell them apart
    frames = _auto_twice(shader, shader.upload(g), mats, lights, tol, kw, monkeypatch)
    for (img, plane, reads, ran, bound), want_reads in zip(frames, (2, 1)):
        assert ran.startswith("fast+float32 on ") and "float64" not in ran
        assert reads == want_reads
        assert np.array_equal(img[sel], f32[sel]) and np.array_equal(img[~sel], fast[~sel])
        assert np.array_equal(plane[sel], f32_b[sel])
        assert np.array_equal(plane[~sel], fast_b[~sel])
        assert float(plane.max()) <= bound <= tol


@pytest.mark.parametrize("w,h,tile", [(97, 61, (24, 16)), (100, 37, (8, 4))])
def test_auto_second_pass_selects_its_tiles(shader, w, h, tile, monkeypatch):
    """auto's float64 pass re-shades exactly the work-items in the tiles still above the
    tolerance by the maxima merged after the float32 pass (kernels/phong.cl tiles_over): there
    the image is float64's (stored as float32), elsewhere what the passes before left, bit for
    bit; after reads (its planes made then), and at once on the next frame (they exist)."""
    from pyphongcl.passes.bound import select_bits

    if not shader.has_fp64:
        pytest.skip("no float64 on this device (fp64)")
    g, mats, lights, _ = pp.scene.demo_scene(w, h, lights=16)
    kw = dict(DEMO, tile=tile)
    img = {m: shader.shade(g, mats, lights, precision=m, error_bound=True, **kw)
           for m in ("fast", "float32", "float64")}
    lanes = {m: Variant(precision=m, target=shader.target).lanes for m in img}
    fast_t = _tile_max(img["fast"][1], tile)
    f32_t = _tile_max(img["float32"][1], tile)
    tol = float(np.quantile(f32_t[f32_t > 0], 0.8))   # float32 leaves some tiles above it
    bits = select_bits(tol)
    over = fast_t.view(np.int32) > bits
    sel32 = _selected(over, w, h, tile, lanes["float32"])
    again = _tile_max(np.where(sel32, img["float32"][1], 0), tile)
    merged = np.where(over, again, np.maximum(fast_t, again))
    over64 = merged.view(np.int32) > bits
    assert over64.any() and not over64.all()
    sel64 = _selected(over64, w, h, tile, lanes["float64"])
    want = np.where(sel32[..., None], img["float32"][0], img["fast"][0])
    want = np.where(sel64[..., None], img["float64"][0].astype(np.float32), want)
    dev = shader.upload(g)
    frames = _auto_twice(shader, dev, mats, lights, tol, kw, monkeypatch)
    for (image, plane, reads, ran, bound), want_reads in zip(frames, (3, 1)):
        assert "+float64 on " in ran and reads == want_reads
        assert np.array_equal(image, want)
        assert float(plane.max()) <= bound <= tol


def test_auto_makes_float64_planes_only_where_needed(shader, demo):
    """At a tolerance float32 meets, auto on a fresh G-buffer launches no float64 pass and
    makes no float64 planes (they cost more than a frame)."""
    g, mats, lights, _ = demo
    dev = shader.upload(g)
    shader.shade(dev, mats, lights, precision="auto", tolerance=2e-4, **DEMO)
    assert "float64" not in shader.last_precision and not dev.has_planes(np.float64)
