"""The rasteriser (pyphongcl/passes/raster.py, kernels/raster/visibility.cl) against trimesh
ray casting.

Reference: trimesh.ray.ray_triangle.ray_triangle_id (pure NumPy, float64) on the camera's own
rays (Camera.ray_directions), every hit kept, hits nearer than the near plane dropped, the
nearest taken. trimesh needs an rtree index only for the broad phase (`bounds` and
`intersection`); _BoxTree provides those two members in NumPy, so rtree is not required.

Which pixels are compared: every pixel whose answer is decided with margin. A pixel is left
out only if (a) its centre lies within EDGE_PX pixels of a projected triangle edge (the edges
clipped to z >= near), where float32 coverage and float64 ray casting may legitimately pick
different sides, (b) its two nearest hits have view depths within DEPTH_TIE relative, or (c) a
hit lies within DEPTH_TIE of the near plane. EDGE_PX: the kernel's edge positions are exact up
to float32 rounding of the camera-relative corners and of the pixel coordinates, ~6e-8 * W
pixels (kernels/raster/visibility.cl); 0.01 px is > 100x that, and leaves out well under 5% of
pixels.

Tolerances (float32 outputs), all divided by the cosine between the ray and the surface (the
ray/plane intersection, hence depth and barycentrics, is ill-conditioned as the ray grazes the
plane): depth and position to 2e-6 relative to the view depth (position: plus float32 rounding
of the world coordinate); normals to 2e-6 of the largest normal component. Observed: < 3e-7
for all three (x cosine), on both PoCLs.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

import trimesh
from trimesh.ray.ray_triangle import ray_triangle_id  # noqa: E402
from trimesh.triangles import points_to_barycentric  # noqa: E402

from conftest import assert_close, device_precisions  # noqa: E402

import pyphongcl as pp  # noqa: E402
from pyphongcl.meshes import MeshScene  # noqa: E402
from pyphongcl import _cl, layout  # noqa: E402
from pyphongcl.passes.raster import (SMALL_AREA, RasterGBuffer, camera_constants,  # noqa: E402
                                     has_int64_atomics, rasterize, rasterize_arrays)
from pyphongcl.scene import Camera  # noqa: E402

EDGE_PX = 0.01
DEPTH_TIE = 1e-5
DEPTH_RTOL = 2e-6
NORMAL_RTOL = 2e-6
MAX_EXCLUDED = 0.05


class _BoxTree:
    """The two members of an rtree.Index that trimesh's ray_triangle uses, in NumPy."""

    def __init__(self, triangles):
        self.lo, self.hi = triangles.min(axis=1), triangles.max(axis=1)
        self.bounds = np.concatenate([self.lo.min(axis=0), self.hi.max(axis=0)])

    def intersection(self, box):
        box = np.asarray(box, np.float64)
        return np.nonzero(np.all(self.lo <= box[3:], axis=1)
                          & np.all(self.hi >= box[:3], axis=1))[0]


def make_scene(triangles, normals=None, material_ids=None, n_materials=1):
    tri = np.asarray(triangles, np.float64)
    if normals is None:
        fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normals = np.repeat(fn[:, None, :], 3, axis=1)
    if material_ids is None:
        material_ids = np.zeros(len(tri), np.int32)
    mats = [pp.Material(diffuse=(0.5, 0.5, 0.5)) for _ in range(n_materials)]
    return MeshScene(tri, normals, material_ids, mats)


def project(camera, points):
    """float64 pixel coordinates (px, py) and view depth z of world points (..., 3)."""
    rel = np.asarray(points, np.float64) - camera.position
    x, y, z = rel @ camera.right, rel @ camera.true_up, rel @ camera.forward
    t = np.tan(np.radians(camera.fov_y) / 2.0)
    a = camera.width / camera.height
    with np.errstate(divide="ignore", invalid="ignore"):
        px = (x / (z * t * a) + 1.0) * camera.width / 2.0
        py = (1.0 - y / (z * t)) * camera.height / 2.0
    return px, py, z


def edge_distance(scene, camera, near):
    """(H, W): pixel distance from each pixel centre to the nearest projected triangle edge,
    the edges clipped to view depth >= near."""
    tri = scene.triangles
    a = tri[:, [0, 1, 2]].reshape(-1, 3)
    b = tri[:, [1, 2, 0]].reshape(-1, 3)
    za, zb = (a - camera.position) @ camera.forward, (b - camera.position) @ camera.forward
    keep = (za >= near) | (zb >= near)
    a, b, za, zb = a[keep], b[keep], za[keep], zb[keep]
    # clip each end lying before the near plane onto it (at least one end is in front)
    with np.errstate(divide="ignore", invalid="ignore"):
        ua = np.clip((near - za) / (zb - za), 0.0, 1.0)
        ub = np.clip((near - zb) / (za - zb), 0.0, 1.0)
    a, b = (np.where((za < near)[:, None], a + ua[:, None] * (b - a), a),
            np.where((zb < near)[:, None], b + ub[:, None] * (a - b), b))
    ax, ay, _ = project(camera, a)
    bx, by, _ = project(camera, b)
    h, w = camera.height, camera.width
    cx, cy = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    cx, cy = cx.ravel()[:, None], cy.ravel()[:, None]
    dx, dy = bx - ax, by - ay
    ll = dx * dx + dy * dy
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip(((cx - ax) * dx + (cy - ay) * dy) / np.where(ll > 0, ll, 1.0), 0.0, 1.0)
    dist = np.hypot(cx - (ax + s * dx), cy - (ay + s * dy))
    return dist.min(axis=1).reshape(h, w)


def reference(scene, camera, near):
    """trimesh ray casting: per pixel the nearest hit at view depth >= near."""
    h, w = camera.height, camera.width
    dirs = camera.ray_directions().reshape(-1, 3)
    origins = np.broadcast_to(camera.position, dirs.shape)
    tri = scene.triangles
    idx_tri, idx_ray, loc = ray_triangle_id(tri, origins, dirs, tree=_BoxTree(tri),
                                            multiple_hits=True)
    z = (loc - camera.position) @ camera.forward if len(loc) else np.zeros(0)
    n = h * w
    ids = np.full(n, -1, np.int64)
    best = np.full(n, np.inf)
    second = np.full(n, np.inf)
    position = np.zeros((n, 3))
    near_tie = np.zeros(n, bool)
    if len(loc):
        near_tie[idx_ray[np.abs(z - near) <= DEPTH_TIE * max(near, 1e-30) + 1e-12]] = True
        ok = z >= near
        idx_tri, idx_ray, loc, z = idx_tri[ok], idx_ray[ok], loc[ok], z[ok]
        order = np.lexsort((z, idx_ray))
        idx_tri, idx_ray, loc, z = idx_tri[order], idx_ray[order], loc[order], z[order]
        first = np.ones(len(z), bool)
        first[1:] = idx_ray[1:] != idx_ray[:-1]
        ids[idx_ray[first]] = idx_tri[first]
        best[idx_ray[first]] = z[first]
        position[idx_ray[first]] = loc[first]
        nxt = np.nonzero(~first)[0]
        nxt = nxt[first[nxt - 1]]  # second hit of each ray
        second[idx_ray[nxt]] = z[nxt]
    hit = ids >= 0
    normal = np.zeros((n, 3))
    cosine = np.ones(n)
    if hit.any():
        t = tri[ids[hit]]
        bary = points_to_barycentric(t, position[hit])
        normal[hit] = np.einsum("pk,pkc->pc", bary, scene.normals[ids[hit]])
        fn = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        cosine[hit] = np.abs(np.einsum("pc,pc->p", fn, dirs[hit])) / np.linalg.norm(fn, axis=1)
    with np.errstate(invalid="ignore"):
        tie = np.isfinite(second) & (second - best <= DEPTH_TIE * best)
    shape = (h, w)
    return dict(triangle_id=ids.reshape(shape), depth=best.reshape(shape),
                position=position.reshape(shape + (3,)), normal=normal.reshape(shape + (3,)),
                cosine=cosine.reshape(shape), ambiguous=(tie | near_tie).reshape(shape))


