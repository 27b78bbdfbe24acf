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
    with pytest.raises(ValueError, match="material_id"):
        shader.shade(g, mats[:2], lights)
    with pytest.raises(ValueError, match="material_id"):
        shader.shade(g, None, lights)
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
