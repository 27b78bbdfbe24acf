"""Shadow maps (pyphongcl/shadows.py, pyphongcl/passes/shadow_depth.py and shadow_lights.py,
kernels/shadow.h and kernels/raster/shadow_depth.cl): the maps against ray casting, the shading kernel against
the reference on both targets, visibility against Moller-Trumbore ray casting, acne and
peter-panning at grazing light, and the frames without maps unchanged."""

import re

import numpy as np
import pytest

import pyphongcl as pp
from pyphongcl import _cl, shadows
from pyphongcl.passes import shadow_lights as shadow_pass

TARGETS = ("cpu", "gpu")


def sphere_on_plane(subdivisions=2, half=4.0):
    """A unit icosphere resting on the square plane y = 0 of half-width `half` (two
    triangles), corner normals smooth on the sphere."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    tri = s.vertices[s.faces] + (0.0, 1.0, 0.0)
    g = half
    ground = np.array([[(-g, 0, g), (g, 0, g), (g, 0, -g)], [(-g, 0, g), (g, 0, -g), (-g, 0, -g)]])
    t = np.concatenate([tri, ground])
    n = np.concatenate([s.vertices[s.faces], np.tile((0.0, 1.0, 0.0), (2, 3, 1))])
    return pp.MeshScene(t, n, np.zeros(len(t), np.int32), [pp.Material()])


SUN = pp.DirectionalLights([(0.3, -1.0, 0.2)], [(1.0, 1.0, 1.0)])
SPOT = pp.SpotLights([(2.0, 4.0, 1.0)], [(-0.5, -1.0, -0.2)], [(1.0, 1.0, 1.0)], 20, 40,
                     range=10.0, falloff="linear")
POINT = pp.PointLights([(0.5, 2.8, 0.3)], [(3.0, 3.0, 3.0)])
KINDS = {"directional": SUN, "spot": SPOT, "point": POINT}


@pytest.fixture(scope="module")
def scene():
    return sphere_on_plane()


@pytest.fixture(scope="module", params=TARGETS)
def target_shader(request):
    return pp.Shader(target=request.param)


def _window_const(a, r):
    """True where the (2r+1)^2 window around each entry of the 2D array holds one value."""
    h, w = a.shape
    pad = np.pad(a, r, mode="edge")
    win = np.stack([pad[r + dy:r + dy + h, r + dx:r + dx + w] for dy in range(-r, r + 1)
                    for dx in range(-r, r + 1)])
    return win.max(axis=0) == win.min(axis=0)


def _nearest_hits(o, d, tri):
    """(t, triangle) of the nearest hit of each ray (inf, -1: none), Moller-Trumbore."""
    v0 = tri[:, 0]
    e1, e2 = tri[:, 1] - v0, tri[:, 2] - v0
    best, which = np.full(len(o), np.inf), np.full(len(o), -1)
    for a in range(0, len(o), 256):
        oo, dd = o[a:a + 256], d[a:a + 256]
        p = np.cross(dd[:, None], e2[None])
        det = np.einsum("tc,rtc->rt", e1, p)
        with np.errstate(all="ignore"):
            inv = 1.0 / det
            s = oo[:, None] - v0[None]
            u = np.einsum("rtc,rtc->rt", s, p) * inv
            q = np.cross(s, e1[None])
            v = np.einsum("rc,rtc->rt", dd, q) * inv
            t = np.einsum("tc,rtc->rt", e2, q) * inv
            ok = (np.abs(det) > 1e-14) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        t = np.where(ok, t, np.inf)
        best[a:a + 256] = t.min(axis=1)
        which[a:a + 256] = np.where(np.isfinite(t.min(axis=1)), t.argmin(axis=1), -1)
    return best, which


# -- the data and its conventions -------------------------------------------------------------
def test_shadow_map_validation():
    d = np.ones((8, 8), np.float32)
    m = shadows.orthographic(-1, 1, -1, 1, 0, 1)
    sm = pp.ShadowMap(d, m)
    assert (sm.faces, sm.height, sm.width, sm.pcf) == (1, 8, 8, shadows.DEFAULT_PCF)
    assert sm.depth.shape == (1, 8, 8) and not sm.depth.flags.writeable
    with pytest.raises(ValueError, match="ShadowMap.matrix"):
        pp.ShadowMap(d, np.eye(3))
    with pytest.raises(ValueError, match="ShadowMap.depth"):
        pp.ShadowMap(np.ones((2, 8, 8)), m)
    with pytest.raises(ValueError, match="NaN"):
        pp.ShadowMap(np.full((8, 8), np.nan), m)
    with pytest.raises(ValueError, match="pcf"):
        pp.ShadowMap(d, m, pcf=0)
    with pytest.raises(ValueError, match="normal_offset"):
        pp.ShadowMap(d, m, normal_offset=-1)
    assert sm.with_filter(pcf=5).pcf == 5 and sm.pcf == 3
    with pytest.raises(ValueError, match="one per light"):
        pp.DirectionalLights([(0, -1, 0), (1, -1, 0)], [(1, 1, 1)] * 2, shadow_maps=[sm])
    with pytest.raises(TypeError, match=r"shadow_maps\[0\]"):
        pp.DirectionalLights([(0, -1, 0)], [(1, 1, 1)], shadow_maps=["map"])
    lit = SUN.with_shadow_maps([sm])
    assert lit.shadowed and not SUN.shadowed and lit.shadow_maps == (sm,)
    assert pp.lights.split_shadowed([SUN, lit, POINT]) == ([SUN, POINT], [lit])


def test_matrix_conventions():
    p = shadows.perspective(60.0, 1.0, 0.5, 10.0)
    for d, z in ((0.5, 0.0), (10.0, 1.0)):
        c = p @ np.array([0.0, 0.0, -d, 1.0])
        assert c[2] / c[3] == pytest.approx(z, abs=1e-12)
    o = shadows.orthographic(-1, 1, -2, 2, 1.0, 3.0)
    c = o @ np.array([1.0, 2.0, -3.0, 1.0])
    np.testing.assert_allclose(c, [1, 1, 1, 1])
    gl = p.copy()   # an OpenGL projection: z in [-1, 1]
    gl[2] = 2 * p[2] - p[3]
    np.testing.assert_allclose(shadows.from_opengl(gl), p, atol=1e-12)
    # the six cube faces hold every direction, the one farthest inside its face
    faces = shadows.fit_point((0.0, 0.0, 0.0), np.ones((1, 3)), 64)
    dirs = np.random.default_rng(0).normal(size=(500, 3))
    c = np.einsum("fij,pj->pfi", faces, np.concatenate([dirs, np.ones((500, 1))], 1))
    inside = (c[..., 3] > 0) & (np.abs(c[..., 0]) <= c[..., 3]) & (np.abs(c[..., 1]) <= c[..., 3])
    assert inside.any(axis=1).all()
    major = np.argmax(np.abs(dirs), axis=1) * 2 + (np.take_along_axis(
        dirs, np.argmax(np.abs(dirs), axis=1)[:, None], 1)[:, 0] < 0)
    margin = np.where(inside, 1 - np.maximum(np.abs(c[..., 0]), np.abs(c[..., 1])) / c[..., 3], -1)
    np.testing.assert_array_equal(np.argmax(margin, axis=1), major)


# -- the depth pass ------------------------------------------------------------------------------
def _ray_cast_depth(matrix, x, y, scene):
    """(depth, triangle id) flat per texel at NDC (x, y) of the face `matrix`, by casting the
    texel's ray from depth 0 to 1 against the scene in NumPy: 1 and -1 where nothing is hit."""
    inv = np.linalg.inv(matrix)

    def unproject(z):
        c = np.stack([x, y, np.full_like(x, z), np.ones_like(x)], -1).reshape(-1, 4) @ inv.T
        return c[:, :3] / c[:, 3:]

    a, b = unproject(0.0), unproject(1.0)
    t, tid = _nearest_hits(a, b - a, scene.triangles)
    hit = np.isfinite(t) & (t <= 1)
    p = a + np.where(hit, t, 0)[:, None] * (b - a)
    c = np.concatenate([p, np.ones((len(p), 1))], 1) @ matrix.T
    return np.where(hit, c[:, 2] / c[:, 3], 1.0), np.where(hit, tid, -1)


