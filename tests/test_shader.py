"""Shader: construction, program memoisation, device-resident G-buffers, events."""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
import pytest

import pyphongcl as pp
from pyphongcl import _cl
from conftest import (assert_close, device_precisions, random_gbuffer, random_lights,
                      random_materials, skip_float64_if_missing)


def test_shader_accepts_device_context_and_queue(shader):
    assert pp.Shader(shader.device).device == shader.device
    s = pp.Shader(shader.context)
    assert s.context is shader.context
    s = pp.Shader(shader.queue)
    assert s.queue is shader.queue
    with pytest.raises(TypeError, match="device"):
        pp.Shader(42)


def test_programs_are_built_once_per_context_and_variant(shader, monkeypatch):
    rng = np.random.default_rng(0)
    gbuf = random_gbuffer(rng)
    mats = random_materials(rng, 1)
    shader.shade(gbuf, mats, random_lights(rng, 3, 0))  # warm
    built = []
    real_build = cl.Program.build
    monkeypatch.setattr(cl.Program, "build",
                        lambda self, *a, **k: built.append(1) or real_build(self, *a, **k))
    for _ in range(3):
        shader.shade(gbuf, mats, random_lights(rng, 3, 0))
    other = pp.Shader(shader.context)  # same context: shares the programs
    other.shade(gbuf, mats, random_lights(rng, 5, 0))
    assert built == []


def test_equivalent_scenes_share_one_variant(shader):
    rng = np.random.default_rng(1)
    gbuf = random_gbuffer(rng, n_materials=3)
    dev = shader.upload(gbuf)
    lights = random_lights(rng, 4, 0)
    same = pp.Material(diffuse=(0.5, 0.5, 0.5), specular=(0, 0, 0), shininess=10)
    a = shader.variant(dev, [same] * 3, lights)
    # a table whose entries only differ in shininess, with no specular anywhere: constants
    b = shader.variant(dev, [same, pp.Material(diffuse=(0.5, 0.5, 0.5), specular=(0, 0, 0),
                                               shininess=77.5), same], lights)
    assert a == b and a.build_options() == b.build_options()
    assert not a.has_specular and a.kd_src == pp.variants.SRC_CONST
    # zero-intensity lights are left out entirely
    dark = pp.PointLights(np.ones((5, 3)), np.zeros((5, 3)))
    v = shader.variant(dev, [same] * 3, dark)
    assert not v.has_point and not v.has_diffuse


def test_upload_once_then_only_lights_change(shader):
    rng = np.random.default_rng(2)
    gbuf = random_gbuffer(rng, n_materials=2, per_pixel=("diffuse",))
    mats = random_materials(rng, 2)
    dev = shader.upload(gbuf)
    uploads = shader.upload_count
    planes = dict(dev.planes(np.float32))
    for frame in range(4):
        lights = random_lights(rng, 5 + frame, 1)
        img = shader.shade(dev, mats, lights, precision="float32")
        assert_close(img, pp.reference.shade(gbuf, mats, lights), "float32", 128)
    assert shader.upload_count == uploads, "shading a DeviceGBuffer uploaded the G-buffer again"
    assert all(dev.planes(np.float32)[k] is v for k, v in planes.items())
    # float64 planes are made on first use, once
    skip_float64_if_missing(shader)
    shader.shade(dev, mats, lights, precision="float64")
    after = shader.upload_count
    shader.shade(dev, mats, lights, precision="float64")
    assert shader.upload_count == after


def test_device_gbuffer_belongs_to_its_shader(shader):
    rng = np.random.default_rng(3)
    dev = shader.upload(random_gbuffer(rng))
    other = pp.Shader(shader.device)
    with pytest.raises(ValueError, match="another Shader"):
        other.shade(dev, pp.Material(), None)


def test_pyopencl_arrays_are_used_in_place(shader):
    rng = np.random.default_rng(4)
    host = random_gbuffer(rng, n_materials=2, per_pixel=("specular",), dtype=np.float32)
    q = shader.queue
    dev_arrays = dict(position=cla.to_device(q, host.position),
                      normal=cla.to_device(q, host.normal),
                      material_id=cla.to_device(q, host.material_id),
                      specular=cla.to_device(q, host.specular.astype(np.float32)))
    g = pp.GBuffer(camera_position=host.camera_position, **dev_arrays)
    assert g.on_device
    before = shader.upload_count
    mats = random_materials(rng, 2)
    lights = random_lights(rng, 9, 2)
    img = shader.shade(g, mats, lights)
    assert shader.upload_count == before, "device arrays were copied from the host"
    assert_close(img, pp.reference.shade(host, mats, lights), "float32", 128)


