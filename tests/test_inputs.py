"""Bad input: each case raises TypeError/ValueError naming the argument, or works as documented."""

from __future__ import annotations

import numpy as np
import pytest

import pyphongcl as pp

H, W = 4, 5


def arrays(**over):
    rng = np.random.default_rng(0)
    kw = dict(position=rng.normal(size=(H, W, 3)), normal=rng.normal(size=(H, W, 3)),
              camera_position=(0, 0, 5.0))
    kw.update(over)
    return kw


@pytest.mark.parametrize("over, exc, words", [
    (dict(position=np.zeros((H, W))), ValueError, "position"),
    (dict(position=np.zeros((H, W, 4))), ValueError, "position"),
    (dict(position=np.zeros((0, W, 3))), ValueError, "position"),
    (dict(position=np.full((H, W, 3), "a")), TypeError, "position"),
    (dict(position=np.zeros((H, W, 3), complex)), TypeError, "position"),
    (dict(normal=np.zeros((H + 1, W, 3))), ValueError, "normal"),
    (dict(normal=np.zeros((H, W, 3), bool)), TypeError, "normal"),
    (dict(camera_position=(0, 0)), ValueError, "camera_position"),
    (dict(camera_position=(0, np.nan, 0)), ValueError, "camera_position"),
    (dict(camera_position=None), ValueError, "camera_position"),
    (dict(view=np.ones((H, W, 3))), ValueError, "exactly one"),
    (dict(material_id=np.zeros((H, W), float)), TypeError, "material_id"),
    (dict(material_id=np.full((H, W), -2)), ValueError, "material_id"),
    (dict(material_id=np.zeros((W, H), int)), ValueError, "material_id"),
    (dict(diffuse=np.ones((H, W))), ValueError, "diffuse"),
    (dict(specular=-np.ones((H, W, 3))), ValueError, "specular"),
    (dict(shininess=-np.ones((H, W))), ValueError, "shininess"),
    (dict(shininess=np.ones((H, W, 1))), ValueError, "shininess"),
    (dict(ambient_light=np.ones((H, W, 2))), ValueError, "ambient_light"),
    (dict(nonfinite="ignore"), ValueError, "nonfinite"),
])
def test_gbuffer_rejects(over, exc, words):
    with pytest.raises(exc, match=words):
        pp.GBuffer(**arrays(**over))


@pytest.mark.parametrize("channel", ["position", "normal", "diffuse", "shininess"])
def test_nonfinite_raises_naming_the_channel(channel):
    kw = arrays(diffuse=np.ones((H, W, 3)), shininess=np.ones((H, W)))
    kw[channel] = np.array(kw[channel], float)
    kw[channel][1, 2] = np.nan if channel != "shininess" else np.inf
    with pytest.raises(ValueError, match=channel):
        pp.GBuffer(**kw)


def test_nonfinite_background_option_counts_and_masks(shader):
    kw = arrays()
    kw["position"][0, 0, 1] = np.inf
    kw["normal"][2, 3] = np.nan
    g = pp.GBuffer(**kw, nonfinite="background")
    assert g.nonfinite_count == 2
    assert g.material_id[0, 0] == -1 and g.material_id[2, 3] == -1
    img = shader.shade(g, pp.Material(), pp.DirectionalLights([(0, 0, -1)], [(1, 1, 1)]),
                       background=(0.25, 0.5, 0.75))
    np.testing.assert_array_equal(img[0, 0], np.float32([0.25, 0.5, 0.75]))
    assert np.all(np.isfinite(img))


def test_background_pixels_may_hold_anything(shader):
    kw = arrays(material_id=np.zeros((H, W), np.int32))
    kw["material_id"][1, 1] = -1
    kw["position"][1, 1] = np.nan
    kw["normal"][1, 1] = np.inf
    g = pp.GBuffer(**kw)
    img = shader.shade(g, pp.Material(), pp.PointLights([(0, 0, 3)], [(1, 1, 1)]))
    assert np.all(np.isfinite(img)) and np.all(img[1, 1] == 0)


