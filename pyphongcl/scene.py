"""Scenes: a pinhole Camera and the built-in analytic demo scene (spheres on a plane).

The demo's G-buffer is ray-cast exactly in NumPy (float64), so it needs no mesh file and no
rasteriser: `demo_gbuffer` is also the benchmark's structured scene.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ._validate import as_float_array, require_finite
from .gbuffer import GBuffer
from .lights import DirectionalLights, PointLights
from .materials import Material


class Camera:
    """Pinhole camera: position, look_at, up, vertical field of view in degrees, image size.
    Pixel centres are at +0.5; row 0 is the top of the image."""

    def __init__(self, position: ArrayLike, look_at: ArrayLike, up: ArrayLike = (0.0, 1.0, 0.0),
                 fov_y: float = 45.0, width: int = 640, height: int = 480) -> None:
        self.position = as_float_array("Camera.position", position, ndim=1)
        self.look_at = as_float_array("Camera.look_at", look_at, ndim=1)
        self.up = as_float_array("Camera.up", up, ndim=1)
        for name, v in (("position", self.position), ("look_at", self.look_at),
                        ("up", self.up)):
            if v.shape != (3,):
                raise ValueError(f"Camera.{name}: expected shape (3,), got {v.shape}")
            require_finite(f"Camera.{name}", v)
        if not 0.0 < float(fov_y) < 180.0:
            raise ValueError(f"Camera.fov_y: expected degrees in (0, 180), got {fov_y}")
        for name, v in (("width", width), ("height", height)):
            if int(v) != v or int(v) < 1:
                raise ValueError(f"Camera.{name}: expected a positive integer, got {v}")
        self.fov_y, self.width, self.height = float(fov_y), int(width), int(height)
        forward = self.look_at - self.position
        if not np.linalg.norm(forward) > 0:
            raise ValueError("Camera.look_at: must differ from Camera.position")
        self.forward = forward / np.linalg.norm(forward)
        right = np.cross(self.forward, self.up)
        if not np.linalg.norm(right) > 1e-12:
            raise ValueError("Camera.up: must not be parallel to the viewing direction")
        self.right = right / np.linalg.norm(right)
        self.true_up = np.cross(self.right, self.forward)

    def ray_directions(self) -> np.ndarray:
        """(H, W, 3) unit ray directions through the pixel centres."""
        t = np.tan(np.radians(self.fov_y) / 2.0)
        aspect = self.width / self.height
        xs = ((np.arange(self.width) + 0.5) / self.width * 2.0 - 1.0) * t * aspect
        ys = (1.0 - (np.arange(self.height) + 0.5) / self.height * 2.0) * t
        # one (H, W) plane a component, then one pass into the (H, W, 3) result: a third of
        # the time of the broadcast (H, W, 3) temporaries, and the same operations in the
        # same order (bit for bit forward + x right + y up, over sqrt(x^2 + y^2 + z^2))
        planes = [self.forward[k] + xs[None, :] * self.right[k] + ys[:, None] * self.true_up[k]
                  for k in range(3)]
        length = np.sqrt(planes[0] * planes[0] + planes[1] * planes[1] + planes[2] * planes[2])
        d = np.empty((self.height, self.width, 3))
        for k in range(3):
            np.divide(planes[k], length, out=d[..., k])
        return d


def _sphere_grid(count, seed):
    rng = np.random.default_rng(seed)
    centres, radii = [], []
    side = int(np.ceil(np.sqrt(count)))
    for i in range(count):
        gx, gz = i % side, i // side
        r = rng.uniform(0.35, 0.75)
        x = (gx - (side - 1) / 2) * 2.0 + rng.uniform(-0.3, 0.3)
        z = -(gz * 2.0) - 1.0 + rng.uniform(-0.3, 0.3)
        centres.append((x, r, z))
        radii.append(r)
    return np.array(centres), np.array(radii)


def demo_materials():
    """Plane (0) and five sphere materials, from chalky to glossy."""
    return [
        Material(ambient=(0.20, 0.20, 0.20), diffuse=(0.55, 0.55, 0.52),
                 specular=(0.05, 0.05, 0.05), shininess=8.0),
        Material(ambient=(0.25, 0.05, 0.05), diffuse=(0.75, 0.12, 0.10),
                 specular=(0.50, 0.50, 0.50), shininess=64.0),
        Material(ambient=(0.05, 0.20, 0.05), diffuse=(0.15, 0.65, 0.20),
                 specular=(0.30, 0.30, 0.30), shininess=16.0),
        Material(ambient=(0.05, 0.07, 0.25), diffuse=(0.12, 0.25, 0.80),
                 specular=(0.80, 0.80, 0.80), shininess=128.0),
        Material(ambient=(0.20, 0.18, 0.05), diffuse=(0.80, 0.70, 0.20),
                 specular=(0.60, 0.55, 0.40), shininess=32.0),
        Material(ambient=(0.18, 0.18, 0.18), diffuse=(0.70, 0.70, 0.70),
                 specular=(0.90, 0.90, 0.90), shininess=256.0),
    ]


def hit_sphere(o, d, c, r, t_hit, normal):
    """Ray-cast the sphere (c, r) from o along the unit rays d (H, W, 3): where it is nearer
    than t_hit, update t_hit and normal in place; returns that mask."""
    oc = o - c
    b = d @ oc
    disc = b * b - (oc @ oc - r * r)
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(disc)
    hit = (disc > 0) & (t > 1e-6) & (t < t_hit)
    t_hit[hit] = t[hit]
    p = o + t[hit][:, None] * d[hit]
    normal[hit] = (p - c) / r
    return hit


def _sphere_pixels(camera, c, r):
    """(row slice, column slice) of the pixels whose centre rays can meet the sphere (c, r):
    the box of its bounding cube's corners as the camera projects them, a pixel wider each
    side; the whole frame where a corner is not in front of the camera."""
    corners = np.asarray(c, np.float64) + r * np.array(
        [(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
    v = corners - camera.position
    z = v @ camera.forward
    w, h = camera.width, camera.height
    if not (z > 0).all():
        return slice(0, h), slice(0, w)
    t = np.tan(np.radians(camera.fov_y) / 2.0)
    xn = (v @ camera.right) / (z * t * (w / h))     # pixel i's centre: (i + 0.5) / w * 2 - 1
    yn = (v @ camera.true_up) / (z * t)             # row j's: 1 - (j + 0.5) / h * 2
    i = (xn + 1.0) * 0.5 * w - 0.5
    j = (1.0 - yn) * 0.5 * h - 0.5
    i0, i1 = max(int(np.floor(i.min())) - 1, 0), min(int(np.ceil(i.max())) + 2, w)
    j0, j1 = max(int(np.floor(j.min())) - 1, 0), min(int(np.ceil(j.max())) + 2, h)
    return slice(j0, max(j1, j0)), slice(i0, max(i1, i0))


def demo_camera(spheres=9, seed=0, width=640, height=400, fov_y=50.0):
    """The demo's camera: above and in front of the sphere grid, looking at its middle."""
    centres, _ = _sphere_grid(spheres, seed)
    depth = centres[:, 2].min() if spheres else -4.0
    return Camera(position=(0.0, 3.2, 4.5), look_at=(0.0, 0.3, 0.5 * depth - 0.5),
                  fov_y=fov_y, width=width, height=height)