def test_pyopencl_arrays_are_checked_on_the_device(shader):
    q = shader.queue
    pos = np.zeros((4, 4, 3), np.float32)
    nrm = np.ones((4, 4, 3), np.float32)
    nrm[2, 2, 0] = np.nan
    g = pp.GBuffer(position=cla.to_device(q, pos), normal=cla.to_device(q, nrm),
                   camera_position=(0, 0, 1))
    with pytest.raises(ValueError, match="normal"):
        shader.shade(g, pp.Material(), None)
    g = pp.GBuffer(position=cla.to_device(q, pos), normal=cla.to_device(q, nrm),
                   camera_position=(0, 0, 1), nonfinite="background")
    dev = shader.upload(g)
    assert dev.nonfinite_count == 1 and dev.has_background
    spec = cla.to_device(q, -np.ones((4, 4, 3), np.float32))
    g = pp.GBuffer(position=cla.to_device(q, pos), normal=cla.to_device(q, np.ones_like(pos)),
                   camera_position=(0, 0, 1), specular=spec)
    with pytest.raises(ValueError, match="specular"):
        shader.upload(g)
    with pytest.raises(TypeError, match="mix"):
        pp.GBuffer(position=cla.to_device(q, pos), normal=np.ones_like(pos),
                   camera_position=(0, 0, 1))


def test_float64_device_arrays_beyond_the_float32_range(shader):
    """Device float64 inputs are rounded to float32 on the device: a normal of length 1e300 is
    scaled first (still a direction), a position beyond 3.4e38 is an error, not an inf."""
    if not shader.has_fp64:
        pytest.skip("precision float64: the device has no cl_khr_fp64")
    q = shader.queue
    pos = np.zeros((2, 8, 3))
    pos[..., 2] = -3.0
    nrm = np.tile([0.0, 0.6, 0.8], (2, 8, 1))
    sun = pp.DirectionalLights([(0.1, -0.5, -1)], [(1, 1, 1)])
    m = pp.Material(diffuse=(0.7, 0.7, 0.7), specular=(0.3, 0.3, 0.3), shininess=8)
    unit = shader.shade(pp.GBuffer(position=pos, normal=nrm, camera_position=(0, 0, 0)), m, sun)
    huge = pp.GBuffer(position=cla.to_device(q, pos), normal=cla.to_device(q, nrm * 1e300),
                      camera_position=(0, 0, 0))
    assert_close(shader.shade(huge, m, sun), unit, "float32", 8)
    far = pos.copy()
    far[1, 3] = (1e39, 0, 0)
    g = pp.GBuffer(position=cla.to_device(q, far), normal=cla.to_device(q, nrm),
                   camera_position=(0, 0, 0))
    with pytest.raises(ValueError, match="position"):
        shader.shade(g, m, sun)


def test_enqueue_returns_event_and_respects_wait_for(shader):
    rng = np.random.default_rng(5)
    gbuf = random_gbuffer(rng)
    mats = random_materials(rng, 1)
    lights = random_lights(rng, 4, 0)
    dev = shader.upload(gbuf)
    user = cl.UserEvent(shader.context)
    event, image = shader.enqueue_shade(dev, mats, lights, wait_for=[user])
    assert isinstance(event, cl.Event)
    assert event.command_execution_status != cl.command_execution_status.COMPLETE
    user.set_status(cl.command_execution_status.COMPLETE)
    event.wait()
    np.testing.assert_array_equal(image.get(), shader.shade(dev, mats, lights))


def test_float64_on_a_device_without_doubles_is_an_error(shader, monkeypatch):
    monkeypatch.setattr(pp.Shader, "has_fp64", property(lambda self: False))
    rng = np.random.default_rng(6)
    with pytest.raises(ValueError, match="float64"):
        shader.shade(random_gbuffer(rng), pp.Material(), None, precision="float64")


def test_kernel_sources_inline_their_headers():
    src = _cl.load_source("phong.cl")
    assert '#include "' not in src
    assert "PYPHONGCL_COMMON_H" in src and "FAST_LOG2_Q" in src


def test_variant_accepts_a_host_gbuffer(shader):
    rng = np.random.default_rng(5)
    gbuf = random_gbuffer(rng, n_materials=2)
    mats = random_materials(rng, 2)
    v = shader.variant(gbuf, mats, random_lights(rng, 3, 0), precision="fast")
    assert v.precision == "fast" and v.has_point and not v.has_directional
    assert v.has_background  # random_gbuffer marks some pixels as background


def test_out_buffer_is_reused_and_checked(shader):
    rng = np.random.default_rng(6)
    gbuf = random_gbuffer(rng)
    mats = random_materials(rng, 1)
    dev = shader.upload(gbuf)
    ev1, img1 = shader.enqueue_shade(dev, mats, random_lights(rng, 4, 1))
    first = img1.get()
    lights2 = random_lights(rng, 6, 0)
    ev2, img2 = shader.enqueue_shade(dev, mats, lights2, out=img1, wait_for=[ev1])
    assert img2.buffer.int_ptr == img1.buffer.int_ptr
    np.testing.assert_array_equal(img2.get(), shader.shade(dev, mats, lights2))
    assert not np.array_equal(first, img2.get())
    if shader.has_fp64:   # else float64 is refused before `out` is looked at
        with pytest.raises(ValueError, match="out:"):
            shader.enqueue_shade(dev, mats, lights2, precision="float64", out=img1)
    small = shader.upload(random_gbuffer(rng, h=4, w=4))
    with pytest.raises(ValueError, match="out:"):
        shader.enqueue_shade(small, mats, lights2, out=img1)
    with pytest.raises(TypeError, match="out:"):
        shader.enqueue_shade(dev, mats, lights2, out=np.zeros((23, 37, 3)))


