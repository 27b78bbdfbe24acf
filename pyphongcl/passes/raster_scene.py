"""What the raster passes need of a MeshScene and a camera, made once: the scene's device copy
(kept per context and MeshScene while the scene lives) and the camera block of
kernels/raster/visibility.cl.

    sd = scene_data(context, scene, fp64)    # _SceneData: box, normals, ids, (fp64) world corners
    event = sd.upload_corners(context, queue, fp64, origin, scale_exp, tri_buf, waits)
    cam = camera_constants(camera, near, depth_scale)

Per MeshScene (and context) the scene's float64 corners, its float32 normals and material ids
are uploaded once and kept while the scene lives (its arrays are assumed not to change in
place; assigning new arrays to the scene is noticed). Per call the float32 corners relative to
an origin (the camera for the visibility pass, the scene's centre for the shadow maps) and
scaled by a power of two are made on the device with float64 (kernels/raster/convert.cl
raster_corners: the same float64 difference, scale and rounding as the host's), else on the host.
Textured scenes also keep their texture coordinates, texels and TEXTURE_I table here.
"""

from __future__ import annotations

import threading
import weakref

import numpy as np
import pyopencl as cl

from .. import _cl, spec
from ..layout import RASTER_CAMERA, TEXEL_CHANNELS, TEXTURE_I

__all__ = ["MAX_TEXEL_REALS", "NEAR_RELATIVE", "camera_constants", "convert_options",
           "box_far", "default_near", "has_fp64", "scene_data"]

#: default near plane, relative to the farthest corner of the scene's bounding box
NEAR_RELATIVE = 1e-6
#: the float64 <-> float32 conversion kernels' source (devices with cl_khr_fp64 only)
CONVERT_SOURCE = "raster/convert.cl"


def convert_options():
    """The ProgramSpec of kernels/raster/convert.cl (built only where cl_khr_fp64 is)."""
    return spec.raster_convert()


def has_fp64(device):
    return "cl_khr_fp64" in device.extensions.split()


def camera_constants(camera, near, depth_scale=1.0):
    """The kernels' camera block (float32, see CAM_* in kernels/raster/visibility.cl), from float64.

    h = M v maps a camera-relative point to homogeneous pixel coordinates (px z, py z, z);
    d(px, py) = DX px + DY py + D0 is the pixel ray with forward component 1. near is in the
    (scaled) units of the uploaded corners; depth_scale (a power of two) converts their depths
    back to world units."""
    w, h = camera.width, camera.height
    t = np.tan(np.radians(camera.fov_y) / 2.0)
    a = w / h
    right, up, fwd = camera.right, camera.true_up, camera.forward
    m = np.array([w / (2.0 * t * a) * right + (w / 2.0) * fwd,
                  -h / (2.0 * t) * up + (h / 2.0) * fwd,
                  fwd])
    dx = (2.0 * t * a / w) * right
    dy = (-2.0 * t / h) * up
    d0 = fwd - t * a * right + t * up
    # the unused rows stay 0: the kernels work camera-relative; the host adds the camera
    block = RASTER_CAMERA.pack(1, m=m, dx=dx, dy=dy, d0=d0, unused=0.0, near=near,
                               sign=1.0 if np.linalg.det(m) > 0 else -1.0, scale=depth_scale)
    return block.reshape(-1).astype(np.float32)


def box_far(lo, hi, camera):
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    return float(np.max(np.linalg.norm(corners - camera.position, axis=1)))


def default_near(scene, camera):
    """NEAR_RELATIVE times the distance from the camera to the farthest scene-box corner."""
    lo, hi = scene.bounds()
    return NEAR_RELATIVE * box_far(lo, hi, camera)



#: most reals in a scene's packed texel buffer (int32 indices)
MAX_TEXEL_REALS = 2 ** 31 - 1


