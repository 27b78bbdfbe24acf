"""The frame memo (pyphongcl/passes/memo.py): a frame that shades with the same light sets,
materials and G-buffer as the last one reuses its packing and uploads, and any change, an
array edited in place included, is seen: every image equals a fresh Shader's, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

import pyphongcl as pp



def materials(diffuse=(0.7, 0.6, 0.5)):
    """A new list of Materials for the demo's ids (equal values on every call)."""
    return [pp.Material(ambient=(0.1, 0.1, 0.1), diffuse=diffuse, specular=(0.4, 0.4, 0.4),
                        shininess=24.0)] + [
        pp.Material(m.ambient, m.diffuse, m.specular, m.shininess)
        for m in pp.scene.demo_materials()[1:]]


MATS = materials()


@pytest.fixture(scope="module")
def scene():
    gbuf, _ = pp.scene.demo_gbuffer(64, 40, spheres=4, seed=2)
    rng = np.random.default_rng(3)
    valid = np.argwhere(gbuf.material_id >= 0)
    pick = valid[rng.integers(0, len(valid), 80)]
    pos = gbuf.position[pick[:, 0], pick[:, 1]] + 0.3 * gbuf.normal[pick[:, 0], pick[:, 1]]
    return gbuf, pos, rng.uniform(0.1, 0.6, (80, 3)), rng.uniform(0.5, 1.5, 80)


def fresh(shader, dev, *args, **kw):
    """The image of a Shader on the same queue whose memo is empty."""
    return pp.Shader(shader.queue).shade(dev, *args, **kw)


@pytest.mark.parametrize("culling", [True, False])
def test_unchanged_frames_reuse_and_changes_are_seen(shader, scene, culling):
    gbuf, pos, inten, rng_r = scene
    s = pp.Shader(shader.queue)
    dev = s.upload(gbuf)
    ranged = pp.PointLights(pos, inten, range=rng_r, falloff="linear", falloff_start=0.3)
    sun = pp.DirectionalLights([(0.2, -1, -0.3)], [(0.1, 0.1, 0.12)])
    lights = [ranged, sun]
    kw = dict(model="blinn-phong", precision="fast", culling=culling, ambient_light=(0.1,) * 3)
    first = s.shade(dev, MATS, lights, **kw)
    memo = s._memo
    misses = memo.misses
    again = s.shade(dev, materials(), lights, **kw)
    assert memo.misses == misses and memo.hits >= 1     # equal materials, a new list: a hit
    assert np.array_equal(again, first)

    def check(what, *args, **over):
        before = memo.misses
        img = s.shade(dev, *args, **{**kw, **over})
        ref = fresh(shader, dev, *args, **{**kw, **over})
        assert np.array_equal(img, ref), what
        return img, memo.misses - before

    ranged.position[3] += (0.0, 0.2, 0.0)               # edited in place
    img, missed = check("position edited in place", MATS, lights)
    assert missed == 1 and not np.array_equal(img, first)
    ranged.intensity = ranged.intensity * 0.5           # an attribute replaced
    _, missed = check("intensity replaced", MATS, lights)
    assert missed == 1
    sun.intensity[0, 0] = 0.3
    _, missed = check("directional intensity edited", MATS, lights)
    assert missed == 1
    _, missed = check("materials changed", materials((0.2, 0.9, 0.2)), lights)
    assert missed == 1
    _, missed = check("materials back", MATS, lights)
    assert missed == 1
    _, missed = check("ambient changed: new uniforms, the lights kept", MATS, lights,
                      ambient_light=(0.3,) * 3)
    assert missed == 0
    _, missed = check("model changed", MATS, lights, model="phong")
    assert missed == 1
    _, missed = check("a light set added", MATS, lights + [pp.PointLights([(0, 3, 1)],
                                                                         [(0.2, 0.2, 0.2)])])
    assert missed == 1
    _, missed = check("unchanged again", MATS, lights)
    assert missed == 1                                  # back to two sets: packed again
    _, missed = check("and once more", MATS, lights)
    assert missed == 0


def test_another_gbuffer_is_a_miss(shader, scene):
    gbuf, pos, inten, rng_r = scene
    s = pp.Shader(shader.queue)
    lights = pp.PointLights(pos, inten, range=rng_r)
    a = s.upload(gbuf)
    s.shade(a, MATS, lights, culling=True)
    other, _ = pp.scene.demo_gbuffer(64, 40, spheres=4, seed=5)
    b = s.upload(other)
    before = s._memo.misses
    img = s.shade(b, MATS, lights, culling=True)
    assert s._memo.misses == before + 1
    assert np.array_equal(img, fresh(shader, b, MATS, lights, culling=True))
    # float64 and float32 of the same G-buffer keep their own packed lights
    if s.has_fp64:
        f64 = s.shade(b, MATS, lights, culling=True, precision="float64")
        assert f64.dtype == np.float64
        assert np.array_equal(f64, fresh(shader, b, MATS, lights, culling=True,
                                         precision="float64"))
