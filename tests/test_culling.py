"""Ranged lights and tiled light culling (kernels/cull.cl + the TILED shading kernel): culled
and brute-force shading agree with each other and with the float64 reference in every mode."""

from __future__ import annotations

import numpy as np
import pytest

import pyphongcl as pp
from conftest import (PRECISIONS, TOLERANCES, assert_close, assert_within_bound,
                      tolerance)

MATS = [pp.Material(ambient=(0.1, 0.1, 0.1), diffuse=(0.7, 0.6, 0.5), specular=(0.4, 0.4, 0.4),
                    shininess=24.0)] + pp.scene.demo_materials()[1:]
N_MAX = 256.0


@pytest.fixture(scope="module")
def demo():
    """Spheres on a plane with a sky (structured depth; 90 is not a multiple of 16)."""
    gbuf, _ = pp.scene.demo_gbuffer(90, 52, spheres=9, seed=0)
    return gbuf


def scattered_lights(rng, gbuf, k, r_lo=0.4, r_hi=1.5):
    """k lights just above random valid surface points, ranges r_lo..r_hi."""
    valid = np.argwhere(gbuf.material_id >= 0)
    pick = valid[rng.integers(0, len(valid), k)]
    pos = gbuf.position[pick[:, 0], pick[:, 1]] + gbuf.normal[pick[:, 0], pick[:, 1]] * \
        rng.uniform(0.05, 0.5, (k, 1))
    return pos, rng.uniform(0.05, 0.6, (k, 3)), rng.uniform(r_lo, r_hi, k)


def check_all(shader, gbuf, mats, lights, precision, model="blinn-phong", tiles=(8, 16, 32),
              expect_culled=True, **kw):
    ref, weighted = pp.reference.shade_with_condition(gbuf, mats, lights, model=model, **kw)
    brute = shader.shade(gbuf, mats, lights, model=model, precision=precision, culling=False,
                         **kw)
    assert shader.last_culling_stats is None
    assert_close(brute, ref, precision, N_MAX, what="brute force", weighted=weighted)
    stats = []
    for tile in tiles:
        img = shader.shade(gbuf, mats, lights, model=model, precision=precision, culling=True,
                           tile=tile, **kw)
        st = shader.last_culling_stats
        if expect_culled:
            assert st is not None
            stats.append(st)
        assert_close(img, ref, precision, N_MAX, what=f"culled tile={tile}", weighted=weighted)
        assert_close(img, brute, precision, N_MAX, what=f"culled vs brute tile={tile}",
                     weighted=weighted)
        assert_within_bound(shader, gbuf, mats, lights, ref, img, what=f"bound tile={tile}",
                            model=model, precision=precision, culling=True, tile=tile, **kw)
    return ref, stats


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("falloff", ["none", "linear", "inverse-square"])
def test_ranged_point_lights_culled_and_brute_force(shader, demo, precision, falloff):
    rng = np.random.default_rng(len(falloff))
    pos, inten, rng_r = scattered_lights(rng, demo, 120)
    kw = dict(falloff_start=0.5 * rng_r) if falloff == "linear" else {}
    lights = [pp.PointLights(pos, inten, range=rng_r, falloff=falloff, **kw),
              pp.PointLights([(0, 4, 2)], [(0.2, 0.2, 0.2)]),             # unranged
              pp.DirectionalLights([(0.2, -1, -0.3)], [(0.1, 0.1, 0.12)])]
    _, stats = check_all(shader, demo, MATS, lights, precision, ambient_light=(0.1, 0.1, 0.1),
                         background=(0.2, 0.3, 0.4))
    for st in stats:
        assert st.overflow_tiles == 0
        assert st.mean_lights_per_tile < 0.5 * 120     # the lists are much shorter than K
        assert st.n_unranged == 2


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
def test_spot_lights_and_mixed_falloffs(shader, demo, precision, model):
    rng = np.random.default_rng(5)
    pos, inten, r = scattered_lights(rng, demo, 150, 0.8, 2.5)
    axis = rng.normal(size=(150, 3))
    axis[:, 1] = -np.abs(axis[:, 1]) - 0.5                    # mostly downward
    inner = rng.uniform(0, 40, 150)
    outer = np.minimum(inner + rng.uniform(0, 40, 150), 89)
    outer[:10] = inner[:10]                                   # hard-edged cones
    lights = [pp.SpotLights(pos[:50], axis[:50], inten[:50], inner[:50], outer[:50],
                            range=r[:50], falloff="inverse-square"),
              pp.SpotLights(pos[50:100], axis[50:100], inten[50:100], inner[50:100],
                            outer[50:100], range=r[50:100], falloff="linear",
                            falloff_start=0.2 * r[50:100]),
              pp.PointLights(pos[100:], inten[100:], range=r[100:]),
              pp.SpotLights([(0, 3, 0)], [(0, -1, -1)], [(0.3, 0.3, 0.3)], 10, 25)]  # no range
    check_all(shader, demo, MATS, lights, precision, model, energy_conserving=False)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_energy_conserving_and_per_pixel_channels(shader, demo, precision):
    rng = np.random.default_rng(8)
    h, w = demo.height, demo.width
    g = pp.GBuffer(position=demo.position, normal=demo.normal,
                   camera_position=demo.camera_position, material_id=demo.material_id,
                   diffuse=rng.uniform(0, 1, (h, w, 3)), specular=rng.uniform(0, 1, (h, w, 3)))
    pos, inten, r = scattered_lights(rng, demo, 80)
    lights = pp.PointLights(pos, inten, range=r, falloff="inverse-square",
                            min_distance=0.05)
    for ec in (False, True):
        check_all(shader, g, MATS, lights, precision, tiles=(16,), energy_conserving=ec)


