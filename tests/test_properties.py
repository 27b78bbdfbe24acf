"""Property tests (hypothesis): random G-buffers and lights within the documented domain agree
with the reference to the mode's tolerance; arbitrary inputs never crash the API."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import pyphongcl as pp
from conftest import PRECISIONS, assert_close

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])

# magnitudes that reach the edges of the domain: tiny and huge scales of the same direction
scales = st.sampled_from([1e-30, 1e-12, 1e-3, 1.0, 7.5, 1e3, 1e12, 1e30])


@st.composite
def unit_vectors(draw, count):
    v = draw(hnp.arrays(np.float64, (count, 3), elements=st.floats(-1, 1)))
    # push some towards the axes: near-parallel and anti-parallel to each other
    snap = draw(hnp.arrays(np.bool_, (count,)))
    v[snap] = np.sign(v[snap] + 1e-300) * (np.abs(v[snap]) > 0.5)
    v[np.linalg.norm(v, axis=1) == 0] = (0, 0, 1)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@st.composite
def scenes(draw):
    h, w = draw(st.integers(1, 4)), draw(st.integers(1, 9))
    count = h * w
    normals = draw(unit_vectors(count))
    normals[:, 2] = np.abs(normals[:, 2]) + 1e-3
    normals *= draw(scales)
    pos = draw(hnp.arrays(np.float64, (count, 3), elements=st.floats(-3, 3)))
    pos[:, 2] -= 6.0
    offset = draw(st.sampled_from([0.0, 1e4, 1e7]))
    eye = np.array([0.1, 0.2, 1.0]) + offset
    lp = draw(hnp.arrays(np.float64, (draw(st.integers(0, 6)), 3),
                         elements=st.floats(-8, 8))) + offset
    li = draw(hnp.arrays(np.float64, (lp.shape[0], 3), elements=st.floats(0, 1)))
    dirs = draw(unit_vectors(draw(st.integers(0, 3))))
    di = draw(hnp.arrays(np.float64, (dirs.shape[0], 3), elements=st.floats(0, 1)))
    n = draw(st.sampled_from([0.0, 1.0, 5.0, 32.0, 37.5, 200.0]))
    mat = pp.Material(ambient=(0.1, 0.1, 0.1), diffuse=draw(st.sampled_from([(0.5,) * 3, (0,) * 3])),
                      specular=(0.7, 0.7, 0.7), shininess=n)
    ids = draw(hnp.arrays(np.int32, (count,), elements=st.integers(-1, 0)))
    g = pp.GBuffer(position=(pos + offset).reshape(h, w, 3), normal=normals.reshape(h, w, 3),
                   camera_position=eye, material_id=ids.reshape(h, w))
    lights = [pp.PointLights(lp, li), pp.DirectionalLights(dirs, di) if len(dirs) else None]
    return g, mat, [x for x in lights if x is not None], n


def well_conditioned(g, lights):
    """False where the model itself is discontinuous within rounding: S jumps from 0 to
    base^n at N.L = 0 (to 1 for n = 0), so a light at |N.L| < 1e-4 may be switched on or off
    by float32 rounding; and N.H is undefined near L = -V. (README: the conventions.)"""
    valid = g.valid_mask().reshape(-1)
    P = g.position.reshape(-1, 3)[valid]
    N = g.normal.reshape(-1, 3)[valid]
    N = N / np.linalg.norm(N, axis=1, keepdims=True)
    V = g.camera_position - P
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    Ls = []
    for s in lights:
        if isinstance(s, pp.PointLights):
            L = s.position[None, :, :] - P[:, None, :]
            Ls.append(L / np.maximum(np.linalg.norm(L, axis=-1, keepdims=True), 1e-300))
        else:
            Ls.append(np.broadcast_to(s.to_light[None], (len(P), len(s), 3)))
    if not Ls or not len(P):
        return True
    L = np.concatenate(Ls, axis=1)
    ndl = np.einsum("pkc,pc->pk", L, N)
    half = np.linalg.norm(L + V[:, None, :], axis=-1)
    return bool(np.all(np.abs(ndl) > 1e-4) and np.all(half > 1e-3))


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
@SETTINGS
@given(scene=scenes())
def test_random_scenes_match_the_reference(shader, precision, model, scene):
    g, mat, lights, n = scene
    assume(well_conditioned(g, lights))
    ref = pp.reference.shade(g, mat, lights, ambient_light=(1, 1, 1), model=model)
    img = shader.shade(g, mat, lights, ambient_light=(1, 1, 1), model=model,
                       precision=precision)
    # per light term the absolute floor scales with the light count (sums of rounded terms)
    n_lights = sum(len(s) for s in lights)
    slack = max(n_lights, 1)
    assert_close(img / slack, ref / slack, precision, n_max=n)


dtypes = st.sampled_from([np.float16, np.float32, np.float64, np.int32, np.uint8, np.bool_,
                          np.complex64, object])


@st.composite
def arbitrary_arrays(draw):
    shape = draw(st.lists(st.integers(0, 4), min_size=0, max_size=4).map(tuple))
    dtype = draw(dtypes)
    if dtype is object:
        return np.empty(shape, dtype=object)
    return draw(hnp.arrays(dtype, shape))


GBUFFER_ARGUMENTS = ("position", "normal", "camera_position", "material_id", "diffuse")


@st.composite
def gbuffer_inputs(draw):
    """{argument: array} for pp.GBuffer: arbitrary arrays, or arrays of the shapes it accepts
    ((H, W, 3), (H, W) ids, a (3,) camera) with any dtype and value, so that shading them is
    met as well as the rejection."""
    if draw(st.booleans()):
        return {name: draw(arbitrary_arrays()) for name in GBUFFER_ARGUMENTS}
    h, w = draw(st.integers(1, 3)), draw(st.integers(1, 5))
    shapes = {"position": (h, w, 3), "normal": (h, w, 3), "camera_position": (3,),
              "material_id": (h, w), "diffuse": (h, w, 3)}
    out = {}
    for name, shape in shapes.items():
        kinds = ([np.int32, np.int64, np.uint8, np.float64] if name == "material_id" else
                 [np.float64, np.float64, np.float32, np.float32, np.float16, np.int32,
                  np.uint8])
        dtype = draw(st.sampled_from(kinds))
        if name == "material_id" and dtype is not np.float64:
            low = 0 if np.dtype(dtype).kind == "u" else -1   # -1 (background) is not a uint8
            out[name] = draw(hnp.arrays(dtype, shape, elements=st.integers(low, 4)))
        else:
            out[name] = draw(hnp.arrays(dtype, shape))
    return out


@SETTINGS
@given(arrays=gbuffer_inputs())
def test_gbuffer_never_crashes(shader, arrays):
    """A G-buffer from arbitrary arrays either raises TypeError/ValueError naming its
    argument, or shades (four materials, ids up to 3, else a ValueError naming materials) to an
    (H, W, 3) image."""
    try:
        g = pp.GBuffer(**arrays)
    except (TypeError, ValueError) as exc:
        assert re.match(rf"({'|'.join(GBUFFER_ARGUMENTS)})\b", str(exc)), str(exc)
        return
    try:
        img = shader.shade(g, [pp.Material()] * 4, pp.PointLights([(0, 0, 1)], [(1, 1, 1)]))
    except (TypeError, ValueError) as exc:
        assert re.match(rf"({'|'.join(GBUFFER_ARGUMENTS)}|materials)\b", str(exc)), str(exc)
        return
    assert img.shape == g.shape + (3,) and img.dtype == np.float32


def _light_count(arr):
    """The number of lights an accepted (K, 3) or single (3,) array stands for."""
    arr = np.asarray(arr)
    return 1 if arr.ndim == 1 and arr.size else (arr.shape[0] if arr.ndim else -1)


@st.composite
def light_inputs(draw):
    """(position or direction, intensity): arbitrary arrays, or (3,) / (K, 3) arrays of any
    dtype and value with the same K, the shapes a light set accepts, so that the accepting
    branch of test_lights_never_crash is met as well as the rejecting one."""
    if draw(st.booleans()):
        return draw(arbitrary_arrays()), draw(arbitrary_arrays())
    shape = draw(st.sampled_from([(3,), (0, 3), (1, 3), (2, 3)]))
    out = []
    for _ in range(2):
        dtype = draw(st.sampled_from([np.float64, np.float64, np.float32, np.float16, np.int32,
                                      np.uint8, np.bool_, object]))
        out.append(np.empty(shape, dtype=object) if dtype is object
                   else draw(hnp.arrays(dtype, shape)))
    return tuple(out)


@SETTINGS
@given(arrays=light_inputs())
def test_lights_never_crash(arrays):
    """A light set from arbitrary arrays either raises TypeError/ValueError naming its
    argument, or holds finite float64 (K, 3) arrays, K the number of rows given, intensities
    >= 0 and directions of unit length."""
    pos, inten = arrays
    for make, vec_name in ((pp.PointLights, "position"), (pp.DirectionalLights, "direction")):
        kind = make.__name__
        try:
            lights = make(pos, inten)
        except (TypeError, ValueError) as exc:
            # "Kind.position: ...", "Kind.intensity: ..." or "Kind: position has ... intensity"
            msg = str(exc)
            named = re.match(rf"{kind}(\.({vec_name}|intensity))?: ", msg)
            assert named and (named.group(1) or (vec_name in msg and "intensity" in msg)), msg
            continue
        k = _light_count(pos)
        assert len(lights) == k == _light_count(inten), (kind, pos.shape, inten.shape)
        vec = getattr(lights, vec_name)
        for name, arr in ((vec_name, vec), ("intensity", lights.intensity)):
            assert arr.dtype == np.float64 and arr.shape == (k, 3), (kind, name, arr.dtype,
                                                                     arr.shape)
            assert np.all(np.isfinite(arr)), (kind, name, arr)
        assert np.all(lights.intensity >= 0), (kind, lights.intensity)
        if make is pp.DirectionalLights:
            np.testing.assert_allclose(np.linalg.norm(vec, axis=1), 1.0, rtol=1e-15)


def test_directions_of_any_finite_nonzero_length_normalise():
    want = np.array([[2 ** -0.5, 2 ** -0.5, 0.0]])
    for scale in (1e-200, 1e200):
        d = [[scale, scale, 0.0]]
        got = [pp.DirectionalLights(d, [(1, 1, 1)]).direction,
               pp.SpotLights([(0, 0, 0)], d, [(1, 1, 1)], 10, 20).direction]
        for g in got:
            np.testing.assert_allclose(g, want, rtol=1e-15)