def test_all_background_groups_get_the_background_exactly(shader):
    # rows of pure background (whole 16-pixel groups skip the light loop) beside lit rows
    rng = np.random.default_rng(8)
    gbuf = random_gbuffer(rng, h=8, w=64, background=0.0)
    ids = np.zeros((8, 64), np.int32)
    ids[:4] = -1
    ids[5, 3] = -1  # a lone background pixel inside a lit group
    gbuf = pp.GBuffer(position=gbuf.position, normal=gbuf.normal,
                      camera_position=gbuf.camera_position, material_id=ids)
    mats, lights = random_materials(rng, 1), random_lights(rng, 8, 1)
    for precision in device_precisions(shader):
        img = shader.shade(gbuf, mats, lights, precision=precision, background=(0.25, 0.5, 1))
        assert np.all(img[:4] == np.float32([0.25, 0.5, 1]))
        assert np.all(img[5, 3] == np.float32([0.25, 0.5, 1]))
        ref = pp.reference.shade(gbuf, mats, lights, background=(0.25, 0.5, 1))
        assert_close(img, ref, precision, mats[0].shininess)
    skip_float64_if_missing(shader)


@pytest.mark.parametrize("culling", [False, True])
def test_lights_split_across_launches_add_up(shader, culling):
    """A frame with more lights than one launch loops over is shaded in several launches that
    add into the image: every light counts, ambient and background once."""
    rng = np.random.default_rng(21)
    g = random_gbuffer(rng, n_materials=2, ambient_light=True)
    mats = random_materials(rng, 2)
    ranged = pp.PointLights(rng.uniform(-4, 4, (45, 3)), rng.uniform(0, 0.05, (45, 3)),
                            range=3.0, falloff="linear")
    lights = random_lights(rng, 7, 3) + [ranged]
    whole = shader.shade(g, mats, lights, ambient_light=0.2, background=(0.1, 0.2, 0.3),
                         culling=culling)
    small = pp.Shader(shader.queue, target=shader.target, max_lights_per_launch=4)
    parts = small.shade(g, mats, lights, ambient_light=0.2, background=(0.1, 0.2, 0.3),
                        culling=culling)
    ref = pp.reference.shade(g, mats, lights, ambient_light=0.2, background=(0.1, 0.2, 0.3))
    assert_close(parts, ref, "float32", 128)
    np.testing.assert_allclose(parts, whole, rtol=2e-6, atol=1e-6)
    if culling:
        stats = small.last_culling_stats
        assert stats.n_ranged == 45 and stats.n_unranged == 10
        np.testing.assert_array_equal(stats.counts, shader.last_culling_stats.counts)


def test_split_keeps_every_light():
    from pyphongcl.passes import shading

    rng = np.random.default_rng(2)
    ranged = pp.PointLights(rng.uniform(-1, 1, (9, 3)), np.ones((9, 3)), range=1.0)
    (pp_, pi), (dl, di), rl = pp.lights.collect_lights(random_lights(rng, 5, 4) + [ranged],
                                                       ranged=True)
    inputs = shading.ShadingInputs(None, pp_, pi, dl, di, rl)
    for max_lights, const_bytes in [(1, None), (4, None), (100, None), (6, 2 * 24), (3, 24)]:
        parts = shading.split(inputs, max_lights, const_bytes)
        assert sum(len(p.point_position) for p in parts) == 5
        assert sum(len(p.dir_to_light) for p in parts) == 4
        assert sum(len(p.ranged) for p in parts) == 9
        for p in parts:
            assert len(p.point_position) + len(p.dir_to_light) + len(p.ranged) <= max_lights
            if const_bytes is not None:
                assert (len(p.point_position) + len(p.dir_to_light)) * 24 <= const_bytes
        np.testing.assert_array_equal(np.concatenate([p.point_position for p in parts]), pp_)
        np.testing.assert_array_equal(np.concatenate([p.ranged.position for p in parts]),
                                      rl.position)
    with pytest.raises(ValueError, match="max_lights_per_launch"):
        pp.Shader(max_lights_per_launch=0)


def test_targets_compile_their_own_kernels(shader):
    rng = np.random.default_rng(8)
    g = random_gbuffer(rng)
    mats, lights = random_materials(rng, 1), random_lights(rng, 3, 1)
    other = "gpu" if shader.target == "cpu" else "cpu"
    s2 = pp.Shader(shader.queue, target=other)
    a, b = shader.variant(g, mats, lights), s2.variant(g, mats, lights)
    assert {a.target, b.target} == {"cpu", "gpu"} and a.build_options() != b.build_options()
    assert {a.lanes, b.lanes} == {1, 16}
    ref = pp.reference.shade(g, mats, lights)
    for s in (shader, s2):
        for precision in ("float32", "fast"):
            assert_close(s.shade(g, mats, lights, precision=precision), ref, precision, 128)
    with pytest.raises(ValueError, match="target"):
        pp.Shader(shader.queue, target="simd")