@pytest.mark.parametrize("kind", list(KINDS))
def test_depth_pass_matches_ray_casting(target_shader, scene, kind):
    size = 45   # neither whole tiles (16) nor whole blocks (4)
    maps = target_shader.shadow_maps(scene, KINDS[kind], size=size)
    assert len(maps) == 1 and maps[0].faces == (6 if kind == "point" else 1)
    m = maps[0]
    j, i = np.mgrid[0:size, 0:size]
    x, y = (i + 0.5) / size * 2 - 1, 1 - (j + 0.5) / size * 2
    for f in range(m.faces):
        want, tid = _ray_cast_depth(m.matrix[f], x, y, scene)
        want, tid = want.reshape(size, size), tid.reshape(size, size)
        inner = _window_const(tid, 1)   # away from triangle edges
        got = m.depth[f]
        assert inner.mean() > 0.5
        np.testing.assert_allclose(got[inner], want[inner], atol=2e-6)
        assert np.all((got >= 0) & (got <= 1))


@pytest.mark.parametrize("kind", list(KINDS))
def test_depth_pass_at_full_size(scene, kind):
    """2048^2 faces, sampled: perspective depths lie near 1, where a depth plane made from
    large homogeneous terms lost 1e-4 (it showed as triangles of self-shadow)."""
    size = 2048
    m = pp.Shader().shadow_maps(scene, KINDS[kind], size=size)[0]
    rng = np.random.default_rng(5)
    for f in range(m.faces):
        j, i = rng.integers(0, size, (2, 300))
        jj = np.clip(j[:, None] + np.array([-1, -1, -1, 0, 0, 0, 1, 1, 1]), 0, size - 1)
        ii = np.clip(i[:, None] + np.array([-1, 0, 1, -1, 0, 1, -1, 0, 1]), 0, size - 1)
        x, y = (ii + 0.5) / size * 2 - 1, 1 - (jj + 0.5) / size * 2
        want, tid = _ray_cast_depth(m.matrix[f], x, y, scene)
        want, tid = want.reshape(-1, 9)[:, 4], tid.reshape(-1, 9)
        inner = tid.min(axis=1) == tid.max(axis=1)
        got = m.depth[f][j, i]
        np.testing.assert_allclose(got[inner], want[inner], atol=2e-6, rtol=0)


