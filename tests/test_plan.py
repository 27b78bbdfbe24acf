"""The frame plan (pyphongcl/passes/plan.py): a frame's decisions, made when it is built, and
its passes, run by `run`; Shader.enqueue_shade is one plan per call."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import pyphongcl as pp
from pyphongcl.passes.plan import FramePlan
from conftest import random_gbuffer, random_lights, random_materials, skip_float64_if_missing


def _scene(seed, n_lights=5):
    rng = np.random.default_rng(seed)
    gbuf = random_gbuffer(rng, 16, 24, n_materials=2)
    return gbuf, random_materials(rng, 2), random_lights(rng, n_lights, 1)


def test_one_launch_stores_the_output_format_itself(shader):
    gbuf, mats, lights = _scene(1)
    dev = shader.upload(gbuf)
    plan = FramePlan(shader, dev, mats, lights, precision="fast", output="srgb8")
    assert plan.precision == "fast" and len(plan.parts) == 1
    assert plan.encoded is None and plan.shade_variant.output == "srgb8"
    assert plan.shade_buf is plan.out_buf and plan.dtype == np.uint8
    _, image = plan.run()
    assert np.array_equal(image.get(), shader.shade(dev, mats, lights, precision="fast",
                                                    output="srgb8"))
    with pytest.raises(RuntimeError, match="run already"):   # a plan is one frame
        plan.run()


def test_a_split_frame_sums_in_float_and_encodes_at_the_end(shader):
    gbuf, mats, lights = _scene(2, n_lights=5)
    split = pp.Shader(shader.queue, target=shader.target, max_lights_per_launch=2)
    dev = split.upload(gbuf)
    plan = FramePlan(split, dev, mats, lights, precision="float32", output="linear8")
    assert len(plan.parts) == 3   # 6 lights (5 point, 1 directional), 2 per launch
    assert plan.encoded is not None and plan.encoded.output == "linear8"
    assert plan.shade_variant.output == "float" and plan.shade_buf is not plan.out_buf
    _, image = plan.run()
    assert np.array_equal(image.get(), split.shade(dev, mats, lights, output="linear8"))


def test_a_plan_leaves_the_shader_as_it_was(shader):
    gbuf, mats, _ = _scene(3)
    s = pp.Shader(shader.queue, target=shader.target)
    dev = s.upload(gbuf)
    ranged = pp.PointLights(np.tile([(0.0, 0.0, -4.0)], (40, 1)), np.full((40, 3), 0.02),
                            range=np.full(40, 3.0))
    s.shade(dev, mats, None, precision="float32")
    plan = FramePlan(s, dev, mats, ranged, precision="auto", culling=True)
    plan.run()
    assert plan.tiled and len(plan.tile_lists) == len(plan.parts) == 1
    assert plan.precision in pp.PRECISIONS and plan.error_bound is not None
    assert s.last_precision == "float32" and s.last_tile_lists is None
    # what the Shader reports of a frame is its plan's
    s.shade(dev, mats, ranged, precision="auto", culling=True)
    assert (s.last_precision, s.last_error_bound) == (plan.precision, plan.error_bound)
    assert s.last_culling_stats.counts.sum() == plan.tile_lists[0].stats().counts.sum()


def test_bad_arguments_are_named_before_anything_runs(shader):
    gbuf, mats, lights = _scene(4)
    dev = shader.upload(gbuf)
    for kw, name in ((dict(model="lambert"), "model"), (dict(output="png"), "output"),
                     (dict(precision="half"), "precision"), (dict(tolerance=1e-3), "tolerance"),
                     (dict(precision="auto", tolerance=-1.0), "tolerance"),
                     (dict(culling="sometimes"), "culling"), (dict(ambient_light=(1, 2)),
                                                              "ambient_light")):
        with pytest.raises(ValueError, match=name):
            FramePlan(shader, dev, mats, lights, **kw)
    with pytest.raises(TypeError, match="energy_conserving"):
        FramePlan(shader, dev, mats, lights, energy_conserving="yes")
    with pytest.raises(TypeError, match="out"):
        FramePlan(shader, dev, mats, lights, out=np.zeros(3))


def test_auto_escalating_to_float64_makes_its_planes_once(shader):
    """precision="auto" that picks float64 for a G-buffer uploaded in float32 makes the
    float64 planes on the first such frame, from the host GBuffer (its float64 data: the
    float32 planes widened would carry float32 rounding into a float64 frame, ~1e-8 where
    the bound is ~1e-12), and never again."""
    skip_float64_if_missing(shader)
    rng = np.random.default_rng(5)
    gbuf = random_gbuffer(rng, 16, 16)
    lights = [pp.PointLights(rng.uniform(-3, 3, (8, 3)), np.full((8, 3), 1.0 / 8))]
    mat = pp.Material(ambient=(0.1,) * 3, diffuse=(0.6,) * 3, specular=(0.3,) * 3,
                      shininess=32.0)
    s = pp.Shader(shader.queue, target=shader.target)
    dev = s.upload(gbuf, precision="float32")
    ref = pp.reference.shade(gbuf, mat, lights)
    counts = []
    for _ in range(3):
        before = s.upload_count
        img = s.shade(dev, mat, lights, precision="auto", tolerance=1e-8)
        counts.append(s.upload_count - before)
        assert s.last_precision == "float64" and img.dtype == np.float64
        assert np.abs(img - ref).max() <= s.last_error_bound <= 1e-8
    assert counts[0] > 0 and counts[1:] == [0, 0], counts


def test_the_shader_stays_a_thin_facade():
    """issue 24: the frame's orchestration lives in passes/plan.py; shader.py stays at most
    250 lines with no function over 40 (docstrings count)."""
    path = Path(pp.shader.__file__)
    src = path.read_text()
    assert len(src.splitlines()) <= 250
    long = [(n.name, n.end_lineno - n.lineno + 1) for n in ast.walk(ast.parse(src))
            if isinstance(n, ast.FunctionDef) and n.end_lineno - n.lineno + 1 > 40]
    assert not long, f"{path.name}: functions over 40 lines: {long}"


def test_several_materials_on_a_gbuffer_that_cannot_tell_them_apart_are_refused(shader):
    """A G-buffer read from a file without a material index pass (GBuffer.single_material)
    shaded with several materials: the API refuses as the CLI does (never material 0 for
    every pixel, silently); one material passes."""
    g, mats, lights, _ = pp.scene.demo_scene(16, 12, lights=2)
    g = pp.GBuffer(position=g.position, normal=g.normal, camera_position=g.camera_position)
    g.single_material = "test.exr: no material index pass"
    with pytest.raises(ValueError, match="material: test.exr"):
        shader.shade(g, mats, lights)
    with pytest.raises(ValueError, match="material: test.exr"):
        pp.reference.shade(g, mats, lights)
    np.testing.assert_allclose(shader.shade(g, mats[0], lights),
                               pp.reference.shade(g, mats[0], lights), rtol=1e-4, atol=1e-5)