def demo_gbuffer(width=640, height=400, spheres=9, seed=0, camera=None):
    """Ray-cast spheres on the plane y = 0 into a GBuffer (material ids index demo_materials;
    -1 = sky)."""
    centres, radii = _sphere_grid(spheres, seed)
    if camera is None:
        camera = demo_camera(spheres, seed, width, height)
    o = camera.position
    d = camera.ray_directions()
    # plane y = 0, seen from above (whole-image selects: boolean-mask assignments into the
    # (H, W, 3) normals took 4x as long)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -o[1] / d[..., 1]
    hit = (t > 1e-6) & np.isfinite(t)
    t_hit = np.where(hit, t, np.inf)
    normal = np.zeros(d.shape)
    normal[..., 1] = hit
    mat = hit.astype(np.int32) - 1
    for i, (c, r) in enumerate(zip(centres, radii)):
        # only the pixels whose rays can reach it (the whole frame per sphere was most of a
        # first render's ray cast): the same hits, in views of the arrays
        rows, cols = _sphere_pixels(camera, c, r)
        hit = hit_sphere(o, d[rows, cols], c, r, t_hit[rows, cols], normal[rows, cols])
        mat[rows, cols][hit] = 1 + i % 5
    position = np.multiply(np.where(np.isfinite(t_hit), t_hit, 0.0)[..., None], d)
    position += o   # o + t d, in place
    return GBuffer(position=position, normal=normal, camera_position=o, material_id=mat), camera


def _light_colours(rng, count, total_intensity):
    """(count, 3) intensities: random hues of equal brightness, summing to total_intensity
    per channel on average."""
    hue = rng.uniform(0.0, 1.0, count)
    colour = 0.5 + 0.5 * np.cos(2 * np.pi * (hue[:, None] + np.array([0.0, 1 / 3, 2 / 3])))
    colour = colour / colour.sum(axis=1, keepdims=True) * 3.0
    return colour * (total_intensity / max(count, 1))


