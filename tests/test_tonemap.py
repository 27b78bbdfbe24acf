"""pyphongcl.tonemap: the Reinhard and ACES (Narkowicz) curves at known points, their limits
(negative, +inf, NaN), exposure, and the argument checks. Files: tests/test_io.py."""

from __future__ import annotations

import numpy as np
import pytest

from pyphongcl.io import TONEMAPS, aces, reinhard, tone_map
from pyphongcl.tonemap import check_exposure, check_tonemap


def test_reinhard_points():
    x = np.array([0.0, 0.25, 1.0, 3.0, 9.0, 1e30, np.inf, -2.0, -np.inf])
    np.testing.assert_allclose(reinhard(x), [0, 0.2, 0.5, 0.75, 0.9, 1, 1, 0, 0], rtol=1e-15)
    assert np.isnan(reinhard(np.nan))
    assert reinhard(np.float32(1)).dtype == np.float64


def test_aces_points():
    # f(x) = x (2.51 x + 0.03) / (x (2.43 x + 0.59) + 0.14), clipped to [0, 1]
    x = np.array([0.0, 0.18, 1.0, 2.0])
    want = [0.0, 0.18 * 0.4818 / (0.18 * 1.0274 + 0.14), 2.54 / 3.16, 2 * 5.05 / (2 * 5.45 + 0.14)]
    np.testing.assert_allclose(aces(x), want, rtol=1e-14)
    np.testing.assert_allclose(aces(0.18), 0.2669, atol=1e-4)        # mid grey
    np.testing.assert_allclose(aces(1.0), 0.8038, atol=1e-4)         # "1 maps to ~0.8"
    assert aces(10.0) == 1.0 and aces(1e200) == 1.0 and aces(np.inf) == 1.0   # clipped
    assert aces(-1.0) == 0.0 and aces(-np.inf) == 0.0
    assert np.isnan(aces(np.nan))
    grid = np.linspace(0, 50, 20001)
    assert np.all(np.diff(aces(grid)) >= 0)                          # monotone
    assert np.all(np.diff(reinhard(grid)) > 0)


def test_tone_map_exposure_first():
    x = np.array([[0.5, 1.0, 2.0]])
    np.testing.assert_array_equal(tone_map(x), x)                      # "clamp": no curve
    np.testing.assert_array_equal(tone_map(x, "clamp", 1), 2 * x)      # nothing clips here
    np.testing.assert_array_equal(tone_map(x, "reinhard", 1), reinhard(2 * x))
    np.testing.assert_array_equal(tone_map(x, "aces", -1.5), aces(x * 2 ** -1.5))
    assert tone_map(np.float32([1, 2])).dtype == np.float64
    assert TONEMAPS == ("clamp", "reinhard", "aces")


def test_checks():
    assert check_exposure(np.float32(2)) == 2.0 and type(check_exposure(3)) is float
    assert check_exposure(-32) == -32.0
    assert check_tonemap(np.str_("aces")) == "aces"
    with pytest.raises(ValueError, match=r"got 32\.5$"):
        check_exposure(np.float64(32.5))
    with pytest.raises(ValueError, match=r"got 100$"):
        check_exposure(np.int64(100))
    with pytest.raises(TypeError, match=r"exposure: .*got None \(NoneType\)"):
        check_exposure(None)
    with pytest.raises(ValueError, match=r"tonemap: .*got 3$"):
        check_tonemap(3)