def test_demo_spheres_do_not_shadow_themselves():
    """The demo's ray-cast spheres over their inscribed meshes (pyphongcl.scene.demo_mesh),
    lit by a spot light from 4 m: no pixel facing the light is shadowed by its own sphere."""
    gbuf, _, _, _ = pp.scene.demo_scene(320, 200)
    spot = pp.SpotLights([(0, 5, 1)], [(0, -1, -0.5)], [(1.5, 1.5, 1.5)], 25, 40)
    m = pp.Shader().shadow_maps(pp.scene.demo_mesh(), spot, size=2048)[0]
    ids = gbuf.material_id.reshape(-1)
    p, n = gbuf.position.reshape(-1, 3)[ids > 0], gbuf.normal.reshape(-1, 3)[ids > 0]
    to_light = spot.position[0] - p
    to_light /= np.linalg.norm(to_light, axis=1, keepdims=True)
    front = np.einsum("pc,pc->p", n, to_light) > 0.3
    vis = pp.reference.shadow_visibility(m, p[front], n[front], to_light[front])
    truth = shadows.ray_cast_visibility(pp.scene.demo_mesh().triangles, p[front], n[front],
                                        spot, offset=1e-2)
    assert front.sum() > 1000
    assert np.all(vis[truth == 1] == 1.0)