def demo_lights(count=8, seed=0, spread=6.0, total_intensity=2.2):
    """`count` coloured point lights above the scene, and one dim directional light."""
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(-spread, spread, count), rng.uniform(1.2, 4.0, count),
                           rng.uniform(-2 * spread, 2.0, count)])
    intensity = _light_colours(rng, count, total_intensity)
    sun = DirectionalLights(direction=[(-0.3, -1.0, -0.4)], intensity=[(0.25, 0.25, 0.28)])
    return [PointLights(position=pos, intensity=intensity), sun]


def _icosphere(subdivisions):
    """(F, 3, 3) corners of a unit icosphere (NumPy only): the icosahedron, each face split in
    four `subdivisions` times, new corners pushed out to the sphere."""
    t = (1.0 + 5.0 ** 0.5) / 2.0
    v = np.array([(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
                  (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)],
                 np.float64)
    f = np.array([(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9),
                  (5, 11, 4), (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2),
                  (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10),
                  (8, 6, 7), (9, 8, 1)])
    tri = v[f]
    tri /= np.linalg.norm(tri, axis=-1, keepdims=True)
    for _ in range(subdivisions):
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        ab, bc, ca = ((a + b) / 2, (b + c) / 2, (c + a) / 2)
        tri = np.concatenate([np.stack(x, axis=1) for x in
                              ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
        tri /= np.linalg.norm(tri, axis=-1, keepdims=True)
    return tri


def demo_mesh(spheres=9, seed=0, subdivisions=3, margin=2.0):
    """The demo's occluders as a MeshScene, for its shadow maps (the G-buffer stays ray-cast):
    each sphere an icosphere through its surface (corners on the sphere, faces inside it, so
    the ray-cast surface is never behind its own mesh from a light), the plane a square
    `margin` beyond the spheres (a point outside every map is lit). Material ids as the
    G-buffer's (0 plane, 1 + i % 5 sphere i)."""
    from .meshes import MeshScene

    centres, radii = _sphere_grid(spheres, seed)
    unit = _icosphere(subdivisions)
    tris = [unit * r + c for c, r in zip(centres, radii)]
    ids = [np.full(len(unit), 1 + i % 5, np.int32) for i in range(len(centres))]
    lo = (centres - radii[:, None]).min(axis=0) - margin
    hi = (centres + radii[:, None]).max(axis=0) + margin
    plane = np.array([[(lo[0], 0, hi[2]), (hi[0], 0, hi[2]), (hi[0], 0, lo[2])],
                      [(lo[0], 0, hi[2]), (hi[0], 0, lo[2]), (lo[0], 0, lo[2])]])
    tris.append(plane)
    ids.append(np.zeros(2, np.int32))
    tri = np.concatenate(tris)
    nrm = np.concatenate([unit for _ in centres] + [np.tile((0.0, 1.0, 0.0), (2, 3, 1))])
    return MeshScene(tri, nrm, np.concatenate(ids), demo_materials())


def demo_scene(width=640, height=400, lights=8, spheres=9, seed=0):
    """(gbuffer, materials, lights, camera) of the built-in demo."""
    gbuf, camera = demo_gbuffer(width, height, spheres, seed)
    return gbuf, demo_materials(), demo_lights(lights, seed), camera


def frame_camera(lo, hi, width, height, fov_y=45.0, direction=(0.45, 0.55, 1.0)):
    """A Camera that sees the box [lo, hi] whole, from `direction` (toward the camera)."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    centre = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6)
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    # the bounding sphere fits the smaller of the two fields of view, with a 10% margin
    half = np.radians(fov_y) / 2.0
    half = min(half, np.arctan(np.tan(half) * width / height))
    dist = 1.1 * radius / np.sin(half)
    return Camera(position=centre + dist * d, look_at=centre, fov_y=fov_y, width=width,
                  height=height)


def scatter_lights(count, lo, hi, seed=0, total_intensity=2.2):
    """`count` coloured point lights in a box 1.5x the size of [lo, hi], over its upper half
    (the demo's colour scheme and total intensity), for scenes of any scale."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    size = hi - lo
    # flat scenes (a floor) still get lights above them: no axis under half the largest
    centre, half = 0.5 * (lo + hi), 0.75 * np.maximum(size, 0.5 * max(size.max(), 1e-6))
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1.0, 1.0, (count, 3))
    u[:, 1] = rng.uniform(0.2, 1.0, count)  # above the middle (y up)
    pos = centre + u * half
    return PointLights(position=pos, intensity=_light_colours(rng, count, total_intensity))