def flat_gbuffer(h=32, w=48, z=-4.0, background=None):
    """A plane z = const facing the camera at the origin; pixel (y, x) at (x/4, -y/4, z): all
    coordinates exact in float32."""
    ys, xs = np.mgrid[0:h, 0:w]
    pos = np.dstack([xs / 4.0, -ys / 4.0, np.full((h, w), z)])
    nrm = np.broadcast_to([0.0, 0.0, 1.0], (h, w, 3)).copy()
    ids = np.zeros((h, w), np.int32) if background is None else background.astype(np.int32)
    return pp.GBuffer(position=pos, normal=nrm, camera_position=(0, 0, 0), material_id=ids)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_light_at_exactly_its_range(shader, precision):
    """Pixel (8, 8) is exactly 3 from the light (d^2 = r^2 = 9, exact): lit ("none": fully);
    every other pixel is farther and gets nothing from it."""
    g = flat_gbuffer()
    mat = [pp.Material(ambient=(0, 0, 0), diffuse=(1, 1, 1), specular=(0, 0, 0))]
    light = pp.PointLights([(2.0, -2.0, -1.0)], [(1.0, 0.5, 0.25)], range=3.0)
    lights = [light, pp.PointLights([(9.0, -5.0, 1.0)] * 40, [(0.01, 0.01, 0.01)] * 40,
                                    range=1.0)]                      # enough to cull ("auto")
    ref, _ = check_all(shader, g, mat, lights, precision)
    assert np.allclose(ref[8, 8], (1.0, 0.5, 0.25))
    lit = np.argwhere(ref.max(axis=-1) > 0)
    assert lit.tolist() == [[8, 8]]
    img = shader.shade(g, mat, lights, precision=precision, culling=True)
    assert np.allclose(img[8, 8], (1.0, 0.5, 0.25), **tolerance(precision, rtol=1e-5, atol=1e-8))
    img[8, 8] = 0
    assert np.all(img == 0)
    for falloff in ("linear", "inverse-square"):      # both fall to 0 at the range
        L = pp.PointLights([(2.0, -2.0, -1.0)] * 40, [(1.0, 1.0, 1.0)] * 40, range=3.0,
                           falloff=falloff)
        img = shader.shade(g, mat, L, precision=precision, culling=True)
        # at d = r: 0 up to the rounding of the falloff (b - d a, d from rsqrt)
        assert np.all(np.abs(img[8, 8]) <= TOLERANCES[precision][0])
        img[8, 8] = 0
        assert np.all(img == 0)                        # beyond the range: exactly 0


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
def test_a_light_that_lights_one_lane_of_a_group(shader, precision, model):
    """The ranged loops skip a light for a group of pixels (one work-item: 16 consecutive
    pixels on the cpu target, one on the gpu target) where no pixel is both in its range and
    in front of it (kernels/phong.cl ranged_light). Here each light lights exactly one lane of
    a group: in row 2 i lane i, by range (the light 0.1 above it reaches no neighbour); in rows
    40..47 every lane is in range but only those whose normal faces the light are lit (even
    lanes: +z; odd lanes: -z); a light behind the plane lights only the odd lanes. Every lit
    lane must get its light, every other lane nothing from it."""
    g = flat_gbuffer(48, 48)
    nrm = g.normal.copy()
    nrm[40:, 1::2] = (0.0, 0.0, -1.0)
    g = pp.GBuffer(position=g.position, normal=nrm, camera_position=(0, 0, 0),
                   material_id=g.material_id)
    mat = [pp.Material(ambient=(0, 0, 0), diffuse=(0.8, 0.7, 0.6), specular=(0.5, 0.5, 0.5),
                       shininess=8.0)]
    one = np.array([((16 + i) / 4.0, -(2 * i) / 4.0, -3.9) for i in range(16)])
    lights = [pp.PointLights(one, np.full((16, 3), 0.7), range=0.15, falloff="linear",
                             falloff_start=0.05),
              pp.PointLights([(6.0, -10.5, -3.0), (6.0, -11.0, -5.0)], [(0.3, 0.3, 0.3)] * 2,
                             range=3.0),
              pp.PointLights([(9.0, -5.0, 1.0)] * 40, [(0.01, 0.01, 0.01)] * 40, range=0.5)]
    ref, _ = check_all(shader, g, mat, lights, precision, model=model, tiles=(8, 16))
    lit = ref.max(axis=-1) > 0
    for i in range(16):
        row = np.flatnonzero(lit[2 * i, 16:32])
        assert row.tolist() == [i], (i, row)
    assert lit[40:48, 16:32].all()          # even lanes from the front light, odd from behind
    for tile in (None, 16):
        img = shader.shade(g, mat, lights, model=model, precision=precision,
                           culling=tile is not None, tile=tile or 16)
        got = img.max(axis=-1) > 0
        assert np.array_equal(got, lit), np.argwhere(got != lit)[:8]


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("tile", [8, 16, 32])
def test_lights_straddling_tile_edges(shader, precision, tile):
    """Lights right above tile corners and edges, ranges reaching a few pixels into every
    neighbouring tile."""
    g = flat_gbuffer(64, 80)
    edges = [(tile * i, tile * j) for i in range(1, 4) for j in range(1, 5)]
    pos = np.array([((x - 0.5) / 4.0, -(y - 0.5) / 4.0, -3.8) for y, x in edges])
    lights = pp.PointLights(pos, np.full((len(pos), 3), 0.3), range=0.9, falloff="linear",
                            falloff_start=0.3)
    check_all(shader, g, MATS[:1], lights, precision, tiles=(tile,))


