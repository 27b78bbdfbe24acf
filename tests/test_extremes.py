"""Numerical behaviour at the extremes, in every precision mode (README: "what holds where")."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pyphongcl as pp

try:
    from bench.accuracy import highlight_scene              # a source checkout
except ImportError:
    from pyphongcl.bench.accuracy import highlight_scene    # the wheel ships bench/ inside
from conftest import (PRECISIONS, assert_close, assert_within_bound, random_gbuffer,
                      random_lights, random_materials, tolerance)

WHITE_SPEC = pp.Material(ambient=(0, 0, 0), diffuse=(0, 0, 0), specular=(1, 1, 1))


def pixels(normal, view, position=None):
    """A 1 x P G-buffer from per-pixel normals and view vectors (float64)."""
    normal = np.asarray(normal, float).reshape(1, -1, 3)
    view = np.asarray(view, float).reshape(1, -1, 3)
    pos = np.zeros_like(normal) if position is None else np.asarray(position, float).reshape(
        1, -1, 3)
    return pp.GBuffer(position=pos, normal=normal, view=view)


def spec_material(n):
    return pp.Material(ambient=(0, 0, 0), diffuse=(0, 0, 0), specular=(1, 1, 1), shininess=n)


def phong_views(target_s, n):
    """View vectors at angles from the mirror direction of L = N = z giving S = target_s."""
    theta = np.arccos(np.clip(np.asarray(target_s) ** (1.0 / n), -1, 1)) if n > 0 else \
        np.linspace(0, 1.4, len(target_s))
    return np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=-1)


SUN = pp.DirectionalLights([(0, 0, -1)], [(1, 1, 1)])
S_TARGETS = np.array([1.0, 0.99, 0.9, 0.5, 0.1, 1e-2, 1e-3])

@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("n", [0.0, 1e-3, 1.0, 128.0, 1e4, 1e6])
@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
def test_exponents(shader, precision, n, model):
    V = phong_views(S_TARGETS, max(n, 1.0))
    g = pixels(np.tile([0, 0, 1.0], (len(V), 1)), V)
    m = spec_material(n)
    ref = pp.reference.shade(g, m, SUN, model=model)
    img = shader.shade(g, m, SUN, model=model, precision=precision)
    assert np.all(np.isfinite(img)) and np.all(img >= 0) and np.all(img <= 1.0)
    if n == 0:
        np.testing.assert_array_equal(img, 1.0)  # S = 1 wherever N.L > 0, no pow(0, 0) NaN
    # every mode holds its tolerance at every exponent (n > 1000: the HIGH_N complement);
    # the specular peak here is Ik * ks = 1
    assert_close(img, ref, precision, n_max=n, peak=1.0)
    assert_within_bound(shader, g, m, SUN, ref, img, what=f"n={n} bound", model=model,
                        precision=precision)
    assert np.all(img[ref > 1e-3] > 0)  # no spurious zeros


#: the targets at n = 1e6 (largest error in units of the specular peak Ik * ks = 1)
TARGET_1E6 = {"float64": 1e-9, "float32": 1e-3, "fast": 1e-2}


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
@pytest.mark.parametrize("mirror_exact", [True, False])
def test_mirror_highlights_at_n_1e6(shader, precision, model, mirror_exact):
    """n = 1e6 on mirror-exact and near-mirror random geometry: float32 <= 1e-3, fast <= 1e-2,
    float64 <= 1e-9 (the classic base gave 0.16 / 0.9 in float32 / fast, 4.7e-9 in float64)."""
    n = 1e6
    g, sun, m = highlight_scene(n, model, mirror_exact)   # bench.accuracy's exponent sweep
    assert shader.variant(g, m, sun, model=model, precision=precision).high_n
    ref = pp.reference.shade(g, m, sun, model=model)
    if mirror_exact:
        np.testing.assert_allclose(ref, 1.0, rtol=1e-9)
    img = shader.shade(g, m, sun, model=model, precision=precision)
    err = np.abs(np.asarray(img, np.float64) - ref).max()
    assert err <= TARGET_1E6[precision], f"{precision} {model}: max error {err:.3g}"


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
def test_base_at_and_above_one_never_exceeds_ks_times_intensity(shader, precision, model):
    rng = np.random.default_rng(0)
    # normals and lights in random directions, viewers exactly on (or rounded off) the mirror
    # direction (Phong) or with H exactly N (Blinn): the computed base is 1 or just above
    N = rng.normal(size=(512, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    L = np.array([0.48, -0.6, 0.64])
    ndl = N @ L
    N[ndl < 0] *= -1
    ndl = np.abs(ndl)
    R = 2 * ndl[:, None] * N - L
    V = R if model == "phong" else 2 * ndl[:, None] * N - L  # mirror: H = N either way
    g = pixels(N, V * rng.uniform(0.5, 2.0, (len(V), 1)))
    for n in (1.0, 7.0, 32.0, 37.5):
        img = shader.shade(g, spec_material(n), pp.DirectionalLights([-L], [(1, 1, 1)]),
                           model=model, precision=precision)
        assert img.max() <= 1.0, f"S exceeded 1 (n={n}): {img.max()!r}"
        assert img.min() > 0.99


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
def test_no_light_behind_or_exactly_at_the_horizon(shader, precision, model):
    N = np.tile([0, 0, 1.0], (4, 1))
    # views on the mirror direction of each light, so specular would be maximal if it leaked
    lights = pp.DirectionalLights([(-1, 0, 0), (-0.6, 0, 0.8), (0, -1, 1e-9), (0, 0, 1)],
                                  np.ones((4, 3)))
    V = np.array([(-1, 0, 0), (-0.6, 0, -0.8), (0, 1, 1e-9), (0, 0, 1.0)])
    m = pp.Material(ambient=(0, 0, 0), diffuse=(1, 1, 1), specular=(1, 1, 1), shininess=0)
    img = shader.shade(pixels(N, V + [0, 0, 1e-3]), m, lights, model=model,
                       precision=precision)
    assert np.all(img == 0.0)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_grazing_light(shader, precision):
    eps = np.array([1e-7, 1e-6, 1e-4])
    L = np.stack([np.sqrt(1 - eps ** 2), np.zeros(3), eps], axis=-1)
    g = pixels(np.tile([0, 0, 1.0], (3, 1)), np.tile([0, 0.2, 1.0], (3, 1)))
    m = pp.Material(ambient=(0, 0, 0), diffuse=(1, 1, 1), specular=(1, 1, 1), shininess=4)
    for i in range(3):
        lights = pp.DirectionalLights([-L[i]], [(1, 1, 1)])
        ref = pp.reference.shade(g, m, lights)
        assert_close(shader.shade(g, m, lights, precision=precision), ref, precision, 4)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_blinn_half_vector_undefined(shader, precision):
    L = np.array([0.6, 0, 0.8])
    g = pixels([(0, 0, 1.0)] * 2, [-L, -L * 1e3])  # L = -V: L + V = 0
    img = shader.shade(g, spec_material(16), pp.DirectionalLights([-L], [(1, 1, 1)]),
                       model="blinn-phong", precision=precision)
    assert np.all(np.isfinite(img)) and np.all(img == 0.0)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_normal_lengths(shader, precision):
    rng = np.random.default_rng(1)
    unit = rng.normal(size=(64, 3))
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    unit[:, 2] = np.abs(unit[:, 2])
    V = np.tile([0.1, 0.2, 1.0], (64, 1))
    lights = pp.DirectionalLights([(0.3, -0.2, -1)], [(1, 1, 1)])
    m = pp.Material(ambient=(0.1, 0.1, 0.1), diffuse=(0.6, 0.6, 0.6), specular=(0.5, 0.5, 0.5),
                    shininess=20)
    ref = shader.shade(pixels(unit, V), m, lights, ambient_light=(1, 1, 1), precision=precision)
    # float64 normals beyond float32's range are scaled in float64 on the device, before the
    # rounding (1e-310: a subnormal largest component; 1.7e308: one past 2^1023, both ldexp)
    for scale in (1e-20, 1e-30, 1e20, 1e30, 1e-300, 1e300, 1e-310, 1.7e308):
        img = shader.shade(pixels(unit * scale, V), m, lights, ambient_light=(1, 1, 1),
                           precision=precision)
        assert_close(img, ref, precision, 20, what=f"|N| = {scale}")
    zero = shader.shade(pixels(np.zeros((64, 3)), V), m, lights, ambient_light=(1, 1, 1),
                        precision=precision)
    np.testing.assert_allclose(zero, 0.1, **tolerance(precision, rtol=1e-6))  # ambient only


@pytest.mark.parametrize("precision", PRECISIONS)
def test_light_at_near_and_far_distances(shader, precision):
    P = np.array([[0.5, -0.25, -2.0]] * 3)
    N = np.tile([0.0, 0.6, 0.8], (3, 1))
    g = pp.GBuffer(position=P.reshape(1, 3, 3), normal=N.reshape(1, 3, 3),
                   camera_position=(0, 0, 0))
    m = pp.Material(ambient=(0.25, 0.25, 0.25), diffuse=(0.6, 0.6, 0.6),
                    specular=(0.4, 0.4, 0.4), shininess=8)
    bound = 0.25 + 1.0 * (0.6 + 0.4) + 1e-6
    for offset in (0.0, 1e-20, 1e-30):
        lights = pp.PointLights(P[:1] + [0, offset, offset], [(1, 1, 1)])
        img = shader.shade(g, m, lights, ambient_light=(1, 1, 1), precision=precision)
        assert np.all(np.isfinite(img)) and np.all(img >= 0.25 - 1e-6) and np.all(img <= bound)
        if offset == 0.0:  # exactly at the point: no direction, no contribution
            np.testing.assert_allclose(img, 0.25, **tolerance(precision, rtol=1e-6))
    direction = np.array([0.2, 0.7, 0.3])
    direction /= np.linalg.norm(direction)
    for dist in (1e20, 1e30):
        far = pp.PointLights([direction * dist], [(1, 1, 1)])
        sun = pp.DirectionalLights([-direction], [(1, 1, 1)])
        img = shader.shade(g, m, far, ambient_light=(1, 1, 1), precision=precision)
        assert_close(img, pp.reference.shade(g, m, sun, ambient_light=(1, 1, 1)), precision, 8)


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("offset", [1e4, 1e6, 1e8])
def test_translated_scene_shades_the_same(shader, precision, offset):
    rng = np.random.default_rng(2)
    h, w = 8, 16
    P = np.dstack([rng.uniform(-1, 1, (h, w)), rng.uniform(-1, 1, (h, w)),
                   rng.uniform(-4, -3, (h, w))])
    N = rng.normal(size=(h, w, 3))
    N[..., 2] = np.abs(N[..., 2])
    lp = rng.uniform(-3, 3, (16, 3))
    li = rng.uniform(0, 0.2, (16, 3))
    m = pp.Material(ambient=(0, 0, 0), diffuse=(0.7, 0.7, 0.7), specular=(0.5, 0.5, 0.5),
                    shininess=32)
    shift = np.array([offset, -0.5 * offset, 0.25 * offset])
    base = pp.reference.shade(pp.GBuffer(position=P, normal=N, camera_position=(0, 0, 1)),
                              m, pp.PointLights(lp, li))
    moved = pp.GBuffer(position=P + shift, normal=N, camera_position=shift + [0, 0, 1])
    img = shader.shade(moved, m, pp.PointLights(lp + shift, li), precision=precision)
    # the translated positions are exact in float64 up to offset * 2^-53: use the
    # translated reference where that matters, the original image elsewhere
    ref = pp.reference.shade(moved, m, pp.PointLights(lp + shift, li))
    assert_close(img, ref, precision, 32)
    assert_close(ref, base, "float64" if offset < 1e6 else "float32", 32)


def test_world_coordinates_lose_precision_without_the_origin_shift(shader):
    """What the camera-relative frame buys: at 1e6 from the origin float32 world coordinates
    resolve positions to 0.06, and the image is visibly wrong."""
    rng = np.random.default_rng(3)
    shift = np.array([1e6, 0, 0])
    P = np.dstack([rng.uniform(-1, 1, (8, 8)), rng.uniform(-1, 1, (8, 8)),
                   np.full((8, 8), -3.0)]) + shift
    g = pp.GBuffer(position=P, normal=np.tile([0, 0, 1.0], (8, 8, 1)),
                   camera_position=shift + [0, 0, 1])
    lights = pp.PointLights(shift + [[0.5, 0.5, -2.5]], [(1, 1, 1)])
    m = pp.Material(diffuse=(1, 1, 1), specular=(1, 1, 1), shininess=64)
    ref = pp.reference.shade(g, m, lights)
    shifted = shader.shade(shader.upload(g), m, lights)
    world = shader.shade(shader.upload(g, origin=(0, 0, 0)), m, lights)
    assert_close(shifted, ref, "float32", 64)
    assert np.abs(world - ref).max() > 100 * np.abs(shifted - ref).max()


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("origin", [(0.0, 0.0, 0.0), (5.0, -3.0, 2.0)])
def test_any_origin_near_the_scene_gives_the_same_image(shader, precision, origin):
    # the origin only changes the frame: the camera moves with it (kernel uniforms)
    rng = np.random.default_rng(9)
    gbuf = random_gbuffer(rng)
    mats, lights = random_materials(rng, 1), random_lights(rng, 12, 2)
    ref, weighted = pp.reference.shade_with_condition(gbuf, mats, lights, model="blinn-phong")
    img = shader.shade(shader.upload(gbuf, origin=origin), mats, lights, model="blinn-phong",
                       precision=precision)
    # positions up to ~10 units from this origin instead of ~6 from the camera: up to 2x the
    # input rounding of the default frame
    assert_close(img, ref, precision, 2 * mats[0].shininess, weighted=weighted)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_tiny_and_huge_intensities(shader, precision):
    rng = np.random.default_rng(4)
    g = pixels(np.tile([0, 0, 1.0], (16, 1)), rng.uniform(-0.3, 0.3, (16, 3)) + [0, 0, 1],
               position=rng.uniform(-1, 1, (16, 3)))
    m = pp.Material(ambient=(0, 0, 0), diffuse=(0.5, 0.5, 0.5), specular=(0.5, 0.5, 0.5),
                    shininess=10)
    pos = rng.uniform(-2, 2, (8, 3)) + [0, 0, 4]
    for scale in (1e-30, 1e30, 1e36):
        lights = pp.PointLights(pos, np.full((8, 3), scale))
        img = shader.shade(g, m, lights, precision=precision)
        ref = pp.reference.shade(g, m, lights)
        assert np.all(np.isfinite(img))
        if scale < 1e-20:
            # products near 1e-30 stay normal floats; results below 1.2e-38 would be flushed
            assert_close(img / scale, ref / scale, precision, 10)
        else:
            assert_close(img / scale, ref / scale, precision, 10)
    # beyond float32: reported, never silent (float64 images hold it, float32 ones do not)
    big = pp.PointLights(pos, np.full((8, 3), 3e38))
    if precision == "float64":
        img = shader.shade(g, m, big, precision=precision)
        assert img.dtype == np.float64 and np.isfinite(img).all() and img.max() > 3.4e38
        with pytest.warns(RuntimeWarning, match="overflowed float32"):
            shader.shade(g, m, big, precision=precision, out_dtype=np.float32)
    else:
        with pytest.warns(RuntimeWarning, match="overflowed float32"):
            shader.shade(g, m, big, precision=precision)


def test_blocked_summation_over_many_dim_lights(shader):
    """10^5 dim lights: float32 error of one long sum against the blocked sum."""
    rng = np.random.default_rng(5)
    k = 100_000
    g = pixels(np.tile([0, 0, 1.0], (16, 1)), np.tile([0, 0, 1.0], (16, 1)),
               position=rng.uniform(-1, 1, (16, 3)))
    lights = pp.DirectionalLights(rng.normal(size=(k, 3)) + [0, 0, -3],
                                  rng.uniform(0.5, 1.0, (k, 3)) / k)
    m = pp.Material(ambient=(0, 0, 0), diffuse=(1, 1, 1), specular=(0, 0, 0))
    ref = pp.reference.shade(g, m, lights)
    plain = pp.Shader(shader.queue, light_block=0).shade(g, m, lights)
    blocked = shader.shade(g, m, lights)
    err_plain = np.abs(plain / ref - 1).max()
    err_blocked = np.abs(blocked / ref - 1).max()
    eps = 2.0 ** -24
    # worst-case bounds: ~K ulp for one chain, ~(B + K/B) ulp blocked (plus ~10 ulp per term)
    assert err_blocked <= (256 + k / 256 + 10) * eps
    assert err_blocked < err_plain
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert err_plain <= (k + 10) * eps


def _scaled_scene(k):
    """A scene of unit size times k (camera, positions, every light; ranges and inverse-square
    intensities scaled so that the world image is the same at every k) and its lights."""
    rng = np.random.default_rng(11)
    h, w = 6, 12
    P = np.dstack([rng.uniform(-1, 1, (h, w)), rng.uniform(-1, 1, (h, w)),
                   rng.uniform(-4, -3, (h, w))])
    N = rng.normal(size=(h, w, 3))
    N[..., 2] = np.abs(N[..., 2])
    lp = rng.uniform(-3, 3, (6, 3))
    li = rng.uniform(0, 0.3, (6, 3))
    g = pp.GBuffer(position=P * k, normal=N, camera_position=np.array([0, 0.5, 1.0]) * k)
    lights = [pp.PointLights(lp * k, li),
              pp.PointLights(lp[:3] * k, li[:3], range=4.0 * k, falloff="linear",
                             falloff_start=1.0 * k),
              pp.PointLights(lp[3:] * k, li[3:] * k * k, range=6.0 * k,
                             falloff="inverse-square", min_distance=0.05 * k),
              pp.SpotLights(lp[:2] * k, [(0, 0, -1)] * 2, li[:2], inner_angle=20,
                            outer_angle=40, range=8.0 * k),
              pp.DirectionalLights([(0.3, 0.4, 1.0)], [(0.2, 0.2, 0.2)])]
    return g, lights


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("culling", [False, True])
def test_scene_size_does_not_matter(shader, precision, culling):
    """Shading is scale invariant, and so are the kernels: the host moves every scene to unit
    size by a power of two (exact). A scene scaled by a power of two shades bit for bit as the
    unit scene; one 1e-20 or 1e20 across within the mode's tolerance of the reference, where
    without the rescaling float32 |L|^2 flushes to 0 or overflows."""
    m = pp.Material(ambient=(0.1, 0.1, 0.1), diffuse=(0.6, 0.5, 0.4), specular=(0.5, 0.5, 0.5),
                    shininess=24)
    g1, l1 = _scaled_scene(1.0)
    unit = shader.shade(g1, m, l1, precision=precision, culling=culling)
    for k in (2.0 ** -66, 2.0 ** -40, 2.0 ** 40, 2.0 ** 66):
        gk, lk = _scaled_scene(k)
        np.testing.assert_array_equal(shader.shade(gk, m, lk, precision=precision,
                                                   culling=culling), unit)
    for k in (1e-20, 1e-10, 1e10, 1e20):
        gk, lk = _scaled_scene(k)
        ref = pp.reference.shade(gk, m, lk)
        img = shader.shade(gk, m, lk, precision=precision, culling=culling)
        assert_close(img, ref, precision, 24, what=f"scene scaled by {k:g}")
        assert_close(ref, pp.reference.shade(g1, m, l1), "float64", 24)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_tiny_well_posed_scene(shader, precision):
    """Camera 1e-19 and light 1e-20 from the shaded point, unit normal: |L|^2 = 1e-40 is
    below float32's normal range, yet the image is the unit-scene one."""
    g = pp.GBuffer(position=np.array([0.0, 0.0, -1e-19]).reshape(1, 1, 3),
                   normal=np.array([0.0, 0.6, 0.8]).reshape(1, 1, 3), camera_position=(0, 0, 0))
    lights = pp.PointLights([(0.0, 0.0, -1e-19 + 1e-20)], [(1, 1, 1)])
    m = pp.Material(ambient=(0, 0, 0), diffuse=(0.5, 0.5, 0.5), specular=(0.5, 0.5, 0.5),
                    shininess=8)
    ref = pp.reference.shade(g, m, lights)
    assert ref.min() > 0.4   # N.L = 0.8: diffuse 0.4 and a little specular
    assert_close(shader.shade(g, m, lights, precision=precision), ref, precision, 8)
    assert shader.upload(g).scale == 2.0 ** 63   # 2^-round(log2 1e-19)


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
@pytest.mark.parametrize("n", [0.0, 8.0, 1e4])
def test_zero_view_vector_gets_no_specular(shader, precision, model, n):
    """The camera exactly at a shaded point, or a per-pixel view of length 0: no view
    direction, so no specular (S = 0; 1 for n = 0, as 0^0), in the kernel as in the reference;
    only such G-buffers compile the VIEW_ZERO test (the upload's check finds them)."""
    m = pp.Material(ambient=(0.1,) * 3, diffuse=(0.5,) * 3, specular=(0.7,) * 3, shininess=n)
    sun = pp.DirectionalLights([(0.2, -0.3, -1.0)], [(1, 1, 1)])
    N = np.tile([0.0, 0.0, 1.0], (4, 1))
    at_camera = pp.GBuffer(position=np.array([[0, 0, -1.0], [0, 0, 0], [0.5, 0, -2], [0, 0, 0]]
                                             ).reshape(1, 4, 3), normal=N.reshape(1, 4, 3),
                           camera_position=(0, 0, 0))
    views = pp.GBuffer(position=np.zeros((1, 4, 3)), normal=N.reshape(1, 4, 3),
                       view=np.array([[0, 0, 1.0], [0, 0, 0], [0.3, 0, 1], [0, 0, 0]]
                                     ).reshape(1, 4, 3))
    for g in (at_camera, views):
        assert shader.variant(g, m, sun, model=model, precision=precision).view_zero
        ref = pp.reference.shade(g, m, sun, model=model)
        img = shader.shade(g, m, sun, model=model, precision=precision)
        assert_close(img, ref, precision, n, peak=0.7)
        diffuse_only = 0.1 * 0 + 0.5 * np.dot([0, 0, 1.0], -np.array([0.2, -0.3, -1.0])
                                              / np.linalg.norm([0.2, -0.3, -1.0]))
        if n > 0:
            np.testing.assert_allclose(ref[0, 1], diffuse_only, rtol=1e-12)
    ordinary = pp.GBuffer(position=at_camera.position + [0, 0, -1.0], normal=at_camera.normal,
                          camera_position=(0, 0, 0))
    assert not shader.variant(ordinary, m, sun, model=model, precision=precision).view_zero