def test_uint8_colours_mean_value_over_255():
    g = pp.GBuffer(**arrays(diffuse=np.full((H, W, 3), 255, np.uint8)))
    assert g.diffuse.max() == 1.0
    m = pp.Material(diffuse=np.array([255, 51, 0], np.uint8))
    np.testing.assert_allclose(m.diffuse, [1.0, 0.2, 0.0])


@pytest.mark.parametrize("kw, exc, words", [
    (dict(ambient=(1, 2)), ValueError, "ambient"),
    (dict(diffuse=(-1, 0, 0)), ValueError, "diffuse"),
    (dict(specular=(np.nan, 0, 0)), ValueError, "specular"),
    (dict(shininess=-1.0), ValueError, "shininess"),
    (dict(shininess=np.inf), ValueError, "shininess"),
    (dict(shininess=(1, 2)), ValueError, "shininess"),
    (dict(diffuse="red"), TypeError, "diffuse"),
])
def test_material_rejects(kw, exc, words):
    with pytest.raises(exc, match=words):
        pp.Material(**kw)


@pytest.mark.parametrize("make, exc, words", [
    (lambda: pp.PointLights(np.zeros((2, 3)), np.ones((3, 3))), ValueError, "intensity"),
    (lambda: pp.PointLights(np.zeros((2, 2)), np.ones((2, 3))), ValueError, "position"),
    (lambda: pp.PointLights([(0, 0, np.nan)], [(1, 1, 1)]), ValueError, "position"),
    (lambda: pp.PointLights([(0, 0, 0)], [(1, np.inf, 1)]), ValueError, "intensity"),
    (lambda: pp.PointLights([(0, 0, 0)], [(1, -1, 1)]), ValueError, "intensity"),
    (lambda: pp.DirectionalLights([(0, 0, 0)], [(1, 1, 1)]), ValueError, "zero length"),
    (lambda: pp.DirectionalLights([(0, 0, 1)], "bright"), TypeError, "intensity"),
])
def test_lights_reject(make, exc, words):
    with pytest.raises(exc, match=words):
        make()


def test_single_light_and_empty_sets():
    assert len(pp.PointLights((1, 2, 3), (1, 1, 1))) == 1
    assert len(pp.PointLights(np.zeros((0, 3)), np.zeros((0, 3)))) == 0
    d = pp.DirectionalLights((0, 0, -10), (1, 1, 1))
    np.testing.assert_allclose(d.direction, [[0, 0, -1]])


def test_shade_rejects_bad_arguments(shader):
    g = pp.GBuffer(**arrays(material_id=np.array([[0, 1, 2, 0, 0]] * H)))
    mats = [pp.Material()] * 3
    lights = pp.PointLights([(0, 0, 3)], [(1, 1, 1)])
    with pytest.raises(ValueError, match="materials: 2 material.*material_id goes up to 2"):
        shader.shade(g, mats[:2], lights)
    with pytest.raises(ValueError, match="materials: an empty list"):
        shader.shade(g, [], lights)
    with pytest.raises(ValueError, match="materials: an empty list"):
        pp.reference.shade(g, [], lights)
    # None: the default material for every pixel, whatever its id (as the reference does)
    np.testing.assert_allclose(shader.shade(g, None, lights), pp.reference.shade(g, None, lights),
                               rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="model"):
        shader.shade(g, mats, lights, model="cook-torrance")
    with pytest.raises(ValueError, match="precision"):
        shader.shade(g, mats, lights, precision="float16")
    with pytest.raises(ValueError, match="ambient_light"):
        shader.shade(g, mats, lights, ambient_light=(1, 1))
    with pytest.raises(ValueError, match="background"):
        shader.shade(g, mats, lights, background=(np.nan, 0, 0))
    with pytest.raises(TypeError, match="lights"):
        shader.shade(g, mats, [lights, "sun"])
    with pytest.raises(TypeError, match="lights"):
        shader.shade(g, mats, np.zeros((3, 3)))
    with pytest.raises(TypeError, match="materials"):
        shader.shade(g, [pp.Material(), (1, 1, 1)], lights)
    with pytest.raises(TypeError, match="gbuffer"):
        shader.shade(np.zeros((4, 4, 3)), mats, lights)
    with pytest.raises(TypeError, match="energy_conserving"):
        shader.shade(g, mats, lights, energy_conserving="yes")