@pytest.mark.parametrize("precision", PRECISIONS)
def test_one_valid_pixel_and_empty_tiles(shader, precision):
    """Tile (0, 0) holds one valid pixel, tile (0, 1) none; every light reaches tile (0, 0)."""
    ids = np.zeros((32, 48), np.int32)
    ids[:16, :16] = -1
    ids[5, 7] = 0
    ids[:16, 16:32] = -1
    g = flat_gbuffer(32, 48, background=ids)
    rng = np.random.default_rng(3)
    pos = np.column_stack([rng.uniform(0, 12, 60), rng.uniform(-8, 0, 60), np.full(60, -3.5)])
    lights = pp.PointLights(pos, rng.uniform(0, 0.2, (60, 3)), range=rng.uniform(1, 3, 60),
                            falloff="inverse-square")
    ref, stats = check_all(shader, g, MATS[:1], lights, precision, tiles=(16,),
                           background=(0.5, 0.25, 0.125))
    counts = stats[0].counts
    assert counts[0, 1] == 0 and stats[0].valid[0, 1] == 0 and stats[0].valid[0, 0] == 1
    d = np.linalg.norm(pos - g.position[5, 7], axis=1)
    reach = np.count_nonzero(d <= lights.range)
    assert reach <= counts[0, 0] < 60      # a superset of the lights that reach the pixel
    assert np.array_equal(shader.light_counts(g, lights, tile=16), counts)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_tile_that_every_light_touches_overflows_to_brute_force(precision):
    """100 lights all reaching tile (1, 1), a capacity of 16: the tile overflows, is counted,
    and shaded with every light; no light is dropped."""
    shader = pp.Shader(tile_capacity=16)
    g = flat_gbuffer(48, 48)
    rng = np.random.default_rng(4)
    centre = np.array([24 / 4.0, -24 / 4.0, -3.5])
    pos = centre + rng.uniform(-0.3, 0.3, (100, 3))
    lights = pp.PointLights(pos, rng.uniform(0, 0.05, (100, 3)), range=rng.uniform(1.5, 2.5, 100),
                            falloff="linear")
    _, stats = check_all(shader, g, MATS[:1], lights, precision, tiles=(16,))
    st = stats[0]
    assert st.counts[1, 1] == 100 and st.overflow_tiles >= 1
    assert st.overflow_tiles == int(np.count_nonzero(st.counts > 16))
    # two levels (> 512 lights): a coarse tile that overflows too
    pos = centre + rng.uniform(-0.3, 0.3, (600, 3))
    lights = pp.PointLights(pos, rng.uniform(0, 0.01, (600, 3)), range=2.0)
    import pyphongcl.culling as cm
    old = cm.COARSE_CAPACITY
    cm.COARSE_CAPACITY = 64
    try:
        _, stats = check_all(shader, g, MATS[:1], lights, precision, tiles=(16,))
    finally:
        cm.COARSE_CAPACITY = old
    assert stats[0].overflow_tiles >= 1
    if shader.target == "cpu":   # the gpu target's tiles build their lists in one level
        assert stats[0].coarse_overflow_tiles >= 1


