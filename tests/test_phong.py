"""kernels/phong.cl against the NumPy float64 reference, over the variants and precision modes."""

from __future__ import annotations

import numpy as np
import pytest

import pyphongcl as pp
from conftest import (PRECISIONS, assert_close, assert_within_bound, device_precisions,
                      random_gbuffer, random_lights, random_materials, skip_float64_if_missing,
                      tolerance)

LIGHT_COUNTS = (1, 7, 64, 1000)


def _check(shader, gbuf, mats, lights, precision, model="phong", n_max=None, **kw):
    ref, weighted = pp.reference.shade_with_condition(gbuf, mats, lights, model=model, **kw)
    img = shader.shade(gbuf, mats, lights, model=model, precision=precision, **kw)
    want = np.float64 if precision == "float64" else np.float32
    assert img.dtype == want and img.shape == (gbuf.height, gbuf.width, 3)
    if n_max is None:
        n_max = max([m.shininess for m in mats] or [0])
        if gbuf.shininess is not None:
            n_max = max(n_max, float(gbuf.shininess.max()))
    assert_close(img, ref, precision, n_max, what=f"{model} {len(mats or [])} mats",
                 weighted=weighted)
    assert_within_bound(shader, gbuf, mats, lights, ref, img, what=f"{model} bound",
                        model=model, precision=precision, **kw)
    return img, ref


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
@pytest.mark.parametrize("n_lights", LIGHT_COUNTS)
def test_point_and_directional_lights(shader, precision, model, n_lights):
    rng = np.random.default_rng(n_lights)
    gbuf = random_gbuffer(rng)
    mats = random_materials(rng, 1)
    lights = random_lights(rng, n_lights, max(1, n_lights // 8))
    _check(shader, gbuf, mats, lights, precision, model, ambient_light=(0.1, 0.2, 0.3),
           background=(0.3, 0.2, 0.1))


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("kind", ["point", "directional"])
@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
def test_material_table_one_light_kind(shader, precision, kind, model):
    rng = np.random.default_rng(7)
    gbuf = random_gbuffer(rng, n_materials=5)
    mats = random_materials(rng, 5, integer_n=False)
    lights = random_lights(rng, 64 if kind == "point" else 0, 9 if kind == "directional" else 0)
    dev = shader.upload(gbuf)
    v = shader.variant(dev, mats, lights, model=model, precision=precision)
    assert v.has_point == (kind == "point") and v.has_directional == (kind == "directional")
    assert v.n_src == pp.variants.SRC_TABLE and v.shininess_int is None
    _check(shader, gbuf, mats, lights, precision, model, ambient_light=(0.2, 0.2, 0.2))


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("energy_conserving", [False, True])
@pytest.mark.parametrize("per_pixel", [("diffuse",), ("ambient", "diffuse", "specular"),
                                       ("ambient", "diffuse", "specular", "shininess"),
                                       ("shininess",)])
def test_per_pixel_channels(shader, precision, energy_conserving, per_pixel):
    rng = np.random.default_rng(len(per_pixel))
    gbuf = random_gbuffer(rng, n_materials=3, per_pixel=per_pixel)
    mats = random_materials(rng, 3)
    lights = random_lights(rng, 16, 2)
    for model in ("phong", "blinn-phong"):
        _check(shader, gbuf, mats, lights, precision, model, ambient_light=(0.3, 0.3, 0.3),
               energy_conserving=energy_conserving)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_albedo_pass_needs_no_material_table(shader, precision):
    rng = np.random.default_rng(3)
    gbuf = random_gbuffer(rng, per_pixel=("ambient", "diffuse", "specular", "shininess"))
    lights = random_lights(rng, 8, 1)
    _check(shader, gbuf, None, lights, precision, "blinn-phong", n_max=100,
           ambient_light=(0.5, 0.5, 0.5))


@pytest.mark.parametrize("precision", PRECISIONS)
def test_per_pixel_ambient_light_and_view(shader, precision):
    rng = np.random.default_rng(11)
    gbuf = random_gbuffer(rng, n_materials=2, view=True, ambient_light=True)
    mats = random_materials(rng, 2)
    lights = random_lights(rng, 7, 3)
    dev = shader.upload(gbuf)
    v = shader.variant(dev, mats, lights, precision=precision)
    assert v.ambient_per_pixel and v.view_per_pixel
    for model in ("phong", "blinn-phong"):
        _check(shader, gbuf, mats, lights, precision, model)


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("energy_conserving", [False, True])
def test_energy_conserving_against_reference(shader, precision, energy_conserving):
    rng = np.random.default_rng(21)
    gbuf = random_gbuffer(rng, n_materials=4)
    mats = random_materials(rng, 4, integer_n=False)
    lights = random_lights(rng, 33, 2)
    for model in ("phong", "blinn-phong"):
        _check(shader, gbuf, mats, lights, precision, model, energy_conserving=energy_conserving)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_float32_input_and_no_background(shader, precision):
    rng = np.random.default_rng(4)
    gbuf = random_gbuffer(rng, background=0.0, dtype=np.float32)
    mats = random_materials(rng, 1)
    dev = shader.upload(gbuf)
    assert not shader.variant(dev, mats, random_lights(rng, 1, 0)).has_background
    _check(shader, gbuf, mats, random_lights(rng, 5, 0), precision)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_no_lights_is_ambient_only(shader, precision):
    rng = np.random.default_rng(9)
    gbuf = random_gbuffer(rng, n_materials=2)
    mats = random_materials(rng, 2)
    img, ref = _check(shader, gbuf, mats, [], precision, ambient_light=(0.4, 0.5, 0.6),
                      background=(1.0, 0.0, 0.5))
    ids = gbuf.material_id
    ka = np.array([m.ambient for m in mats])
    expect = np.where((ids >= 0)[..., None], ka[np.maximum(ids, 0)] * [0.4, 0.5, 0.6],
                      [1.0, 0.0, 0.5])
    np.testing.assert_allclose(img, expect, **tolerance(precision, rtol=1e-6, atol=1e-7))


@pytest.mark.parametrize("size", [(1, 1), (1, 17), (5, 3), (16, 16), (33, 1)])
def test_odd_image_sizes(shader, size):
    """Padding to whole vectors never leaks into the image, whatever H*W mod 16 is."""
    rng = np.random.default_rng(size[0] * 100 + size[1])
    gbuf = random_gbuffer(rng, *size)
    mats = random_materials(rng, 1)
    for precision in device_precisions(shader):
        _check(shader, gbuf, mats, random_lights(rng, 3, 1), precision)
    skip_float64_if_missing(shader)


def test_integer_and_general_exponent_variants_agree(shader):
    """n = 32 compiled as repeated squaring, and n = 32 through the general pow path."""
    rng = np.random.default_rng(2)
    gbuf = random_gbuffer(rng, n_materials=2)
    lights = random_lights(rng, 16, 0)
    m = pp.Material(diffuse=(0.3, 0.3, 0.3), specular=(1, 1, 1), shininess=32)
    dev = shader.upload(gbuf)
    assert shader.variant(dev, [m, m], lights).shininess_int == 32
    other = pp.Material(diffuse=(0.3, 0.3, 0.3), specular=(1, 1, 1), shininess=32.0 + 1e-9)
    general = shader.variant(dev, [m, other], lights)
    assert general.shininess_int is None and general.n_src == pp.variants.SRC_TABLE
    for precision in device_precisions(shader):
        a = shader.shade(dev, [m, m], lights, precision=precision)
        b = shader.shade(dev, [m, other], lights, precision=precision)
        ref = pp.reference.shade(gbuf, [m, m], lights)
        assert_close(a, ref, precision, 32)
        # n = 32 + 1e-9 differs from 32 by ~1e-9 relative: visible at float64's tolerance
        assert_close(b, pp.reference.shade(gbuf, [m, other], lights), precision, 32)
    skip_float64_if_missing(shader)


@pytest.mark.parametrize("precision", ["float32", "fast"])
@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
def test_portable_rsqrt_paths(shader, precision, model, portable_kernels):
    """The kernels as built for devices without AVX-512 (GPUs, other CPUs): the same
    tolerance against the reference (kernels/common.h PYPHONGCL_PORTABLE, tests only)."""
    rng = np.random.default_rng(21)
    gbuf = random_gbuffer(rng, n_materials=2)
    mats = random_materials(rng, 2, integer_n=False)
    _check(shader, gbuf, mats, random_lights(rng, 40, 3), precision, model,
           ambient_light=(0.1, 0.1, 0.1))


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("zero", ["ambient", "diffuse", "specular"])
def test_per_pixel_channel_that_is_all_zero(shader, precision, zero):
    """A per-pixel channel that is zero everywhere drops its term from the variant, but its
    planes still sit in the packed per-pixel buffer: the other channels must be read from
    their own planes (a regression: ks was read from the zero diffuse planes)."""
    rng = np.random.default_rng(31)
    gbuf = random_gbuffer(rng, per_pixel=("ambient", "diffuse", "specular", "shininess"))
    kw = {c: getattr(gbuf, c) for c in ("ambient", "diffuse", "specular", "shininess")}
    kw[zero] = np.zeros_like(kw[zero])
    gbuf = pp.GBuffer(position=gbuf.position, normal=gbuf.normal,
                      camera_position=gbuf.camera_position, material_id=gbuf.material_id,
                      **kw)
    lights = random_lights(rng, 6, 1)
    v = shader.variant(gbuf, None, lights, precision=precision)
    assert v.pixel_planes == 15
    _check(shader, gbuf, None, lights, precision, "blinn-phong", n_max=100,
           ambient_light=(0.3, 0.3, 0.3))