def test_blocked_device_layout(frames, scene):
    """Texels live on the device in 4x4 blocks: the round trip, and maps whose sides are not
    multiples of the block or of the raster's tiles, made here and given by the host."""
    d = np.random.default_rng(1).random((2, 7, 10)).astype(np.float32)
    flat = shadows.to_blocked(d)
    assert flat.size == 2 * pp.layout.shadow_face_texels(10, 7) == 2 * 8 * 12
    np.testing.assert_array_equal(shadows.from_blocked(flat, 2, 7, 10), d)
    i, j = 9, 6
    assert flat[pp.layout.shadow_texel_index(i, j, 10)] == d[0, j, i]
    shader, dev, host = frames["cpu"]
    made = shader.shadow_maps(scene, SPOT, size=37)[0]
    assert made.depth.shape == (1, 37, 37)
    copy = pp.ShadowMap(np.array(made.depth[:, :, :30]), made.matrix, pcf=3)  # 30 wide, 37 high
    for m in (made, copy):
        lit = SPOT.with_shadow_maps([m])
        img = shader.shade(dev, MATS, lit)
        ref = pp.reference.shade(host, MATS, lit)
        assert np.mean(np.abs(img - ref).max(axis=-1) > 5e-4) < 0.002


def test_depth_pass_targets_agree(scene):
    a = pp.Shader(target="cpu").shadow_maps(scene, [SUN, SPOT, POINT], size=40)
    b = pp.Shader(target="gpu").shadow_maps(scene, [SUN, SPOT, POINT], size=40)
    for ma, mb in zip(a, b):
        np.testing.assert_array_equal(ma[0].depth, mb[0].depth)


def test_maps_of_one_call_share_a_buffer(scene):
    shader = pp.Shader()
    sun2 = pp.DirectionalLights([(0.3, -1.0, 0.2), (-0.5, -1.0, 0.1)], [(1, 1, 1)] * 2)
    maps = shader.shadow_maps(scene, [sun2, SPOT], size=32)
    assert [len(m) for m in maps] == [2, 1]
    devs = [m._device for ms in maps for m in ms]
    assert len({id(d.buffer) for d in devs}) == 1
    assert [d.texel0 for d in devs] == [0, 32 * 32, 2 * 32 * 32]


# -- shading -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def frames(scene):
    out = {}
    for target in TARGETS:
        sh = pp.Shader(target=target)
        cam = pp.Camera((0.0, 3.0, 6.0), (0.0, 0.5, 0.0), fov_y=45, width=96, height=72)
        dev = sh.rasterize(scene, cam)
        out[target] = (sh, dev, dev.to_host())
    return out


MATS = [pp.Material(ambient=(0.1, 0.1, 0.1), diffuse=(0.9, 0.8, 0.7), specular=(0.3, 0.3, 0.3),
                    shininess=16.0)]


@pytest.mark.parametrize("target", TARGETS)
@pytest.mark.parametrize("kind", list(KINDS))
@pytest.mark.parametrize("precision", ["float32", "fast", "float64"])
def test_shading_matches_reference(frames, scene, target, kind, precision):
    shader, dev, host = frames[target]
    if precision == "float64" and not shader.has_fp64:
        pytest.skip("precision float64: the device has no cl_khr_fp64")
    light = KINDS[kind]
    lit = light.with_shadow_maps(shader.shadow_maps(scene, light, size=128))
    img = shader.shade(dev, MATS, lit, ambient_light=0.2, precision=precision,
                       model="blinn-phong")
    ref = pp.reference.shade(host, MATS, lit, ambient_light=0.2, model="blinn-phong")
    plain = pp.reference.shade(host, MATS, light, ambient_light=0.2, model="blinn-phong")
    assert np.mean(ref.sum(-1) < plain.sum(-1) - 1e-3) > 0.01   # something is in shadow
    err = np.abs(img - ref).max(axis=-1)
    # a tap whose depths tie within rounding may flip: a few pixels differ by a tap's weight
    tol = 1e-6 if precision == "float64" else 5e-4
    assert np.mean(err > tol) < 0.002
    assert err.max() <= 0.15