def compare(shader, scene, camera, near=None, atomics="auto", min_hits=1):
    out = rasterize_arrays(shader, scene, camera, near=near, atomics=atomics)
    near = out["near"]
    ref = reference(scene, camera, near)
    excluded = (edge_distance(scene, camera, near) < EDGE_PX) | ref["ambiguous"]
    frac = excluded.mean()
    assert frac <= MAX_EXCLUDED, f"{frac:.1%} of pixels excluded"
    keep = ~excluded
    ids, rid = out["triangle_id"], ref["triangle_id"]
    bad = keep & (ids != rid)
    assert not bad.any(), (f"{bad.sum()} pixel(s) hit another triangle, first at "
                           f"{tuple(np.argwhere(bad)[0])}: got {ids[bad][0]}, want {rid[bad][0]}")
    hit = keep & (rid >= 0)
    assert hit.sum() >= min_hits
    bg = ids < 0
    assert np.all(out["material_id"][bg] == -1) and np.all(np.isinf(out["depth"][bg]))
    assert np.array_equal(out["material_id"][~bg], scene.material_ids[ids[~bg]])
    z = ref["depth"][hit]
    ztol = DEPTH_RTOL * z / ref["cosine"][hit]
    err = np.abs(out["depth"][hit] - z)
    assert np.all(err <= ztol), f"depth error {np.max(err / ztol):.3g} x tolerance"
    world = ref["position"][hit]
    ptol = ztol + 2.0 ** -23 * np.abs(world).max(axis=1)
    perr = np.linalg.norm(out["position"][hit] - world, axis=1)
    assert np.all(perr <= ptol), f"position error {np.max(perr / ptol):.3g} x tolerance"
    rn = ref["normal"][hit]
    nerr = np.linalg.norm(out["normal"][hit] - rn, axis=1)
    nscale = np.abs(scene.normals).max()
    ntol = NORMAL_RTOL * nscale / ref["cosine"][hit]
    assert np.all(nerr <= ntol), f"normal error {np.max(nerr / ntol):.3g} x tolerance"
    return out, ref, keep


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=2, radius=1.3)
    v = m.vertices
    tri = v[m.faces] + np.array([0.2, -0.1, 0.0])
    return make_scene(tri, normals=v[m.faces] / 1.3)


def test_sphere_matches_ray_casting(shader, sphere):
    cam = Camera((0.7, 0.9, 4.5), (0.1, -0.2, 0.0), fov_y=40.0, width=96, height=72)
    out, ref, keep = compare(shader, sphere, cam, min_hits=1500)
    assert out["big_triangles"] == 0


def test_sphere_int32_fallback_identical(shader, sphere):
    cam = Camera((-2.0, 1.0, 3.5), (0.0, 0.0, 0.0), fov_y=50.0, width=64, height=48)
    a = rasterize_arrays(shader, sphere, cam, atomics="int32", coverage=True)
    if has_int64_atomics(shader.device):
        b = rasterize_arrays(shader, sphere, cam, atomics="int64", coverage=True)
        for k in ("position", "normal", "depth", "triangle_id", "material_id", "coverage"):
            assert np.array_equal(a[k], b[k]), k
    compare(shader, sphere, cam, atomics="int32", min_hits=500)