def test_empty_light_list_is_ambient_only(shader):
    g = pp.GBuffer(**arrays())
    m = pp.Material(ambient=(0.5, 0.25, 1.0))
    for lights in (None, [], pp.PointLights(np.zeros((0, 3)), np.zeros((0, 3)))):
        img = shader.shade(g, m, lights, ambient_light=(1, 1, 1))
        np.testing.assert_allclose(img, np.broadcast_to([0.5, 0.25, 1.0], img.shape))


# -- integer colours: uint8 and uint16 are fixed point, other integers are numbers ------------

def test_uint16_colours_mean_value_over_65535():
    full = np.full((H, W, 3), 65535, np.uint16)
    half = np.full((H, W, 3), 32768, np.uint16)
    g = pp.GBuffer(**arrays(diffuse=full, specular=half, ambient=half, ambient_light=full))
    assert g.diffuse.max() == 1.0 and g.ambient_light.max() == 1.0
    np.testing.assert_array_equal(g.specular, 32768 / 65535)
    np.testing.assert_array_equal(g.ambient, 32768 / 65535)
    m = pp.Material(diffuse=np.array([65535, 13107, 0], np.uint16))
    np.testing.assert_allclose(m.diffuse, [1.0, 0.2, 0.0])
    # light intensities follow the same rule as colours (uint8 = value/255 was documented)
    lights = pp.PointLights([(0, 0, 3)], np.array([[65535, 0, 0]], np.uint16))
    np.testing.assert_array_equal(lights.intensity, [[1.0, 0, 0]])


@pytest.mark.parametrize("dtype", [np.int8, np.int16, np.int32, np.int64, np.uint32,
                                   np.uint64])
def test_other_integer_colours_are_numbers(dtype):
    g = pp.GBuffer(**arrays(diffuse=np.full((H, W, 3), 2, dtype)))
    np.testing.assert_array_equal(g.diffuse, 2.0)
    assert pp.Material(diffuse=np.array([2, 0, 1], dtype)).diffuse[0] == 2.0


def test_uint16_diffuse_shades_as_its_float_value(shader):
    rng = np.random.default_rng(3)
    kd16 = rng.integers(0, 65536, size=(H, W, 3)).astype(np.uint16)
    lights = pp.PointLights([(0.5, 1, 4)], [(1, 1, 1)])
    img16 = shader.shade(pp.GBuffer(**arrays(diffuse=kd16)), None, lights)
    img = shader.shade(pp.GBuffer(**arrays(diffuse=kd16 / 65535.0)), None, lights)
    np.testing.assert_array_equal(img16, img)
    assert img16.max() <= 1.0


# -- sRGB-encoded inputs -------------------------------------------------------------------

def _srgb_decode_exact(c):
    """IEC 61966-2-1 inverse transfer function, one Python float at a time."""
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def _same_formula(actual, desired):
    """Equal to the last bit, but for the power: NumPy's float64 ** on AVX-512 hosts (its
    SIMD pow) is within 1 ulp and not always Python's (libm's) rounding."""
    desired = np.asarray(desired)
    linear = desired * 12.92 <= 0.04045
    np.testing.assert_array_equal(actual[linear], desired[linear])
    np.testing.assert_array_max_ulp(actual, desired, maxulp=1)


def test_srgb_to_linear_is_the_iec_formula():
    x = np.linspace(-0.1, 1.2, 1301)
    _same_formula(pp.srgb_to_linear(x), [_srgb_decode_exact(c) for c in x])
    u8 = np.arange(256, dtype=np.uint8)
    _same_formula(pp.srgb_to_linear(u8), [_srgb_decode_exact(k / 255) for k in range(256)])
    u16 = np.array([0, 1, 2650, 2651, 32768, 65535], np.uint16)
    _same_formula(pp.srgb_to_linear(u16), [_srgb_decode_exact(int(k) / 65535) for k in u16])
    assert pp.srgb_to_linear(np.uint8(255)) == 1.0 and pp.srgb_to_linear(0.0) == 0.0
    # known value: sRGB 0.5 is 21.404% linear; 8-bit 128 is 21.586%
    assert abs(pp.srgb_to_linear(0.5) - 0.214041140) < 1e-9
    assert abs(pp.srgb_to_linear(np.uint8(128)) - 0.215860500) < 1e-9
    assert np.isnan(pp.srgb_to_linear(np.nan))
    with pytest.raises(TypeError, match="x"):
        pp.srgb_to_linear(np.array([True]))