@pytest.mark.parametrize("target", TARGETS)
def test_shadowed_lights_mixed_with_the_others(frames, scene, target):
    """Shadowed lights of every kind beside unranged, ranged (culled) and directional lights,
    also split over several launches: the reference's image."""
    shader, dev, host = frames[target]
    maps = shader.shadow_maps(scene, [SUN, SPOT, POINT], size=128, pcf=5)
    lit = [s.with_shadow_maps(m) for s, m in zip((SUN, SPOT, POINT), maps)]
    rng = np.random.default_rng(3)
    ranged = pp.PointLights(rng.uniform(-3, 3, (40, 3)) + (0, 2, 0), rng.uniform(0, 0.3, (40, 3)),
                            range=2.5, falloff="inverse-square")
    others = [pp.PointLights([(-2, 3, 2)], [(0.3, 0.2, 0.2)]), ranged,
              pp.DirectionalLights([(-0.2, -1, -0.3)], [(0.1, 0.1, 0.15)])]
    lights = others[:2] + lit + others[2:]
    ref = pp.reference.shade(host, MATS, lights, ambient_light=0.1)
    for culling in (True, False):
        img = shader.shade(dev, MATS, lights, ambient_light=0.1, culling=culling)
        err = np.abs(img - ref).max(axis=-1)
        assert np.mean(err > 5e-4) < 0.002 and err.max() < 0.15
    split = pp.Shader(shader.queue, target=target, max_lights_per_launch=7)
    img = split.shade(dev, MATS, lights, ambient_light=0.1)
    assert np.mean(np.abs(img - ref).max(axis=-1) > 5e-4) < 0.002


def test_frames_without_maps_compile_what_they_did(frames):
    shader, dev, _ = frames["cpu"]
    plain = shader.variant(dev, MATS, [POINT, SUN])
    assert not plain.has_shadows and "-DHAS_SHADOWS" not in plain.build_options()
    lit = SUN.with_shadow_maps([pp.ShadowMap(np.ones((4, 4)), np.eye(4))])
    v = shader.variant(dev, MATS, [POINT, lit])
    assert v.has_shadows and "-DHAS_SHADOWS" in v.build_options()
    assert not v.has_directional   # the shadowed light is not in the unshadowed loop
    # without HAS_SHADOWS the kernel source holds no shadow code outside #if blocks
    kept, depth = [], 0   # the lines outside every #if defined(HAS_SHADOWS) block
    for line in _cl.load_source("phong.cl").splitlines():
        word = line.strip().split(" ")[0]
        if depth:
            depth += 1 if word in ("#if", "#ifdef", "#ifndef") else -(word == "#endif")
        elif line.strip() == "#if defined(HAS_SHADOWS)":
            depth = 1
        else:
            kept.append(line)
    body = "\n".join(kept)
    assert "shadow_visibility" not in body and "shadow_lights_add" not in body


def test_host_maps_shade_as_device_maps(frames, scene):
    shader, dev, host = frames["cpu"]
    made = shader.shadow_maps(scene, SPOT, size=64)[0]
    copy = pp.ShadowMap(np.array(made.depth), made.matrix, made.bias, made.normal_offset,
                        made.pcf)
    a = shader.shade(dev, MATS, SPOT.with_shadow_maps([made]))
    b = shader.shade(dev, MATS, SPOT.with_shadow_maps([copy]))
    np.testing.assert_array_equal(a, b)
    # host maps are uploaded once and kept while the same maps are shaded
    shader.shade(dev, MATS, SPOT.with_shadow_maps([copy]))
    entry = shadow_pass.atlas_entry(shader.context)["entry"]
    c = shader.shade(dev, MATS, SPOT.with_shadow_maps([copy]))
    assert shadow_pass.atlas_entry(shader.context)["entry"][2] is entry[2]
    np.testing.assert_array_equal(a, c)


def test_a_point_outside_every_face_is_lit(frames):
    shader, dev, host = frames["cpu"]
    # a map that holds only a far-away box: every pixel is outside its frustum
    m = shadows.fit_directional(SUN.direction[0], np.array([[50.0, 50, 50], [51, 51, 51]]), 16)
    lit = SUN.with_shadow_maps([pp.ShadowMap(np.zeros((16, 16)), m)])
    np.testing.assert_allclose(shader.shade(dev, MATS, lit), shader.shade(dev, MATS, SUN),
                               atol=1e-6)