def test_box_materials_and_big_triangles(shader):
    m = trimesh.creation.box(extents=(2.0, 1.0, 1.5))
    tri = m.triangles
    ids = (np.arange(len(tri)) // 2 % 3).astype(np.int32)   # two triangles per face
    scene = make_scene(tri, material_ids=ids, n_materials=3)
    cam = Camera((2.5, 1.8, 3.0), (0.0, 0.0, 0.0), fov_y=45.0, width=80, height=64)
    out, _, _ = compare(shader, scene, cam, min_hits=1000)
    assert out["big_triangles"] > 0          # faces of ~500 px boxes: the tiled kernel
    assert set(np.unique(out["material_id"])) == {-1, 0, 1, 2}


@pytest.mark.parametrize("near_first", [False, True])
def test_depth_test_overlapping_triangles(shader, near_first):
    far = [(-1.0, -1.0, -3.0), (1.2, -0.8, -3.0), (0.0, 1.1, -3.0)]
    near = [(-0.8, 0.6, -2.0), (0.9, 0.7, -2.2), (0.1, -0.9, -1.8)]
    tri = [near, far] if near_first else [far, near]
    scene = make_scene(tri, material_ids=[0, 1], n_materials=2)
    cam = Camera((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), fov_y=60.0, width=64, height=64)
    out, ref, keep = compare(shader, scene, cam, min_hits=1000)
    near_id = 0 if near_first else 1
    both = keep & (ref["triangle_id"] == near_id)
    assert both.sum() > 300
    # where the near triangle is seen, the far one lies behind it on the same ray
    assert np.all(out["depth"][both] < 2.3)


def test_near_plane_and_behind_camera(shader):
    # a ground quad running far behind the camera (corners at w < 0), a triangle wholly behind
    # it, and a triangle crossing an explicit near plane
    ground = [[(-20.0, 0.0, 20.0), (20.0, 0.0, 20.0), (20.0, 0.0, -20.0)],
              [(-20.0, 0.0, 20.0), (20.0, 0.0, -20.0), (-20.0, 0.0, -20.0)]]
    behind = [[(-1.0, 0.5, 3.0), (1.0, 0.5, 3.0), (0.0, 2.0, 3.0)]]
    crossing = [[(-0.6, 0.3, 1.5), (0.8, 0.5, 0.8), (0.1, 1.6, -2.5)]]
    scene = make_scene(ground + behind + crossing, material_ids=[0, 0, 1, 2], n_materials=3)
    cam = Camera((0.0, 1.0, 1.0), (0.0, 0.6, -2.0), fov_y=70.0, width=80, height=60)
    out, ref, keep = compare(shader, scene, cam, min_hits=2000)
    assert not np.any(out["triangle_id"] == 2)
    assert np.any(out["triangle_id"] == 3) and np.any(out["triangle_id"] == 0)
    out2, ref2, keep2 = compare(shader, scene, cam, near=1.2, min_hits=2000)
    # the clipped part of the crossing triangle shows the ground (or sky) behind it
    clipped = keep2 & (ref["triangle_id"] == 3) & (ref["depth"] < 1.2)
    assert clipped.sum() > 20
    assert not np.any(out2["triangle_id"][clipped] == 3)


def test_camera_inside_large_triangles(shader):
    # a closed box around the camera: every pixel hits a wall, most walls cross z = 0
    m = trimesh.creation.box(extents=(6.0, 4.0, 5.0))
    scene = make_scene(m.triangles)
    cam = Camera((0.5, -0.3, 0.8), (2.0, 0.4, -1.0), fov_y=75.0, width=64, height=48)
    out, _, keep = compare(shader, scene, cam, min_hits=2500)
    assert np.all(out["triangle_id"] >= 0)


@pytest.mark.parametrize("exp", [-70, 50])
def test_scene_units_do_not_matter(shader, sphere, exp):
    # corners are rescaled by a power of two before float32: scaling the scene about the camera
    # by 2^exp changes nothing but the depths (exactly), even where float32 products of the raw
    # coordinates would under- or overflow
    cam = Camera((0.0, 0.0, 0.0), (0.1, 0.0, -1.0), fov_y=50.0, width=48, height=40)
    moved = make_scene(sphere.triangles + np.array([0.3, -0.2, -4.0]))
    scaled = make_scene(np.ldexp(moved.triangles, exp), normals=moved.normals)
    a = rasterize_arrays(shader, moved, cam)
    b = rasterize_arrays(shader, scaled, cam)
    assert (a["triangle_id"] >= 0).sum() > 300
    assert np.array_equal(a["triangle_id"], b["triangle_id"])
    hit = a["triangle_id"] >= 0
    assert np.array_equal(np.ldexp(a["depth"][hit], exp), b["depth"][hit])
    assert np.array_equal(a["normal"], b["normal"])


def test_far_from_origin(shader, sphere):
    offset = np.array([3.0e4, -1.0e4, 2.0e4])   # float32 world spacing ~2e-3 here
    scene = make_scene(sphere.triangles + offset, normals=sphere.normals)
    cam = Camera(offset + (0.5, 0.4, 4.0), offset, fov_y=45.0, width=64, height=48)
    compare(shader, scene, cam, min_hits=800)


# -- fill rule: coverage counts --------------------------------------------------------------

def _pixel_plane_camera(size):
    """Looking down -z from the origin with fov 90: the plane z = -1 maps to pixel coordinates
    exactly, px = (x + 1) size / 2, so corners placed on pixel centres put edges exactly through
    pixel centres (E == 0 ties; the float32 camera block is exact)."""
    cam = Camera((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), fov_y=90.0, width=size, height=size)
    block = camera_constants(cam, 0.5)
    assert np.all(block[:9] == np.round(block[:9]))
    return cam


def _to_plane(px, py, size):
    return np.stack([px / (size / 2.0) - 1.0, 1.0 - py / (size / 2.0),
                     -np.ones_like(px)], axis=-1)


def _grid_mesh(nx, ny, x0, y0, step, size, rng=None, flip=None):
    xs, ys = np.meshgrid(x0 + step * np.arange(nx + 1), y0 + step * np.arange(ny + 1))
    px, py = xs.astype(np.float64), ys.astype(np.float64)
    if rng is not None:  # jitter interior vertices (by < 0.29 step: every quad stays convex)
        inner = np.zeros_like(px, bool)
        inner[1:-1, 1:-1] = True
        px = px + np.where(inner, rng.uniform(-0.2, 0.2, px.shape) * step, 0)
        py = py + np.where(inner, rng.uniform(-0.2, 0.2, py.shape) * step, 0)
    v = _to_plane(px, py, size)
    tris = []
    for j in range(ny):
        for i in range(nx):
            a, b, c, d = v[j, i], v[j, i + 1], v[j + 1, i + 1], v[j + 1, i]
            if (i + j) % 2:
                tris += [(a, b, c), (a, c, d)]
            else:
                tris += [(a, b, d), (b, c, d)]
    tris = np.array(tris)
    if flip is not None:  # reverse the winding of some triangles
        mask = flip.random(len(tris)) < 0.5
        tris[mask] = tris[mask][:, ::-1]
    return tris


@pytest.mark.parametrize("step", [3, 5, 40])
def test_fill_rule_exact_ties(shader, step):
    size = 64
    cam = _pixel_plane_camera(size)
    x0, y0 = 6.5, 4.5                                # pixel centres
    n = max(1, 48 // step)
    tris = _grid_mesh(n, n, x0, y0, step, size, flip=np.random.default_rng(step))
    # a fan with 8 spokes through pixel centres, around a vertex on a pixel centre
    c = np.array([58.5, 58.5])
    ring = [(-4, -4), (0, -4), (4, -4), (4, 0), (4, 4), (0, 4), (-4, 4), (-4, 0)]
    fan = [(c, c + ring[k], c + ring[(k + 1) % 8]) for k in range(8)]
    fan = np.array([[_to_plane(np.array(p[0]), np.array(p[1]), size) for p in t] for t in fan])
    scene = make_scene(np.concatenate([tris, fan]))
    out = rasterize_arrays(shader, scene, cam, coverage=True)
    if step == 40:
        assert out["big_triangles"] > 0
    cov = out["coverage"]
    centres = np.arange(size) + 0.5
    inside_x = (centres >= x0) & (centres < x0 + n * step)    # top-left: left/top edges in
    inside_y = (centres >= y0) & (centres < y0 + n * step)
    want = (inside_y[:, None] & inside_x[None, :]).astype(np.uint32)
    fan_x = (centres >= c[0] - 4) & (centres < c[0] + 4)
    fan_y = (centres >= c[1] - 4) & (centres < c[1] + 4)
    want += (fan_y[:, None] & fan_x[None, :]).astype(np.uint32)
    assert np.array_equal(cov, want), np.argwhere(cov != want)[:5]
    assert np.array_equal(out["triangle_id"] >= 0, want > 0)


@pytest.mark.parametrize("seed", [0, 1])
def test_fill_rule_general_position(shader, seed):
    # a jittered grid on a tilted plane seen obliquely: every pixel inside covered exactly once
    rng = np.random.default_rng(seed)
    size = 64
    tris = _grid_mesh(10, 10, 6.0, 6.0, 5.2, size, rng=rng, flip=rng)
    theta = 0.5 + 0.3 * seed
    rot = np.array([[1, 0, 0], [0, np.cos(theta), -np.sin(theta)],
                    [0, np.sin(theta), np.cos(theta)]])
    tris = tris @ rot.T
    scene = make_scene(tris)
    cam = Camera((0.3, -0.5, 0.6), (0.0, -0.2, -1.5), fov_y=70.0, width=size, height=size)
    out = rasterize_arrays(shader, scene, cam, coverage=True)
    cov = out["coverage"]
    assert cov.max() <= 1
    # inside the outline (away from its boundary) nothing is missing
    ref = reference(scene, cam, out["near"])
    boundary = edge_distance(make_scene(_outline(tris)), cam, out["near"]) < EDGE_PX
    inside = (ref["triangle_id"] >= 0) & ~boundary
    assert inside.sum() > 1000
    assert np.all(cov[inside] == 1)


def _outline(tris):
    """Triangles whose edges include the boundary edges of the grid mesh (each boundary edge
    appears in exactly one triangle of the mesh)."""
    edges = {}
    for t in tris:
        for i in range(3):
            a, b = tuple(t[i]), tuple(t[(i + 1) % 3])
            key = tuple(sorted((a, b)))
            edges[key] = edges.get(key, 0) + 1
    boundary = [k for k, v in edges.items() if v == 1]
    return np.array([(a, b, b) for a, b in boundary]) + np.array([0.0, 0.0, 0.0])


def test_closed_mesh_coverage_is_even(shader, sphere):
    # a watertight mesh: every ray enters and leaves, so each pixel's fragment count is even
    cam = Camera((1.5, -2.0, 3.0), (0.1, 0.0, 0.0), fov_y=45.0, width=80, height=80)
    out = rasterize_arrays(shader, sphere, cam, coverage=True)
    cov = out["coverage"]
    assert np.all(cov % 2 == 0), np.argwhere(cov % 2)[:5]
    assert set(np.unique(cov)) == {0, 2}


def test_ground_grid_behind_camera_covered_once(shader):
    # a grid floor running behind the camera: shared edges with corners at w < 0
    n, ext = 12, 30.0
    xs = np.linspace(-ext, ext, n + 1)
    tris = []
    for i in range(n):
        for j in range(n):
            a, b = (xs[i], 0.0, xs[j]), (xs[i + 1], 0.0, xs[j])
            c, d = (xs[i + 1], 0.0, xs[j + 1]), (xs[i], 0.0, xs[j + 1])
            tris += [(a, b, c), (a, c, d)]
    scene = make_scene(tris)
    cam = Camera((0.3, 1.5, 0.2), (1.0, 0.9, -3.0), fov_y=80.0, width=64, height=48)
    out = rasterize_arrays(shader, scene, cam, coverage=True)
    cov = out["coverage"]
    assert cov.max() <= 1
    ref = reference(scene, cam, out["near"])
    floor = edge_distance(make_scene(_outline(np.array(tris))), cam, out["near"]) >= EDGE_PX
    seen = (ref["triangle_id"] >= 0) & floor
    assert seen.sum() > 800
    assert np.all(cov[seen] == 1)
    assert np.all(cov[ref["triangle_id"] < 0] == 0)


# -- API --------------------------------------------------------------------------------------

def test_rasterize_gbuffer(shader, sphere):
    cam = Camera((0.0, 0.0, 4.0), (0.0, 0.0, 0.0), fov_y=45.0, width=40, height=30)
    dev = rasterize(shader, sphere, cam)
    assert isinstance(dev, RasterGBuffer) and isinstance(dev, pp.DeviceGBuffer)
    assert np.array_equal(dev.origin, cam.position)
    assert np.array_equal(dev.camera_position, cam.position)
    g = dev.to_host()
    assert isinstance(g, pp.GBuffer)
    assert g.position.dtype == np.float64 and g.position.shape == (30, 40, 3)
    assert np.array_equal(g.camera_position, cam.position)
    assert g.depth.shape == (30, 40) and g.triangle_id.shape == (30, 40)
    assert np.array_equal(g.material_id >= 0, g.triangle_id >= 0)
    assert 0 < (g.material_id >= 0).mean() < 1
    valid = g.valid_mask()
    assert np.all(np.isfinite(g.position[valid])) and np.all(np.isfinite(g.normal[valid]))


def _host_planes(shader, dev, dtype=np.float32):
    planes = dev.planes(dtype)
    out = {}
    for name, n in (("position", 3 * dev.plane + 16), ("normal", 3 * dev.plane),
                    ("ids", dev.plane + 16)):
        host = np.empty(n, np.int32 if name == "ids" else dtype)
        cl.enqueue_copy(shader.queue, host, planes[name], is_blocking=True)
        out[name] = host
    return out


@pytest.mark.parametrize("atomics, size", [("int64", (37, 23)), ("int32", (37, 23)),
                                           ("int64", (100, 61))])
def test_device_gbuffer_matches_host_arrays(shader, sphere, atomics, size):
    """to_host(), .depth and .triangle_id are rasterize_arrays' arrays, bit for bit; the
    planes hold the camera-relative positions, the normals scaled per pixel by a power of two,
    and ids -1 on background and on every padding entry. Sizes: npix not a multiple of 16;
    the planar resolve's blocks (54, 382) not filling its last work-group (its streaming
    stores and the fence of each group's last work-item, on AVX CPUs)."""
    if atomics == "int64" and not has_int64_atomics(shader.device):
        pytest.skip("atomics int64: the device has no 64-bit atomics")
    cam = Camera((0.4, 0.3, 3.5), (0.0, 0.0, 0.0), fov_y=50.0, width=size[0], height=size[1])
    dev = rasterize(shader, sphere, cam, atomics=atomics)
    ref = rasterize_arrays(shader, sphere, cam, atomics=atomics)
    g = dev.to_host()
    for k in ("position", "normal", "depth", "triangle_id", "material_id"):
        assert np.array_equal(getattr(g, k), ref[k]), k
    assert np.array_equal(dev.depth, ref["depth"])
    assert np.array_equal(dev.triangle_id, ref["triangle_id"])
    assert dev.big_triangles == ref["big_triangles"] and dev.near == ref["near"]

    npix, plane = dev.npix, dev.plane
    assert plane > npix and plane % 16 == 0
    p = _host_planes(shader, dev)
    hit = ref["triangle_id"].reshape(-1) >= 0
    assert np.array_equal(p["ids"][:npix], ref["material_id"].reshape(-1))
    assert np.all(p["ids"][:npix][~hit] == -1) and np.all(p["ids"][npix:] == -1)
    assert dev.has_background and dev.max_id == ref["material_id"].max()
    pos = p["position"][:3 * plane].reshape(3, plane)[:, :npix].T
    rel = (ref["position"] - cam.position).reshape(-1, 3)
    assert np.array_equal(pos[hit], rel[hit].astype(np.float32))
    assert np.all(pos[~hit] == 0) and np.all(p["position"][3 * plane:] == 0)
    nrm = p["normal"].reshape(3, plane)[:, :npix].T
    want = ref["normal"].reshape(-1, 3)[hit]
    e = np.frexp(np.abs(want).max(axis=1))[1] - 1
    assert np.array_equal(nrm[hit], np.ldexp(want, -e[:, None]).astype(np.float32))
    assert np.all(np.abs(nrm[hit]).max(axis=1) >= 1) and np.all(np.abs(nrm[hit]).max(axis=1) < 2)


def test_device_gbuffer_shades_like_its_host_copy(shader, sphere):
    """Shading the device-resident result gives the image of uploading its host copy (the
    pre-device-resident path), in every precision, materials by id."""
    ids = np.arange(len(sphere.triangles)) % 3
    mats = [pp.Material(diffuse=(0.6, 0.2, 0.1), specular=(0.4,) * 3, shininess=30),
            pp.Material(diffuse=(0.1, 0.5, 0.3), specular=(0.2,) * 3, shininess=7),
            pp.Material(diffuse=(0.3, 0.3, 0.8))]
    scene = MeshScene(sphere.triangles, sphere.normals, ids, mats)
    cam = Camera((0.5, 0.8, 3.8), (0.1, 0.0, 0.0), fov_y=45.0, width=48, height=36)
    lights = pp.PointLights([(2.0, 2.0, 3.0), (-2.0, 1.0, 2.0)], [(1.0, 0.9, 0.8),
                                                                  (0.3, 0.3, 0.5)])
    dev = shader.rasterize(scene, cam)
    host = dev.to_host()
    precisions = ["float32", "fast"] + (["float64"] if shader.has_fp64 else [])
    for precision in precisions:
        a = shader.shade(dev, mats, lights, model="blinn-phong", precision=precision,
                         background=(0.1, 0.2, 0.3))
        b = shader.shade(host, mats, lights, model="blinn-phong", precision=precision,
                         background=(0.1, 0.2, 0.3))
        assert np.array_equal(a, b), precision
        assert a.std() > 0.01
    if shader.has_fp64:
        p64, p32 = _host_planes(shader, dev, np.float64), _host_planes(shader, dev)
        assert np.array_equal(p64["position"], p32["position"].astype(np.float64))
        assert np.array_equal(p64["normal"], p32["normal"].astype(np.float64))


def test_second_rasterize_allocates_no_pool_blocks(shader, sphere):
    cam = Camera((0.0, 0.0, 4.0), (0.0, 0.0, 0.0), width=64, height=48)
    cam2 = Camera((0.3, 0.2, 4.2), (0.0, 0.0, 0.0), width=64, height=48)
    pool = _cl.buffers(shader.context)
    dev = rasterize(shader, sphere, cam)
    del dev
    blocks = pool.blocks
    for c in (cam2, cam, cam2):
        dev = rasterize(shader, sphere, c)
        assert dev.has_background
        del dev
        assert pool.blocks == blocks
    # holding each result while the next is made: one more set, then steady
    dev = rasterize(shader, sphere, cam)
    dev = rasterize(shader, sphere, cam2)
    steady = pool.blocks
    for c in (cam, cam2, cam):
        dev = rasterize(shader, sphere, c)
        assert pool.blocks == steady
    assert dev.max_id == 0


def test_scene_upload_cached_and_refreshed(shader, sphere):
    """The scene is uploaded once per MeshScene; new arrays on the scene are noticed."""
    from pyphongcl.passes import raster as raster_pass

    scene = MeshScene(sphere.triangles.copy(), sphere.normals, sphere.material_ids,
                      sphere.materials)
    cam = Camera((0.0, 0.0, 4.0), (0.0, 0.0, 0.0), width=40, height=30)
    a = rasterize_arrays(shader, scene, cam)
    data = raster_pass._scene_data(shader.context, scene, False)
    assert raster_pass._scene_data(shader.context, scene, False) is data
    scene.triangles = scene.triangles + np.array([0.0, 0.5, 0.0])
    b = rasterize_arrays(shader, scene, cam)
    fresh = MeshScene(scene.triangles, scene.normals, scene.material_ids, scene.materials)
    c = rasterize_arrays(shader, fresh, cam)
    assert not np.array_equal(a["triangle_id"], b["triangle_id"])
    for k in ("position", "normal", "depth", "triangle_id"):
        assert np.array_equal(b[k], c[k]), k
    kept, key = raster_pass.scenes(shader.context), id(fresh)
    assert key in kept
    del fresh
    import gc
    gc.collect()
    assert key not in kept


def test_queue_wait_for_and_profiling(shader, sphere):
    q = cl.CommandQueue(shader.context,
                        properties=cl.command_queue_properties.PROFILING_ENABLE)
    marker = cl.enqueue_marker(q)
    cam = Camera((0.0, 0.0, 4.0), (0.0, 0.0, 0.0), width=32, height=24)
    out = rasterize_arrays(shader, sphere, cam, queue=q, wait_for=[marker])
    base = rasterize_arrays(shader, sphere, cam)
    assert np.array_equal(out["triangle_id"], base["triangle_id"])
    assert set(out["timings"]) >= {"upload", "setup_small", "big", "resolve", "visibility"}
    assert "timings" not in base


def test_nothing_visible(shader, sphere):
    cam = Camera((0.0, 0.0, 4.0), (0.0, 0.0, 10.0), width=16, height=16)  # looking away
    out = rasterize_arrays(shader, sphere, cam)
    assert np.all(out["triangle_id"] == -1) and np.all(np.isinf(out["depth"]))


def test_validation(shader, sphere):
    cam = Camera((0.0, 0.0, 4.0), (0.0, 0.0, 0.0), width=8, height=8)
    with pytest.raises(TypeError, match="shader"):
        rasterize(object(), sphere, cam)
    with pytest.raises(TypeError, match="scene"):
        rasterize(shader, sphere.triangles, cam)
    with pytest.raises(TypeError, match="camera"):
        rasterize(shader, sphere, "camera")
    empty = MeshScene(np.zeros((0, 3, 3)), np.zeros((0, 3, 3)), np.zeros(0, np.int32))
    with pytest.raises(ValueError, match="no triangles"):
        rasterize(shader, empty, cam)
    for bad in (0.0, -1.0, float("nan"), float("inf"), 1e-50):
        with pytest.raises(ValueError, match="near"):
            rasterize(shader, sphere, cam, near=bad)
    with pytest.raises(TypeError, match="near"):
        rasterize(shader, sphere, cam, near="1")
    with pytest.raises(ValueError, match="atomics"):
        rasterize_arrays(shader, sphere, cam, atomics="int16")
    with pytest.raises(TypeError, match="queue"):
        rasterize(shader, sphere, cam, queue="q")
    other = cl.Context([shader.device])
    with pytest.raises(ValueError, match="context"):
        rasterize(shader, sphere, cam, queue=cl.CommandQueue(other))
    with pytest.raises(TypeError, match="wait_for"):
        rasterize(shader, sphere, cam, wait_for=[1])
    assert SMALL_AREA > 0


def test_scene_far_from_the_origin_shades_like_one_near_it(shader):
    """The G-buffer pass keeps the camera-relative frame: positions are camera-relative on the
    device and world positions are made in float64 on the host, so a rasterised scene
    translated by 1e6 shades like the original (float32 world positions would be off by
    ~0.06 there)."""
    tri = np.array([[[-1, 0, -1], [1, 0, -1], [1, 0, 1]], [[-1, 0, -1], [1, 0, 1], [-1, 0, 1]],
                    [[-0.5, 0, 0], [0.5, 0, 0], [0, 1, -0.3]]], float)
    nrm = np.zeros_like(tri)
    nrm[:2] = (0, 1, 0)
    nrm[2] = np.cross(tri[2, 1] - tri[2, 0], tri[2, 2] - tri[2, 0])
    mats = [pp.Material(diffuse=(0.6,) * 3, specular=(0.5,) * 3, shininess=64)]
    images = []
    for off in (0.0, 1e6):
        o = np.array([off, 0.0, off])
        scene = pp.MeshScene(tri + o, nrm, np.zeros(3, int), mats)
        cam = Camera(np.array([0, 1.5, 3]) + o, np.array([0, 0.3, 0]) + o, width=64, height=48)
        g = shader.rasterize(scene, cam)
        lights = pp.PointLights([np.array([0.3, 1.5, 0.8]) + o], [(1, 1, 1)])
        images.append(shader.shade(g, mats, lights, model="blinn-phong"))
    assert np.abs(images[1] - images[0]).max() < 1e-4


def test_device_normals_scaled_like_upload_for_tiny_and_huge_normals(shader):
    """Per-pixel power-of-two scaling of the normal planes (kernels/gbuffer.cl planarize's):
    the bit path for ordinary maxima, the builtins for a subnormal one, as the upload does."""
    tri = np.array([[[-1, -1, 0], [1, -1, 0], [0, 1, 0]], [[-1, -1, -1], [1, -1, -1], [0, 1, -1]]],
                   float)
    nrm = np.zeros_like(tri)
    nrm[0] = (0.0, 3e-41, 1e-40)    # float32 subnormals; the other triangle keeps nmax ~ 1e3
    nrm[1] = (0.0, 0.0, 1e3)
    mats = [pp.Material(diffuse=(0.6, 0.6, 0.6), specular=(0.3,) * 3, shininess=20)]
    scene = MeshScene(tri, nrm, np.zeros(2, np.int32), mats)
    cam = Camera((0.2, 0.1, 3.0), (0.0, 0.0, 0.0), width=24, height=20)
    dev = rasterize(shader, scene, cam)
    ref = rasterize_arrays(shader, scene, cam)
    hit = ref["triangle_id"].reshape(-1) >= 0
    assert np.any(ref["triangle_id"] == 0)
    p = _host_planes(shader, dev)
    nrm_p = p["normal"].reshape(3, dev.plane)[:, :dev.npix].T[hit]
    upload = shader.upload(dev.to_host())
    q = _host_planes(shader, upload)
    assert np.array_equal(nrm_p, q["normal"].reshape(3, dev.plane)[:, :dev.npix].T[hit])
    big = np.abs(nrm_p).max(axis=1)
    if shader.device.single_fp_config & cl.device_fp_config.DENORM:
        assert np.all(big >= 1) and np.all(big < 2)
    else:   # float32 subnormals flushed to 0 on the device (e.g. Mesa rusticl): normal 0
        on_sub = (ref["triangle_id"].reshape(-1) == 0)[hit]
        assert np.all(big[on_sub] == 0)
        assert np.all(big[~on_sub] >= 1) and np.all(big[~on_sub] < 2)
    lights = pp.PointLights([(1.0, 1.0, 2.0)], [(1.0, 1.0, 1.0)])
    assert np.array_equal(shader.shade(dev, mats, lights), shader.shade(upload, mats, lights))


def test_host_corners_match_device_corners(shader, sphere, monkeypatch):
    """Without float64 on the device the camera-relative corners are made on the host: the
    same float64 difference, power-of-two scale and rounding as raster_corners."""
    from pyphongcl.passes import raster_visibility   # where the visibility launches ask

    cam = Camera((0.7, 0.9, 4.5), (0.1, -0.2, 0.0), fov_y=40.0, width=48, height=36)
    a = rasterize_arrays(shader, sphere, cam)
    monkeypatch.setattr(raster_visibility, "_has_fp64", lambda device: False)
    b = rasterize_arrays(shader, sphere, cam)
    far = MeshScene(sphere.triangles + 1e6, sphere.normals, sphere.material_ids,
                    sphere.materials)
    cam_far = Camera(cam.position + 1e6, np.array([0.1, -0.2, 0.0]) + 1e6, fov_y=40.0,
                     width=48, height=36)
    c = rasterize_arrays(shader, far, cam_far)
    monkeypatch.undo()
    d = rasterize_arrays(shader, far, cam_far)
    for k in ("position", "normal", "depth", "triangle_id", "material_id"):
        assert np.array_equal(a[k], b[k]), k
        assert np.array_equal(c[k], d[k]), k


# -- the atomic path's self-check ----------------------------------------------------------------

def test_atomic_self_check_passes_here(shader, sphere):
    from pyphongcl.passes import raster as raster_pass

    assert raster_pass.atomics_work(shader, "int32")
    if has_int64_atomics(shader.device):
        assert raster_pass.atomics_work(shader, "int64")
    cam = Camera((0.0, 0.0, 4.0), (0.0, 0.0, 0.0), width=16, height=12)
    want = "int64" if has_int64_atomics(shader.device) else "int32"
    assert rasterize(shader, sphere, cam).atomics == want
    assert rasterize_arrays(shader, sphere, cam, atomics="int32")["atomics"] == "int32"


def test_atomic_self_check_falls_back_and_raises(shader, sphere, monkeypatch):
    """A device whose int64 path fails the check rasterises with int32 ("auto"), or raises
    naming the device (explicit "int64"); if int32 fails too, a RuntimeError, never an empty
    image. A fresh context each time: the check is memoised per context."""
    from pyphongcl.passes import raster_atomics   # where atomics_work finds probe_atomics

    cam = Camera((0.4, 0.3, 3.5), (0.0, 0.0, 0.0), fov_y=50.0, width=24, height=18)
    ref = rasterize_arrays(shader, sphere, cam, atomics="int32")
    calls = []

    def int64_broken(sh, kind):
        calls.append(kind)
        return kind != "int64"

    monkeypatch.setattr(raster_atomics, "probe_atomics", int64_broken)
    fresh = pp.Shader(shader.device)
    dev = rasterize(fresh, sphere, cam)
    assert dev.atomics == "int32"
    assert np.array_equal(dev.triangle_id, ref["triangle_id"])
    rasterize(fresh, sphere, cam)
    assert calls == (["int64", "int32"] if has_int64_atomics(shader.device) else ["int32"])
    name = shader.device.name.strip()
    if has_int64_atomics(shader.device):
        with pytest.raises(RuntimeError, match="int64.*self-check") as exc:
            rasterize(fresh, sphere, cam, atomics="int64")
        assert name in str(exc.value)

    monkeypatch.setattr(raster_atomics, "probe_atomics", lambda sh, kind: False)
    broken = pp.Shader(shader.device)
    for atomics in ("auto", "int32"):
        with pytest.raises(RuntimeError, match="self-check") as exc:
            rasterize_arrays(broken, sphere, cam, atomics=atomics)
        assert name in str(exc.value)


# -- base-colour textures (kernels/texture.h, raster_resolve_textured) ---------------------------
# Reference: per covered pixel, the camera's float64 ray met with the plane of the triangle the
# kernel chose, its barycentrics (trimesh.triangles.points_to_barycentric) and the corners'
# texture coordinates give the exact (s, t); the expected diffuse is the material's float32 kd
# times the bilinear, repeat-wrapped sample of the float32 texels (NumPy, float64). Nearest-texel
# expectations come from trimesh's own lookup, trimesh.visual.color.uv_to_color, on the 8-bit
# image, sRGB-decoded.
#
# Tolerance (texture_tolerance), derived, not fitted: the kernel's barycentrics carry the
# error this file's header bounds for the quantities made from them (2e-6 relative; observed
# < 3e-7), so its (s, t), a sum of three corner coordinates times barycentrics, is within
# UV_ERR = 3 * 2e-6 * (1 + the corners' largest |coordinate| after the host's shift by whole
# periods), plus float32 rounding of the corners themselves (2^-24 relative, inside that).
# The bilinear sample is Lipschitz in the texel coordinates (x = s W, y = t H) with constant
# L = the largest difference between two neighbouring texels (wrap included), per axis, so
# the sample moves by at most L (W + H) UV_ERR; the blend itself is 6 float32 operations on
# values <= max texel, and the product with kd one more: 8 ulp of the largest texel. Both times
# kd. Observed: well inside (the test prints nothing; the assertion reports the ratio).
UV_BARY_ERR = 2e-6


def _pixel_uvs(scene, camera, tri_id):
    """(mask of covered pixels, (n, 2) float64 texture coordinates there)."""
    hit = tri_id >= 0
    t = tri_id[hit]
    corners = scene.triangles[t]
    d = camera.ray_directions()[hit]
    n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    dist = np.einsum("ij,ij->i", corners[:, 0] - camera.position, n) / np.einsum("ij,ij->i",
                                                                                   d, n)
    points = camera.position + dist[:, None] * d
    bary = points_to_barycentric(corners, points)
    return hit, np.einsum("ik,ikc->ic", bary, scene.uvs[t])


def _bilinear(image, s, t):
    """The bilinear, repeat-wrapped sample of (H, W, 3) `image` at (n,) s, t (texel (i, j),
    row j from the top, centred at ((i + 0.5) / W, 1 - (j + 0.5) / H)), float64."""
    img = np.asarray(image, np.float64)
    h, w = img.shape[:2]
    x = (s - np.floor(s)) * w - 0.5
    y = (1.0 - (t - np.floor(t))) * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    ax, ay = (x - x0)[:, None], (y - y0)[:, None]
    i0, j0 = x0.astype(np.int64) % w, y0.astype(np.int64) % h
    i1, j1 = (i0 + 1) % w, (j0 + 1) % h
    top = (1 - ax) * img[j0, i0] + ax * img[j0, i1]
    bottom = (1 - ax) * img[j1, i0] + ax * img[j1, i1]
    return (1 - ay) * top + ay * bottom


def texture_tolerance(image, kd, uv_extent):
    """The bound derived above for one material: (3,) per channel."""
    img = np.asarray(image, np.float64)
    h, w = img.shape[:2]
    lip = max(np.abs(np.roll(img, -1, axis=1) - img).max(),
              np.abs(np.roll(img, -1, axis=0) - img).max())
    uv_err = 3 * UV_BARY_ERR * (1.0 + uv_extent)
    kd = np.asarray(kd, np.float32).astype(np.float64)
    return kd * (lip * (w + h) * uv_err + 8 * 2.0 ** -24 * img.max())


def _expected_diffuse(scene, camera, tri_id):
    """(mask, (n, 3) expected diffuse, (n, 3) tolerance) from the scene's float32 data."""
    hit, uv = _pixel_uvs(scene, camera, tri_id)
    mats = scene.material_ids[tri_id[hit]]
    want, tol = np.zeros((len(uv), 3)), np.zeros((len(uv), 3))
    for m, (mat, tex) in enumerate(zip(scene.materials, scene.textures)):
        sel = mats == m
        kd = np.float32(mat.diffuse).astype(np.float64)
        nan = sel & np.isnan(uv[:, 0])
        want[nan] = kd
        tol[nan] = 2.0 ** -24 * kd
        sel &= ~nan
        if tex is None:
            want[sel] = kd
            tol[sel] = 2.0 ** -24 * kd
            continue
        s, t = uv[sel, 0], uv[sel, 1]
        want[sel] = kd * _bilinear(tex.image, s, t)
        corners = scene.uvs[tri_id[hit][sel]]
        extent = np.abs(corners - np.floor(corners.min(axis=1, keepdims=True))).max()
        tol[sel] = texture_tolerance(tex.image, kd, extent)
    return hit, uv, want, tol


def _check_diffuse(shader, scene, camera, what=""):
    dev = shader.rasterize(scene, camera)
    assert dev.pixel_channels == ("diffuse",)
    host = dev.to_host()
    tri_id = np.asarray(dev.triangle_id)
    hit, uv, want, tol = _expected_diffuse(scene, camera, tri_id)
    got = np.asarray(host.diffuse, np.float64)
    assert np.all(got[~hit] == 0)
    err = np.abs(got[hit] - want)
    worst = np.unravel_index(np.argmax(err / np.maximum(tol, 1e-30)), err.shape)
    assert np.all(err <= tol), (f"{what}: diffuse error {err[worst]:.3g} > {tol[worst]:.3g} "
                                f"(x{(err / np.maximum(tol, 1e-30)).max():.2f}) at covered pixel "
                                f"{worst[0]}, uv {uv[worst[0]]}")
    return dev, host, hit, uv, got


def _quad_camera(n):
    """Looking down -z at the quad [0, 1]^2 (z = 0), which fills the n x n image exactly."""
    d = 2.0
    return Camera((0.5, 0.5, d), (0.5, 0.5, 0.0), up=(0.0, 1.0, 0.0),
                  fov_y=2.0 * np.degrees(np.arctan(0.5 / d)), width=n, height=n)


class _Image:
    """The members of a PIL image that trimesh.visual.color.uv_to_color uses (Pillow is not a
    dependency): width, height, convert("RGBA")."""

    def __init__(self, rgb8):
        self.height, self.width = rgb8.shape[:2]
        self._rgba = np.concatenate([rgb8, np.full(rgb8.shape[:2] + (1,), 255, np.uint8)], 2)

    def convert(self, mode):
        assert mode == "RGBA"
        return self._rgba


@pytest.mark.parametrize("kind", ["obj", "glb"])
def test_texture_bilinear_matches_trimesh_lookup(shader, tmp_path, kind):
    """A 4x4 sRGB PNG on a quad over 12x12 pixels (3 pixels per texel), loaded from an OBJ/MTL
    (map_Kd, Kd multiplied) or a GLB (baseColorTexture, baseColorFactor multiplied): bilinear
    everywhere; at the pixels on texel centres (every third) trimesh's nearest lookup; and
    elsewhere clearly not nearest (the filter is bilinear)."""
    from test_texture import random_rgb8, write_image, write_quad_gltf, write_quad_obj

    rgb8 = random_rgb8(np.random.default_rng(11), 4, 4)
    png = write_image(tmp_path / "tex.png", rgb8)
    path = (write_quad_obj(tmp_path) if kind == "obj"
            else write_quad_gltf(tmp_path / "quad.glb", [png]))
    scene = pp.load_scene(path)
    assert scene.has_textures
    cam = _quad_camera(12)
    dev, host, hit, uv, got = _check_diffuse(shader, scene, cam, kind)
    assert hit.all()
    kd = np.float32(scene.materials[0].diffuse).astype(np.float64)
    assert not np.allclose(kd, 1.0)   # the factor is in the test
    # texel coordinates of the pixels; on texel centres every third pixel
    x, y = uv[:, 0] * 4 - 0.5, (1 - uv[:, 1]) * 4 - 0.5
    centre = (np.abs(x - np.round(x)) < 1e-6) & (np.abs(y - np.round(y)) < 1e-6)
    assert centre.sum() == 16
    nearest = kd * pp.meshes.srgb_to_linear(
        trimesh.visual.color.uv_to_color(uv, _Image(rgb8))[:, :3] / 255.0)
    tol = texture_tolerance(scene.textures[0].image, kd, 1.0) + kd * 2e-6 * 8
    assert np.all(np.abs(got[hit][centre] - nearest[centre]) <= tol)
    assert np.abs(got[hit][~centre] - nearest[~centre]).max() > 100 * tol.max()


def test_texture_repeat_wrap_several_textures_and_untextured(shader):
    """Three quads side by side: texture coordinates far outside [0, 1] (repeat), a 3x5
    texture; an untextured material (constant kd); a 2x1 texture with coordinates near 1000
    (the host's shift by whole periods keeps their digits). One triangle without coordinates
    (NaN): its material's kd."""
    rng = np.random.default_rng(12)
    quad = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float64)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    tris, uvs, ids = [], [], []
    span = [(-1.25, 2.75), (0.0, 1.0), (1000.1, 1002.6)]
    for k, (lo, hi) in enumerate(span):
        q = quad + (k, 0, 0)
        tris.append(q[faces])
        uvs.append((lo + (hi - lo) * quad[:, :2])[faces])
        ids += [k, k]
    tri, uv = np.concatenate(tris), np.concatenate(uvs)
    uv[1] = np.nan   # quad 0's second triangle has no coordinates
    nrm = np.tile((0.0, 0.0, 1.0), (len(tri), 3, 1))
    mats = [pp.Material(diffuse=(0.9, 0.6, 0.3)), pp.Material(diffuse=(0.2, 0.4, 0.8)),
            pp.Material(diffuse=(1.0, 1.0, 1.0))]
    texs = [pp.meshes.Texture(rng.uniform(0, 1, (5, 3, 3))), None,
            pp.meshes.Texture(rng.uniform(0, 2, (1, 2, 3)))]
    scene = MeshScene(tri, nrm, ids, mats, uvs=uv, textures=texs)
    d = 2.0
    cam = Camera((1.5, 0.5, d), (1.5, 0.5, 0.0), up=(0.0, 1.0, 0.0),
                 fov_y=2.0 * np.degrees(np.arctan(0.5 / d)), width=36, height=12)
    dev, host, hit, uvp, got = _check_diffuse(shader, scene, cam, "wrap")
    mat = scene.material_ids[dev.triangle_id[hit]]
    assert hit.all() and set(mat) == {0, 1, 2}
    outside = (mat == 0) & ((uvp[:, 0] < 0) | (uvp[:, 0] > 1))
    assert outside.sum() > 20
    assert np.all(got[hit][mat == 1] == np.float32(mats[1].diffuse))
    assert np.all(got[hit][np.isnan(uvp[:, 0])] == np.float32(mats[0].diffuse))


def test_texture_gbuffer_shades_like_its_host_copy(shader, tmp_path):
    """The per-pixel diffuse planes feed the shading: the device G-buffer shades as its host
    copy (with .diffuse) does, in every precision (float64: planes widened), and the kd of the
    materials given to shade no longer matters; diffuse colours are taken at the call, so a
    replaced scene.materials is seen by the next rasterize."""
    from test_texture import random_rgb8, write_image, write_quad_obj

    write_image(tmp_path / "tex.png", random_rgb8(np.random.default_rng(13), 4, 4))
    scene = pp.load_scene(write_quad_obj(tmp_path))
    cam = Camera((0.6, 0.4, 1.6), (0.5, 0.5, 0.0), up=(0.0, 1.0, 0.0), fov_y=50.0, width=20,
                 height=16)
    lights = pp.PointLights([(0.5, 1.5, 2.0)], [(1.0, 0.9, 0.8)])
    dev = shader.rasterize(scene, cam)
    host = dev.to_host()
    assert host.diffuse is not None and dev.has_background
    other = [pp.Material(diffuse=(0.0, 0.0, 0.0), specular=(0.3,) * 3, shininess=20)]
    for precision in device_precisions(shader):
        a = shader.shade(dev, other, lights, model="blinn-phong", precision=precision)
        b = shader.shade(host, other, lights, model="blinn-phong", precision=precision)
        assert np.array_equal(a, b), precision
        ref = pp.reference.shade(host, other, lights, model="blinn-phong")
        assert_close(a, ref, precision, n_max=20, what="textured")
        assert a[..., 0].std() > 0.01
    v = shader.variant(dev, other, lights)
    assert v.kd_src == layout.SRC_PIXEL and v.pixel_planes == layout.PIXEL_BITS["diffuse"]

    scene.materials = [pp.Material(diffuse=(0.25, 0.5, 0.125))]
    _check_diffuse(shader, scene, cam, "replaced materials")


def test_untextured_scene_variant_and_planes_unchanged(shader, sphere, tmp_path, monkeypatch):
    """No texture: the untextured resolve, no diffuse planes, the variant of before (kd from
    the table); also for a scene with coordinates but no texture (an OBJ with vt, no map_Kd),
    and for textures=[None]."""
    from pyphongcl.passes import raster as raster_pass
    from test_texture import write_quad_obj

    names = []
    real = raster_pass._cl.kernel

    def recording(ctx, program, name):
        names.append(name)
        return real(ctx, program, name)

    monkeypatch.setattr(raster_pass._cl, "kernel", recording)
    vt_only = pp.load_scene(write_quad_obj(tmp_path, map_kd=""))
    with_uvs = MeshScene(sphere.triangles, sphere.normals, sphere.material_ids,
                         sphere.materials, uvs=np.zeros(sphere.triangles.shape[:2] + (2,)),
                         textures=[None])
    lights = pp.PointLights([(0.0, 2.0, 3.0)], [(1.0, 1.0, 1.0)])
    for scene in (sphere, vt_only, with_uvs):
        cam = Camera((0.2, 0.3, 4.0), (0.0, 0.0, 0.0), width=16, height=12)
        names.clear()
        dev = shader.rasterize(scene, cam)
        assert "raster_resolve_planar" in names and "raster_resolve_textured" not in names
        assert dev.pixel_channels == ()
        assert set(dev.planes(np.float32)) == {"position", "normal", "ids"}
        assert dev.to_host().diffuse is None
        v = shader.variant(dev, scene.materials, lights)
        assert v.kd_src == layout.SRC_CONST and v.pixel_planes == 0


def test_host_arrays_of_a_raster_gbuffer_name_to_host(shader, sphere):
    """Code written for the host GBuffer rasterize returned before (gb.material_id,
    gb.position) is told where the arrays went."""
    cam = Camera((0.2, 0.3, 4.0), (0.0, 0.0, 0.0), width=16, height=12)
    dev = shader.rasterize(sphere, cam)
    for name in ("material_id", "position", "normal"):
        with pytest.raises(AttributeError, match=rf"to_host\(\)\.{name}"):
            getattr(dev, name)
        assert getattr(dev.to_host(), name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        dev.nonsense
    assert getattr(dev, "material_id", None) is None   # getattr with a default still works


def test_row_divisor_is_exact_division():
    """raster_resolve_planar's row of pixel p, (p * magic) >> shift, is p // width for every
    width and every p below 2^31 (checked at the edges of rows and of the range)."""
    from pyphongcl.passes.raster import row_divisor

    rng = np.random.default_rng(3)
    widths = list(range(1, 300)) + [1920, 2 ** 23 - 1, 2 ** 23, 2 ** 27 - 64] + \
        [int(w) for w in rng.integers(1, 2 ** 23, 200)]
    for w in widths:
        magic, shift = row_divisor(w)
        assert 0 < magic < 2 ** 32
        top = (2 ** 31 - 1) // w * w
        ps = [0, 1, w - 1, w, w + 1, top - 1, top, 2 ** 31 - 1] + \
            [int(p) for p in rng.integers(0, 2 ** 31, 20)]
        for p in ps:
            if p >= 0:
                assert (p * magic) >> shift == p // w, (w, p)
    with pytest.raises(ValueError, match="width"):
        row_divisor(0)