def test_srgb_round_trip():
    x = np.linspace(0, 1, 10001)
    np.testing.assert_allclose(pp.srgb_to_linear(pp.linear_to_srgb(x)), x, rtol=0, atol=1e-15)
    # the two segments of the standard meet within 3e-8 (0.04045 / 12.92 != 0.0031308)
    np.testing.assert_allclose(pp.linear_to_srgb(pp.srgb_to_linear(x)), x, rtol=0, atol=5e-8)


def test_gbuffer_srgb_colour_encoding_decodes_integer_colour_images():
    rng = np.random.default_rng(1)
    kd8 = rng.integers(0, 256, size=(H, W, 3)).astype(np.uint8)
    ka16 = rng.integers(0, 65536, size=(H, W, 3)).astype(np.uint16)
    ks = rng.random((H, W, 3)).astype(np.float32)
    ia8 = np.full((H, W, 3), 51, np.uint8)
    g = pp.GBuffer(**arrays(diffuse=kd8, ambient=ka16, specular=ks, ambient_light=ia8),
                   colour_encoding="srgb")
    np.testing.assert_array_equal(g.diffuse, pp.srgb_to_linear(kd8))
    np.testing.assert_array_equal(g.ambient, pp.srgb_to_linear(ka16))
    assert g.specular is ks                              # floats are linear, kept as given
    np.testing.assert_array_equal(g.ambient_light, 0.2)  # an intensity, never decoded
    lin = pp.GBuffer(**arrays(diffuse=kd8))              # default: linear, value/255
    np.testing.assert_array_equal(lin.diffuse, kd8 / 255.0)


def test_gbuffer_srgb_colour_encoding_rejects_what_it_cannot_decode():
    with pytest.raises(ValueError, match="colour_encoding"):
        pp.GBuffer(**arrays(), colour_encoding="sRGB-ish")
    with pytest.raises(ValueError, match="colour_encoding.*diffuse"):
        pp.GBuffer(**arrays(diffuse=np.ones((H, W, 3), np.float32)), colour_encoding="srgb")
    # nothing to decode at all is not an error (generic code may always pass the flag)
    assert pp.GBuffer(**arrays(), colour_encoding="srgb").diffuse is None


@pytest.mark.parametrize("dtype", [np.float16, np.int32, np.int8, np.uint8, np.uint64])
def test_positions_of_any_real_type_are_accepted(dtype):
    """The error text and the behaviour agree: any integer or float type is a real array
    (uint8 positions are numbers, not value/255); bool, complex and text are not."""
    pos = (np.arange(H * W * 3).reshape(H, W, 3) % 7).astype(dtype)
    g = pp.GBuffer(**arrays(position=pos))
    assert g.position.dtype == np.float64
    np.testing.assert_array_equal(g.position, pos.astype(np.float64))


@pytest.mark.parametrize("dtype", [bool, complex, "U2", object])
def test_non_real_positions_name_what_is_accepted(dtype):
    pos = np.zeros((H, W, 3), dtype)
    with pytest.raises(TypeError, match=r"^position: expected a real array \(any integer or "
                                        r"float type"):
        pp.GBuffer(**arrays(position=pos))


def test_material_repr_prints_plain_numbers():
    m = pp.Material(diffuse=np.array([0.25, 0.5, 1.0], np.float32), shininess=np.float64(8))
    text = repr(m)
    assert "np." not in text and "float" not in text
    assert text == ("Material(ambient=(0.0, 0.0, 0.0), diffuse=(0.25, 0.5, 1.0), "
                    "specular=(0.0, 0.0, 0.0), shininess=8.0)")
    again = eval(text, {"Material": pp.Material})
    assert repr(again) == text