def test_kernels_index_shadow_arrays_by_name():
    for name in ("shadow.h", "raster/shadow_depth.cl", "raster/triangle.h"):
        code = re.sub(r"/\*.*?\*/|//[^\n]*", " ", (_cl.kernel_dir() / name).read_text(), flags=re.S)
        bare = re.findall(r"\bLROW\(\s*\w+\s*,\s*\w+\s*,\s*\d", code)
        bare += re.findall(r"\b(rf|ri|o|faces_i|faces_f|sfi|counters)\[\s*\d", code)
        assert not bare, f"{name}: packed arrays indexed by bare numbers: {bare}"


# -- visibility against ray casting ---------------------------------------------------------------
@pytest.mark.parametrize("kind", list(KINDS))
def test_visibility_agrees_with_ray_casting(scene, kind):
    """Away from shadow edges (the ray-cast answer constant over 5x5 pixels) and where the
    light reaches the surface (N.L > 0.1), >= 99.5% of the pixels agree."""
    shader = pp.Shader()
    cam = pp.Camera((0.0, 4.0, 6.5), (0.3, 0.5, 0.0), fov_y=50, width=128, height=96)
    dev = shader.rasterize(scene, cam)
    host = dev.to_host()
    light = KINDS[kind]
    lit = light.with_shadow_maps(shader.shadow_maps(scene, light, size=1024))
    white = [pp.Material(diffuse=(1, 1, 1), specular=(0, 0, 0))]
    a = shader.shade(dev, white, lit)[..., 0]
    b = shader.shade(dev, white, light)[..., 0]
    valid = host.valid_mask()
    p, n = host.position.reshape(-1, 3), host.normal.reshape(-1, 3)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    if kind == "directional":
        to_light = np.broadcast_to(light.to_light[0], p.shape)
    else:
        to_light = light.position[0] - p
        to_light = to_light / np.linalg.norm(to_light, axis=1, keepdims=True)
    ndl = np.einsum("pc,pc->p", n, to_light).reshape(valid.shape)
    truth = shadows.ray_cast_visibility(scene.triangles, p, n, light, offset=2e-3)
    truth = np.where(valid.reshape(-1), truth, -1).reshape(valid.shape)
    use = valid & (ndl > 0.1) & _window_const(truth, 2) & (b > 1e-4)
    vis = a / np.where(b > 1e-4, b, 1.0)
    agree = np.mean((vis[use] > 0.5) == (truth[use] > 0.5))
    assert use.mean() > 0.3 and (truth[use] == 0).any()
    assert agree >= 0.995, agree


