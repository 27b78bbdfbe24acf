"""pyphongcl/passes/upload.py: the G-buffer's planes and checks, 16 pixels a work-item
(planarize16, CPU devices) exactly as one pixel a work-item (planarize, GPUs)."""

from __future__ import annotations

import warnings

import numpy as np
import pyopencl as cl
import pytest

import pyphongcl as pp
from conftest import skip_float64_if_missing
from pyphongcl.passes import upload as up


def _planes(shader, gbuf, dtype, vectors, monkeypatch):
    """Every plane of `gbuf` uploaded for `dtype` and what the checks found, with the kernel
    `vectors` picks."""
    monkeypatch.setattr(up, "target_for", lambda device: "cpu" if vectors else "gpu")
    dev = shader.upload(gbuf, precision="float64" if dtype == np.float64 else "float32")
    planes = dev.planes(dtype)
    q = shader.queue
    out = {}
    for name in planes:
        buf = planes[name]
        host = np.empty(buf.size // (4 if name == "ids" else np.dtype(dtype).itemsize),
                        np.int32 if name == "ids" else dtype)
        cl.enqueue_copy(q, host, buf, is_blocking=True)
        # not the slack after the planes (never written): ids and position carry some
        slack = {"ids": len(host) - dev.plane, "position": len(host) - 3 * dev.plane}
        out[name] = host[:len(host) - slack.get(name, 0)]
    found = (planes.max_id, planes.has_background, dict(planes.positive), dict(planes.maximum),
             planes.zero_view, planes.nonfinite_count)
    return out, found


def _gbuffer(rng, h, w, in_dtype, extremes):
    n = h * w
    pos = rng.normal(size=(n, 3)) * 10
    nrm = rng.normal(size=(n, 3))
    view = rng.normal(size=(n, 3))
    ids = rng.integers(-1, 3, size=n).astype(np.int32)
    diffuse = rng.random((n, 3))
    shin = 1 + 60 * rng.random(n)
    if extremes:
        k = rng.choice(n, size=n // 3, replace=False)
        nrm[k[0::6]] *= 1e-30
        nrm[k[1::6]] *= 1e30
        nrm[k[2::6]] = 0.0
        view[k[3::6]] = 0.0                    # zero view vectors (counted)
        pos[k[4::6], 1] = np.nan                # non-finite: background with the option
        diffuse[k[5::6], 0] = 0.0               # zero colours: no positive value there
        if in_dtype == np.float64:
            nrm[k[0::12]] *= 1e-285             # 1e-315: a subnormal largest component
            nrm[k[1::12]] *= 1e277              # ~1e307: past float32, 2^1023 for some
            pos[k[2::12], 0] = 1e39             # finite in float64, inf as float32
    arrays = dict(position=pos, normal=nrm, view=view, diffuse=diffuse)
    arrays = {k: v.astype(in_dtype).reshape(h, w, 3) for k, v in arrays.items()}
    return pp.GBuffer(**arrays, shininess=shin.astype(in_dtype).reshape(h, w),
                      material_id=ids.reshape(h, w), nonfinite="background")


@pytest.mark.parametrize("in_dtype", [np.float32, np.float64])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("size", [(4, 4), (5, 7), (37, 53)])   # tails: 16, 35, 1961 pixels
@pytest.mark.parametrize("extremes", [False, True])
def test_sixteen_pixels_a_work_item_as_one(shader, monkeypatch, in_dtype, dtype, size, extremes):
    if dtype == np.float64 and not shader.has_fp64:
        pytest.skip("float64 planes: the device has no cl_khr_fp64")
    g = _gbuffer(np.random.default_rng(size[0] * size[1]), *size, in_dtype, extremes)
    one, found_one = _planes(shader, g, dtype, False, monkeypatch)
    sixteen, found_sixteen = _planes(shader, g, dtype, True, monkeypatch)
    assert found_sixteen == found_one
    assert one.keys() == sixteen.keys()
    for name in one:
        np.testing.assert_array_equal(sixteen[name], one[name], err_msg=name)
    if extremes and size[0] * size[1] > 1000:   # the cases were there: background, zero view
        assert found_one[5] > 0 and found_one[4]


@pytest.mark.parametrize("in_dtype", [np.float32, np.float64])
def test_sixteen_pixels_a_work_item_count_as_one(shader, monkeypatch, in_dtype):
    """The counters behind the upload's errors (device arrays: a host array is checked on
    the host first): the same counts, so the same messages."""
    import pyopencl.array as cla
    if in_dtype == np.float64 and not shader.has_fp64:
        pytest.skip("float64 device arrays: the device has no cl_khr_fp64")
    rng = np.random.default_rng(3)
    for bad in ("negative", "nonfinite"):
        g = _gbuffer(rng, 9, 31, in_dtype, False)
        d = np.array(g.diffuse)
        k = rng.choice(d.shape[0] * d.shape[1], size=23, replace=False)
        d.reshape(-1, 3)[k, 1] = -0.25 if bad == "negative" else np.inf
        arrays = dict(position=g.position, normal=g.normal, view=g.view, diffuse=d,
                      shininess=g.shininess, material_id=g.material_id)
        g = pp.GBuffer(**{k: cla.to_device(shader.queue, np.ascontiguousarray(v))
                          for k, v in arrays.items()})
        messages = []
        for vectors in (False, True):
            with pytest.raises(ValueError) as err:
                _planes(shader, g, np.float32, vectors, monkeypatch)
            messages.append(str(err.value))
        assert messages[0] == messages[1] and "diffuse" in messages[0]


@pytest.mark.parametrize("channel", ["position", "diffuse"])
def test_finite_beyond_float32_says_so_at_float32_and_shades_at_float64(shader, channel):
    """A finite float64 value past float32's range is inf in a float32 upload: the error
    says that it may be such a value and which precision keeps it, with no NumPy overflow
    warning from the cast before it; precision='float64' shades the pixel."""
    pos = np.zeros((1, 2, 3))
    pos[..., 2] = -1.0
    nrm = np.zeros((1, 2, 3))
    nrm[..., 2] = 1.0
    diffuse = np.full((1, 2, 3), 0.5)
    {"position": pos, "diffuse": diffuse}[channel][0, 0, 0] = 1e39
    g = pp.GBuffer(position=pos, normal=nrm, diffuse=diffuse, camera_position=(0, 0, 5))
    light = pp.PointLights([(0, 0, 1)], [(1, 1, 1)])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(ValueError, match=rf"^{channel}: 1 non-finite pixel.*beyond "
                                             r"float32's range.*precision='float64'"):
            shader.shade(g, [pp.Material()], light, precision="float32")
    skip_float64_if_missing(shader)
    img = shader.shade(g, [pp.Material()], light, precision="float64")
    assert np.isfinite(img[0, 1]).all() and img[0, 1].max() > 0