def test_auto_culling_and_unranged_lights_are_never_culled(shader, demo):
    rng = np.random.default_rng(6)
    pos, inten, r = scattered_lights(rng, demo, 40)
    few = pp.PointLights(pos[:4], inten[:4], range=r[:4])
    shader.shade(demo, MATS, few, culling="auto")
    assert shader.last_culling_stats is None                    # too few to be worth it
    shader.shade(demo, MATS, pp.PointLights(pos, inten, range=r), culling="auto")
    assert shader.last_culling_stats is not None
    shader.shade(demo, MATS, [pp.PointLights(pos, inten), pp.DirectionalLights((0, -1, 0), (1, 1, 1))],
                 culling=True)
    assert shader.last_culling_stats is None                    # nothing ranged to cull
    with pytest.raises(ValueError, match="culling"):
        shader.shade(demo, MATS, few, culling="yes")
    with pytest.raises(ValueError, match="tile"):
        shader.shade(demo, MATS, few, culling=True, tile=0)
    for bad in ("16", (16.5, 8), 16.0, (8, 8, 8)):
        with pytest.raises(TypeError, match="tile"):
            shader.shade(demo, MATS, few, culling=True, tile=bad)


def test_unranged_scenes_compile_the_same_kernel(shader, demo):
    lights = pp.scene.demo_lights(16)
    opts = shader.variant(demo, MATS, lights).build_options()
    assert not any(o.startswith(("-DHAS_RANGED", "-DTILED", "-DRANGE_", "-DHAS_SPOT"))
                   for o in opts)
    ranged = pp.PointLights([(0, 1, 0)] * 40, [(1, 1, 1)] * 40, range=2.0, falloff="linear")
    opts = shader.variant(demo, MATS, ranged).build_options()
    assert "-DHAS_RANGED" in opts and "-DTILED" in opts and "-DRANGE_LINEAR" in opts
    assert "-DRANGE_INVSQ" not in opts and "-DHAS_SPOT" not in opts
    assert "-DTILED" not in shader.variant(demo, MATS, ranged, culling=False).build_options()


def test_heatmap(shader, demo):
    rng = np.random.default_rng(7)
    pos, inten, r = scattered_lights(rng, demo, 64)
    lights = pp.PointLights(pos, inten, range=r)
    counts = shader.light_counts(demo, lights, tile=16)
    assert counts.shape == (-(-demo.height // 16), -(-demo.width // 16))
    img = pp.culling.heatmap(counts, 16, demo.height, demo.width)
    assert img.shape == (demo.height, demo.width, 3) and img.dtype == np.float32
    assert np.all((img >= 0) & (img <= 1))
    ty, tx = np.unravel_index(np.argmax(counts), counts.shape)
    assert np.allclose(img[ty * 16, tx * 16], 1.0)             # the busiest tile is white
    zero = np.argwhere(counts == 0)
    for y, x in zero[:3]:
        assert np.all(img[y * 16, x * 16] == 0)
    with pytest.raises(ValueError, match="counts"):
        pp.culling.heatmap(counts[:1], 16, demo.height, demo.width)


def test_range_validation():
    p, i = [(0, 0, 0)], [(1, 1, 1)]
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="range"):
            pp.PointLights(p, i, range=bad)
    with pytest.raises(ValueError, match="falloff"):
        pp.PointLights(p, i, range=1.0, falloff="quadratic")
    with pytest.raises(ValueError, match="needs a range"):
        pp.PointLights(p, i, falloff="linear")
    with pytest.raises(ValueError, match="falloff_start"):
        pp.PointLights(p, i, range=1.0, falloff="linear", falloff_start=1.0)
    with pytest.raises(ValueError, match="falloff_start"):
        pp.PointLights(p, i, range=1.0, falloff="linear", falloff_start=-0.1)
    with pytest.raises(ValueError, match="falloff_start"):
        pp.PointLights(p, i, range=1.0, falloff_start=0.5)
    with pytest.raises(ValueError, match="range"):
        pp.PointLights(p * 2, i * 2, range=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="min_distance"):
        pp.PointLights(p, i, range=1.0, falloff="inverse-square", min_distance=0)
    with pytest.raises(ValueError, match="inner_angle"):
        pp.SpotLights(p, [(0, 0, -1)], i, 30, 20)
    with pytest.raises(ValueError, match="outer_angle"):
        pp.SpotLights(p, [(0, 0, -1)], i, 10, 90)
    with pytest.raises(ValueError, match="direction"):
        pp.SpotLights(p, [(0, 0, 0)], i, 10, 20)
    with pytest.raises(ValueError, match="ranged"):
        pp.lights.collect_lights(pp.PointLights(p, i, range=1.0))
    assert pp.PointLights(p, i).range is None