# -- acne and peter-panning at grazing light --------------------------------------------------------
def grazing(shader, elevation, size=2048, n=240, **filt):
    """Acne and peter-panning of a sun `elevation` degrees above a plane under a unit sphere
    (sphere_on_plane(4)), measured with the shading kernel on G-buffers of sample points:
    acne = the share of plane points lit by ray casting, 3 map texels (along the light's
    travel, 3 texels / sin(elevation) on the plane) away from any shadow edge, that the map
    shades at all (visibility < 1); gap = the length of the line from the contact point along
    the light's travel (where ray casting shadows everything) that the map leaves lit
    (visibility >= 0.5), in map texels; sphere acne: the share of points of the sphere with
    N.L > 0.2 (lit by ray casting) shaded at all."""
    scene = sphere_on_plane(4)
    e = np.radians(elevation)
    d = np.array([np.cos(e), -np.sin(e), 0.0])
    sun = pp.DirectionalLights([d], [(1.0, 1.0, 1.0)])
    maps = shader.shadow_maps(scene, sun, size=size, **filt)
    lit = sun.with_shadow_maps(maps)
    texel = float(maps[0].texel_size[0])
    white = [pp.Material(diffuse=(1, 1, 1), specular=(0, 0, 0))]

    def vis(points, normals):
        g = pp.GBuffer(points, normals, camera_position=(0.0, 50.0, 0.1))
        a = shader.shade(g, white, lit)[..., 0]
        b = shader.shade(g, white, sun)[..., 0]
        return np.where(b > 1e-6, a / np.where(b > 1e-6, b, 1.0), 1.0)

    def truth(points, normals):
        return shadows.ray_cast_visibility(scene.triangles, points.reshape(-1, 3),
                                           normals.reshape(-1, 3), sun, offset=1e-6)

    x = np.linspace(-3.8, 3.8, n)
    gx, gz = np.meshgrid(x, x)
    pts = np.stack([gx, np.zeros_like(gx), gz], -1)
    up = np.tile((0.0, 1.0, 0.0), (n, n, 1))
    v = vis(pts, up)
    t = truth(pts, up).reshape(n, n)
    away = np.ones((n, n), bool)   # the truth constant within 3 texels of footprint
    for dx, dz in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
        off = np.array([dx * 3 * texel / np.sin(e), 0.0, dz * 3 * texel])
        away &= truth(pts + off, up).reshape(n, n) == t
    acne = float(np.mean(v[away & (t == 1)] < 1.0))
    xs = np.linspace(0.0, 2.0, 2001)[1:]
    line = np.stack([xs, np.zeros_like(xs), np.zeros_like(xs)], -1)[None]
    upl = np.tile((0.0, 1.0, 0.0), (1, len(xs), 1))
    tl, vl = truth(line, upl), vis(line, upl)[0]
    first_lit = xs[np.argmax(tl > 0.5)] if np.any(tl > 0.5) else xs[-1]
    gap = float(np.sum((xs < first_lit) & (vl >= 0.5)) * (xs[1] - xs[0]) / texel)
    th, ph = np.meshgrid(np.linspace(0.05, np.pi - 0.05, 90), np.linspace(0, 2 * np.pi, 180))
    ns = np.stack([np.sin(th) * np.cos(ph), np.cos(th), np.sin(th) * np.sin(ph)], -1)
    vs = vis(ns + (0.0, 1.0, 0.0), ns)
    front = (ns @ -d > 0.2) & (truth(ns + (0.0, 1.0, 0.0), ns).reshape(ns.shape[:2]) == 1)
    return dict(acne=acne, gap=gap, sphere_acne=float(np.mean(vs[front] < 1.0)), texel=texel)


#: the stated figures (README "Shadows"): acne share and gap (texels) with the default filter
ACNE_MAX, GAP_MAX, SPHERE_ACNE_MAX = 1e-3, 1.0, 1e-3


@pytest.mark.parametrize("elevation", [10.0, 5.0, 2.0])
def test_acne_and_peter_panning_at_grazing_light(elevation):
    m = grazing(pp.Shader(), elevation)
    assert m["acne"] <= ACNE_MAX, m
    assert m["gap"] <= GAP_MAX, m
    assert m["sphere_acne"] <= SPHERE_ACNE_MAX, m


def test_no_normal_offset_means_acne():
    """The figures come from the normal offset: without it the plane is covered in acne."""
    m = grazing(pp.Shader(), 10.0, size=512, n=60, normal_offset=0.0)
    assert m["acne"] > 0.2


# -- settings and the command line ----------------------------------------------------------------
def test_settings_shadows_key(tmp_path):
    import json

    from pyphongcl import config, frame

    path = tmp_path / "s.json"
    path.write_text(json.dumps({"lights": [
        {"type": "point", "position": [1, 4, 0], "intensity": 0.5},
        {"type": "random", "count": 0},
        {"type": "spot", "position": [[0, 5, 0], [1, 5, 0]], "direction": [0, -1, 0],
         "intensity": 1, "inner_angle": 20, "outer_angle": 30, "shadows": True},
        {"type": "directional", "direction": [0, -1, 0], "shadows": False}]}))
    cfg = config.load_config(path)
    assert cfg["shadows"] == [False, True, False]   # one per light set ("random" 0 makes none)
    assert "shadows" not in config.load_config(_write(tmp_path, {"lights": [
        {"type": "point", "position": [1, 4, 0]}]}))
    with pytest.raises(config.ConfigError, match=r"lights\[0\].shadows: expected true or false"):
        config.load_config(_write(tmp_path, {"lights": [
            {"type": "directional", "direction": [0, -1, 0], "shadows": 1}]}))
    with pytest.raises(config.ConfigError, match="unknown key"):
        config.load_config(_write(tmp_path, {"lights": [
            {"type": "random", "count": 3, "shadows": True}]}))
    with pytest.raises(config.ConfigError, match="need a scene"):
        config.parse_lights([{"type": "directional", "direction": [0, -1, 0], "shadows": True}])
    with pytest.raises(config.ConfigError, match="only `pyphongcl render`"):
        frame.load_settings(str(path))
    assert frame.load_settings(str(path), shadows=True)["shadows"] == [False, True, False]