class _SceneData:
    """What a MeshScene's rasterisation needs that does not depend on the camera: its box,
    and on the device its float32 normals, material ids and (with fp64) float64 corners; for
    a textured scene also its float32 texture coordinates (each triangle's shifted by whole
    periods so that its smallest is in [0, 1): repeat wrap makes that the same, and it keeps
    float32 digits for coordinates far from 0), its textures packed into one texel buffer and
    the TEXTURE_I table that locates them."""

    def __init__(self, ctx, scene, fp64):
        self.arrays = (scene.triangles, scene.normals, scene.material_ids, scene.uvs)
        self.textures = tuple(scene.textures)
        self.ntri = scene.triangle_count
        flat = scene.triangles.reshape(-1, 3)
        self.lo, self.hi = flat.min(axis=0), flat.max(axis=0)
        nrm = scene.normals
        nmax = float(np.max(np.abs(nrm)))
        if nmax > 2.0 ** 60 or 0 < nmax < 2.0 ** -60:   # keep float32 normals finite and normal
            nrm = np.ldexp(nrm, -int(np.frexp(nmax)[1]))
        mf = cl.mem_flags

        def upload(arr):
            arr = np.ascontiguousarray(arr)
            return cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=arr)

        self.nrm = upload(nrm.astype(np.float32).reshape(self.ntri, 9))
        self.mat = upload(np.ascontiguousarray(scene.material_ids, np.int32))
        self.textured = scene.has_textures
        if self.textured:
            uv = scene.uvs
            with np.errstate(invalid="ignore"):
                uv = uv - np.floor(uv.min(axis=1, keepdims=True))   # NaN rows stay NaN
            self.uv = upload(uv.astype(np.float32).reshape(self.ntri, 6))
            sizes = [(0, 0) if t is None else (t.width, t.height) for t in self.textures]
            counts = [w * h for w, h in sizes]
            offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
            if TEXEL_CHANNELS * sum(counts) > MAX_TEXEL_REALS:
                raise ValueError(f"scene.textures: {sum(counts)} texels in all; at most "
                                 f"{MAX_TEXEL_REALS // TEXEL_CHANNELS}")
            self.tex_i = upload(TEXTURE_I.pack(
                len(sizes), offset=offsets, width=[w for w, _ in sizes],
                height=[h for _, h in sizes]).astype(np.int32))
            self.texels = upload(np.concatenate(
                [t.image.reshape(-1, TEXEL_CHANNELS) for t in self.textures if t is not None]))
        self.world = None
        if fp64:
            self.world_buffer(ctx)
        self._scratch = None

    def world_buffer(self, ctx):
        """The float64 world corners on the device (uploaded on first use)."""
        if self.world is None:
            self.world = cl.Buffer(ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                                   hostbuf=np.ascontiguousarray(self.arrays[0]))
        return self.world

    def fresh(self, scene):
        return all(a is b for a, b in zip(self.arrays, (scene.triangles, scene.normals,
                                                        scene.material_ids, scene.uvs))) \
            and len(self.textures) == len(scene.textures) \
            and all(a is b for a, b in zip(self.textures, scene.textures))

    def extent(self, camera_position):
        """max |corner - camera| over every coordinate, in float64: exactly that of the corners
        (x - c rounds monotonically in x, so the box corners hold the extremes)."""
        c = camera_position
        return float(max(np.max(np.abs(self.hi - c)), np.max(np.abs(self.lo - c))))

    def host_corners(self, camera_position, scale_exp):
        """The float32 camera-relative corners / 2^scale_exp, made on the host (no fp64)."""
        if self._scratch is None:
            self._scratch = (np.empty((self.ntri, 9)), np.empty((self.ntri, 9), np.float32))
        rel, out = self._scratch
        np.subtract(self.arrays[0].reshape(self.ntri, 3, 3), camera_position,
                    out=rel.reshape(self.ntri, 3, 3))
        rel *= 2.0 ** -scale_exp   # a power of two: rounds exactly as np.ldexp would
        out[...] = rel
        return out

    def upload_corners(self, ctx, queue, fp64, origin, scale_exp, out, waits):
        """Enqueue the float32 corners (world - origin) / 2^scale_exp into `out` (9 floats per
        triangle): raster_corners on the device where `fp64`, else made on the host and copied.
        Returns the event."""
        if fp64:
            k = _cl.kernel(ctx, convert_options(), "raster_corners")
            return k(queue, 9 * self.ntri, wait_for=waits, world=self.world_buffer(ctx),
                     n=9 * self.ntri, cx=origin[0], cy=origin[1], cz=origin[2],
                     inv_scale=2.0 ** -scale_exp, tri=out)
        return cl.enqueue_copy(queue, out, self.host_corners(origin, scale_exp),
                               is_blocking=False, wait_for=waits)


_SCENES_LOCK = threading.Lock()


def scenes(ctx):
    """{id(scene): (weak reference, _SceneData)} of context `ctx` (in its cache: released with
    the context; an entry is dropped when its scene is)."""
    return _cl.context_cache(ctx).memo("raster_scenes", dict)


def scene_data(ctx, scene, fp64):
    """The _SceneData of `scene` on context `ctx`, made on first use and while the scene's
    arrays are the same objects."""
    table, key = scenes(ctx), id(scene)
    with _SCENES_LOCK:
        entry = table.get(key)
        if entry is not None and entry[0]() is scene and entry[1].fresh(scene):
            return entry[1]
    data = _SceneData(ctx, scene, fp64)
    with _SCENES_LOCK:
        if key not in table:
            weakref.finalize(scene, table.pop, key, None)
        table[key] = (weakref.ref(scene), data)
    return data

