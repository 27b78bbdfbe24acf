"""pyphongcl/lights.py: light sets as the user writes them (validation lives in
test_inputs.py and test_culling.py; here the physical inverse-square light)."""

import numpy as np
import pytest

import pyphongcl as pp
from pyphongcl.lights import PHYSICAL_MIN_DISTANCE

from conftest import assert_close


def test_inverse_square_without_a_range_is_physical():
    p, i = [(0.0, 0.0, 2.0)], [(1.0, 1.0, 1.0)]
    lights = pp.PointLights(p, i, falloff="inverse-square")
    assert lights.ranged and np.all(np.isinf(lights.range))
    np.testing.assert_array_equal(lights.min_distance, [PHYSICAL_MIN_DISTANCE])
    # 1/d^2 exactly: no window, the guard only below min_distance
    d = np.array([1e-6, 1e-3, 0.5, 10.0, 1e6])
    att = pp.reference.attenuation(d, lights.range[0], "inverse-square",
                                   min_distance=lights.min_distance[0])
    want = 1.0 / np.maximum(d, PHYSICAL_MIN_DISTANCE) ** 2
    np.testing.assert_allclose(att, want, rtol=1e-15)
    custom = pp.PointLights(p, i, falloff="inverse-square", min_distance=0.01)
    np.testing.assert_array_equal(custom.min_distance, [0.01])
    with pytest.raises(ValueError, match="min_distance"):
        pp.PointLights(p, i, falloff="inverse-square", min_distance=0.0)
    with pytest.raises(ValueError, match="falloff_start"):
        pp.PointLights(p, i, falloff="inverse-square", falloff_start=0.1)
    with pytest.raises(ValueError, match="needs a range"):
        pp.PointLights(p, i, falloff="linear")


@pytest.mark.parametrize("culling", [False, True])
def test_physical_lights_shade_as_the_reference(shader, culling):
    g, mats, _, _ = pp.scene.demo_scene(48, 32)
    rng = np.random.default_rng(3)
    lights = [pp.PointLights(rng.uniform(-3, 3, (20, 3)) + (0, 2, 0), rng.uniform(0, 1, (20, 3)),
                             falloff="inverse-square"),
              pp.SpotLights([(0.0, 4.0, 2.0)], [(0.0, -1.0, -0.3)], [(2.0, 2.0, 2.0)], 20.0, 35.0,
                            falloff="inverse-square")]
    img = shader.shade(g, mats, lights, culling=culling)
    ref = pp.reference.shade(g, mats, lights)
    assert np.abs(ref).max() > 0.05   # the lights reach the scene
    assert_close(img, ref, "float32", n_max=float(max(m.shininess for m in mats)),
                 what="physical 1/d^2 lights")
    if culling:   # a light without a range is in every tile's list
        stats = shader.last_culling_stats
        counts = stats.counts[stats.valid > 0]
        assert counts.size and np.all(counts == 21)