def _write(tmp_path, data):
    import json

    path = tmp_path / "t.json"
    path.write_text(json.dumps(data))
    return path


def test_cli_render_shadows(tmp_path, capsys):
    from pyphongcl import cli
    from pyphongcl.io import read_image

    size = ["--width", "96", "--height", "64", "--lights", "3", "--shadow-size", "256"]
    assert cli.main(["render", "-o", str(tmp_path / "a.png")] + size) == 0
    assert cli.main(["render", "-o", str(tmp_path / "b.png"), "--shadows"] + size) == 0
    out = capsys.readouterr().out
    assert "the demo's sun with shadows" in out
    a, b = read_image(tmp_path / "a.png"), read_image(tmp_path / "b.png")
    darker = (a.astype(float) - b.astype(float)).max(axis=-1)
    assert np.all(darker >= -1 / 255 - 1e-6) and np.mean(darker > 2 / 255) > 0.005
    spot = {"lights": [{"type": "spot", "position": [0, 5, 1], "direction": [0, -1, -0.5],
                        "intensity": 1.5, "inner_angle": 25, "outer_angle": 40,
                        "shadows": True}]}
    cfg = _write(tmp_path, spot)
    assert cli.main(["render", "-o", str(tmp_path / "c.png"), "--config", str(cfg), "--width",
                     "96", "--height", "64", "--shadow-size", "256"]) == 0
    assert "1 with shadows" in capsys.readouterr().out
    # --shadows without the demo's sun, shadows for a G-buffer file: errors naming the cause
    assert cli.main(["render", "-o", str(tmp_path / "d.png"), "--config", str(cfg),
                     "--shadows"] + size[:4]) == 1
    assert "--shadows" in capsys.readouterr().err
    assert cli.main(["shade", str(tmp_path / "none.exr"), "--config", str(cfg), "-o",
                     str(tmp_path / "e.png")]) == 1
    assert "only `pyphongcl render`" in capsys.readouterr().err


def test_cli_render_mesh_with_shadowed_settings_lights(tmp_path, capsys):
    from pyphongcl import cli

    import trimesh

    mesh = tmp_path / "room.obj"
    trimesh.util.concatenate([trimesh.creation.box((8, 0.2, 8)),
                              trimesh.creation.icosphere(radius=1).apply_translation((0, 1, 0))]
                             ).export(mesh)
    cfg = _write(tmp_path, {"lights": [
        {"type": "directional", "direction": [0.4, -1, 0.2], "intensity": 0.8, "shadows": True},
        {"type": "point", "position": [0, 4, 3], "intensity": 0.3}]})
    assert cli.main(["render", str(mesh), "-o", str(tmp_path / "m.png"), "--config", str(cfg),
                     "--width", "64", "--height", "48", "--shadow-size", "256"]) == 0
    assert "1 with shadows" in capsys.readouterr().out


def test_error_bound_counts_the_shadowed_lights(frames, scene):
    """precision='auto' and last_error_bound: a shadowed light is bounded as if unshadowed
    (visibility <= 1), never left out."""
    shader, dev, _ = frames["cpu"]
    lights = [SUN, SPOT, POINT]
    lit = [s.with_shadow_maps(m) for s, m in zip(lights, shader.shadow_maps(scene, lights,
                                                                             size=32))]
    shader.shade(dev, MATS, lights, precision="float32")
    plain = shader.last_error_bound
    shader.shade(dev, MATS, lit, precision="float32")
    assert shader.last_error_bound == pytest.approx(plain, rel=1e-12) and plain > 0
    shader.shade(dev, MATS, lit, precision="auto")
    assert shader.last_precision in pp.PRECISIONS
