"""Raster pass: a MeshScene rasterised into a device-resident planar G-buffer (kernels/raster.cl).

    dev = rasterize(shader, scene, camera)      # RasterGBuffer: a DeviceGBuffer, shade() it
    gbuf = dev.to_host()                        # host GBuffer, + .depth, .triangle_id
    dev.depth, dev.triangle_id                  # (H, W) host arrays, read back on first use
    out = rasterize_arrays(shader, scene, camera)   # dict of the raw (H, W[, 3]) host arrays

A visibility buffer: per triangle, 2D homogeneous edge functions (no clipping; corners behind
the eye are exact) with the top-left fill rule, and an atom_min of a 64-bit key (view depth as
float bits, high word; triangle id, low word) per covered pixel centre; then per pixel, the
winning triangle's barycentrics (ray/triangle, camera-relative float32) give the position,
interpolated normal and material id. Triangles with more than SMALL_AREA pixels in their box are
rasterised by many work-items, TILE x TILE pixels each. See kernels/raster.cl for the numerics.

Atomics: devices without 64-bit atomics take a two-pass 32-bit path (same result). Since some
drivers miscompile atomics (Mesa rusticl's llvmpipe dropped the 32-bit path's atomic_min; the
kernel works around it), the first rasterisation on a context runs the path it takes once on a
tiny known scene (atomics_work, memoised per context and path): "auto" falls back from int64 to
int32 where int64 fails, and where nothing works a RuntimeError names the device.

`rasterize` leaves everything on the device: raster_resolve_planar writes the float32 planes of
kernels/phong.cl directly (camera-relative positions, origin = the camera position; normals
scaled per pixel by a power of two; material ids, -1 on background and padding), and the key
buffer stays behind for the depth and triangle ids. Nothing comes back to the host but four
counters (largest material id, background present, non-finite values) and, for the big-triangle
launch, two more. The float64 planes are widened from the float32 ones on first use.

Per call, every buffer comes from the context's pool (pyphongcl._cl.buffers): a call after the
first allocates nothing once the previous result is dropped. Per MeshScene (and context), the
scene's float64 corners, its float32 normals and material ids are uploaded once and kept while
the scene lives (its arrays are assumed not to change in place; assigning new arrays to the
scene is noticed). With float64 on the device the camera-relative float32 corners are then made
there each call (raster_corners: the same float64 difference, scale and rounding as the host's).

Textures (a MeshScene with scene.has_textures): raster_resolve_textured replaces
raster_resolve_planar and also writes the per-pixel diffuse planes ("pixel_material", the
upload pass's layout with the diffuse channel alone, so the G-buffer has pixel_channels
("diffuse",)): per pixel the material's diffuse colour (from scene.materials at the call) times
its base-colour texture, bilinear with repeat wrap (kernels/texture.h) at the interpolated
texture coordinates, or that colour alone for untextured materials and triangles without
coordinates. The coordinates, the texels (linear RGB float32, all textures in one buffer) and
their TEXTURE_I table are uploaded once per scene; the TEXTURE_F table of diffuse colours per
call. Scenes without textures run exactly the untextured kernel and planes.
rasterize_arrays does not sample textures (its dict has no diffuse; to_host() has).

Conventions: exactly those of pyphongcl.scene.Camera.ray_directions (pixel centres at +0.5,
row 0 at the top). Depth is the distance along camera.forward (view depth, not ray length).
No back-face culling: both sides of every triangle are drawn, and the normal is the
interpolated corner normal as given (it may face away from the viewer; un-normalised).
"""

from __future__ import annotations

import numbers
import threading
import time
import weakref

import numpy as np
import pyopencl as cl

from .. import _cl, spec
from .._validate import plain
from ..gbuffer import GBuffer
from ..layout import (BIG_TRIANGLE_F, BIG_TRIANGLE_I, PIXEL_BITS, PLANE_PAD, RASTER_CAMERA,
                      RASTER_COUNTERS, TEXEL_CHANNELS, TEXTURE_F, TEXTURE_I, UPLOAD_COUNTERS,
                      pixel_plane_offsets)
from ..materials import Material
from ..meshes import MeshScene
from ..scene import Camera
from .upload import MAX_PIXELS as MAX_DEVICE_PIXELS
from .upload import DeviceGBuffer, DevicePlanes

__all__ = ["ATOMICS", "MAX_PIXELS", "MAX_SIDE", "MAX_TRIANGLES", "NEAR_RELATIVE", "SMALL_AREA",
           "TILE", "RasterGBuffer", "atomics_work", "camera_constants", "default_near",
           "has_int64_atomics", "rasterize", "rasterize_arrays"]

#: triangles whose pixel box holds more pixels than this go to the tiled big-triangle kernel
SMALL_AREA = spec.RASTER_SMALL_AREA
#: big-triangle tile edge, in pixels
TILE = spec.RASTER_TILE
#: most work-items per big triangle (each takes every slots-th tile), by device type
MAX_SLOTS_CPU = 256
MAX_SLOTS_GPU = 4096
#: default near plane, relative to the farthest corner of the scene's bounding box
NEAR_RELATIVE = 1e-6
MAX_TRIANGLES = 2 ** 26   # 16 * index fits in int32 (big-triangle records)
MAX_PIXELS = 2 ** 28      # 3 * index fits in int32 (rasterize_arrays; rasterize: upload's limit)
MAX_SIDE = 2 ** 23        # pixel centres i + 0.5 exact in float32

ATOMICS = ("auto", "int64", "int32")
_INT64_EXTENSIONS = ("cl_khr_int64_base_atomics", "cl_khr_int64_extended_atomics")
_CNT = UPLOAD_COUNTERS.offset


def has_int64_atomics(device):
    """True if `device` has 64-bit atom_min (cl_khr_int64_base/extended_atomics)."""
    ext = device.extensions.split()
    return all(e in ext for e in _INT64_EXTENSIONS)


def _has_fp64(device):
    return "cl_khr_fp64" in device.extensions.split()


def camera_constants(camera, near, depth_scale=1.0):
    """The kernels' camera block (float32, see CAM_* in kernels/raster.cl), from float64.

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


def _box_far(lo, hi, camera):
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    return float(np.max(np.linalg.norm(corners - camera.position, axis=1)))


def default_near(scene, camera):
    """NEAR_RELATIVE times the distance from the camera to the farthest scene-box corner."""
    lo, hi = scene.bounds()
    return NEAR_RELATIVE * _box_far(lo, hi, camera)


def _check_args(shader, scene, camera, near, atomics, queue, wait_for):
    # duck-typed (importing the facade here would close an import circle)
    if not isinstance(getattr(shader, "context", None), cl.Context):
        raise TypeError(f"shader: expected a pyphongcl Shader, got {type(shader).__name__}")
    if not isinstance(scene, MeshScene):
        raise TypeError(f"scene: expected a pyphongcl MeshScene, got {type(scene).__name__}")
    if not isinstance(camera, Camera):
        raise TypeError(f"camera: expected a pyphongcl Camera, got {type(camera).__name__}")
    if scene.triangle_count == 0:
        raise ValueError("scene: has no triangles")
    if scene.triangle_count > MAX_TRIANGLES:
        raise ValueError(f"scene: {scene.triangle_count} triangles; at most {MAX_TRIANGLES}")
    if camera.width > MAX_SIDE or camera.height > MAX_SIDE or \
            camera.width * camera.height > MAX_PIXELS:
        raise ValueError(f"camera: {camera.width}x{camera.height} is too large (at most "
                         f"{MAX_PIXELS} pixels, {MAX_SIDE} per side)")
    if near is not None:
        if isinstance(near, bool) or not isinstance(near, numbers.Real):
            raise TypeError(f"near: expected a number or None, got {type(near).__name__}")
        if not (np.isfinite(near) and near > 0):
            raise ValueError(f"near: expected a finite distance > 0, got {plain(near)}")
    if atomics not in ATOMICS:
        raise ValueError(f"atomics: expected one of {ATOMICS}, got {atomics!r}")
    if queue is not None:
        if not isinstance(queue, cl.CommandQueue):
            raise TypeError(f"queue: expected a pyopencl CommandQueue or None, got "
                            f"{type(queue).__name__}")
        if queue.context != shader.context:
            raise ValueError("queue: belongs to another OpenCL context than the shader's")
    waits = [] if wait_for is None else list(wait_for)
    for i, e in enumerate(waits):
        if not isinstance(e, cl.Event):
            raise TypeError(f"wait_for[{i}]: expected a pyopencl Event, got {type(e).__name__}")
    return waits


# -- the scene, uploaded once per (context, MeshScene) ------------------------------------------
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


_SCENES = {}
_SCENES_LOCK = threading.Lock()


def _scene_data(ctx, scene, fp64):
    key = (ctx.int_ptr, id(scene))
    with _SCENES_LOCK:
        entry = _SCENES.get(key)
        if entry is not None and entry[0]() is scene and entry[1].fresh(scene):
            return entry[1]
    data = _SceneData(ctx, scene, fp64)
    with _SCENES_LOCK:
        if key not in _SCENES:
            weakref.finalize(scene, _SCENES.pop, key, None)
        _SCENES[key] = (weakref.ref(scene), data)
    return data


# -- the atomic path's self-check, once per (context, path) --------------------------------------
#: (context.int_ptr, "int64" | "int32") -> (context, works): what probe_atomics found
_ATOMIC_CHECKS = {}
_ATOMIC_LOCK = threading.Lock()
PROBE_SIZE = 20   # pixels per side: 400 > SMALL_AREA, so the big triangles take raster_big


def _probe_scene():
    """The probe: looking down -z from the origin (fov 90, PROBE_SIZE^2 pixels), two triangles
    covering the whole image at view depth 2 (ids 0 and 2) with one at depth 1 between them
    (id 1), and a small one at depth 0.5 (id 3) over the pixels (i, j) with i, j >= 2 and
    i + j <= 10 (its corners at pixel coordinates (2, 2), (9.2, 2), (2, 9.2): no pixel centre
    within 0.2 px of an edge). The expected triangle per pixel, and the scene."""
    s = PROBE_SIZE

    def world(px, py, d):   # pixel coordinates (px, py) at view depth d
        return ((px / (s / 2.0) - 1.0) * d, (1.0 - py / (s / 2.0)) * d, -d)

    def cover(d):
        return [world(-s, -s, d), world(3 * s, -s, d), world(-s, 3 * s, d)]

    tri = np.array([cover(2.0), cover(1.0), cover(2.0),
                    [world(2.0, 2.0, 0.5), world(9.2, 2.0, 0.5), world(2.0, 9.2, 0.5)]])
    j, i = np.mgrid[0:s, 0:s]   # rows j (py), columns i (px)
    want = np.where((i >= 2) & (j >= 2) & (i + j <= 10), 3, 1).astype(np.int32)
    nrm = np.tile((0.0, 0.0, 1.0), (4, 3, 1))
    scene = MeshScene(tri, nrm, np.arange(4, dtype=np.int32), [Material()] * 4)
    cam = Camera((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), fov_y=90.0, width=s, height=s)
    return scene, cam, want


def probe_atomics(shader, kind):
    """Run the probe scene through the `kind` ("int64" / "int32") atomic path on `shader`'s
    device; True if every pixel holds the expected triangle and depth. Some drivers miscompile
    atomics: Mesa rusticl (llvmpipe) dropped the int32 path's atomic_min of a computed depth,
    which returned an empty G-buffer (kernels/raster.cl works around it)."""
    scene, cam, want = _probe_scene()
    f = _visibility(shader, scene, cam, None, kind, False, shader.queue, None, probe=True)
    out, _, _ = _resolve_arrays(f)
    depth = np.where(want == 3, 0.5, 1.0).astype(np.float32)
    return bool(np.array_equal(out["triangle_id"], want)
                and np.allclose(out["depth"], depth, rtol=1e-5, atol=0.0))


def atomics_work(shader, kind):
    """Whether the `kind` atomic path rasterises correctly on `shader`'s device: probe_atomics,
    memoised per (context, kind) for the life of the process."""
    ctx = shader.context
    key = (ctx.int_ptr, kind)
    with _ATOMIC_LOCK:
        entry = _ATOMIC_CHECKS.get(key)
    if entry is None:
        entry = (ctx, probe_atomics(shader, kind))
        with _ATOMIC_LOCK:
            _ATOMIC_CHECKS[key] = entry
    return entry[1]


def _atomic_path(shader, atomics):
    """The key width, True for 64-bit, for `atomics` on this device, after the self-check
    (one tiny rasterisation per context and path, the first time): "auto" takes int64 where
    the device has the extensions and the check passes, else int32; a path the caller names
    must pass; if none works a RuntimeError names the device."""
    dev = shader.device
    name = f"{dev.name.strip()!r} ({dev.platform.name.strip()} {dev.platform.version.strip()})"
    key64 = has_int64_atomics(dev)
    if atomics == "int64" and not key64:
        raise ValueError(f"atomics='int64': device {dev.name.strip()!r} lacks "
                         f"{' or '.join(e for e in _INT64_EXTENSIONS if e not in dev.extensions)}"
                         "; use atomics='int32' (two-pass fallback) or 'auto'")
    if atomics in ("auto", "int64") and key64:
        if atomics_work(shader, "int64"):
            return True
        if atomics == "int64":
            raise RuntimeError(f"atomics='int64': the 64-bit atomic rasteriser fails its "
                               f"self-check on device {name}; use atomics='int32' or 'auto'")
    if atomics_work(shader, "int32"):
        return False
    tried = "the 64-bit and the 32-bit atomic paths fail" if key64 and atomics == "auto" \
        else "the 32-bit atomic path fails"
    raise RuntimeError(f"rasterize: {tried} the rasteriser's self-check (a tiny known "
                       f"scene came out with wrong or missing pixels) on device {name}: its "
                       "OpenCL driver miscompiles the atomics; use another device "
                       "(PYPHONGCL_DEVICE)")


# -- visibility ---------------------------------------------------------------------------------
class _Frame:
    """One call's visibility result on the device: the keys and what resolving them needs."""


def _visibility(shader, scene, camera, near, atomics, coverage, queue, wait_for, probe=False):
    """Upload (what is not cached), clear, setup and big-triangle kernels: a _Frame whose
    `keys` hold the winning (depth, triangle) per pixel once `events` complete. probe: the
    self-check's own call (atomics "int64" or "int32", used as given)."""
    waits = _check_args(shader, scene, camera, near, atomics, queue, wait_for)
    q = queue or shader.queue
    ctx, dev = shader.context, shader.device
    pool = _cl.buffers(ctx)
    key64 = atomics == "int64" if probe else _atomic_path(shader, atomics)
    fp64 = _has_fp64(dev)
    width, height = camera.width, camera.height
    npix, ntri = width * height, scene.triangle_count
    t_host = time.perf_counter()

    sd = _scene_data(ctx, scene, fp64)
    if near is None:
        near = NEAR_RELATIVE * _box_far(sd.lo, sd.hi, camera)
    # camera-relative float64 corners, scaled by a power of two (exact) so that the largest is
    # in [0.5, 1): the setup's products (|v|^3 in the plane offset, |h|^2 in the edge
    # coefficients) then neither overflow nor underflow float32 whatever the scene's units.
    # Visibility is invariant under the scaling; depths are scaled back in the resolve.
    extent = sd.extent(camera.position)
    if not extent > 1e-30:
        raise ValueError(f"scene: all vertices lie within {extent:.3g} of the camera (at least "
                         "one must be farther than 1e-30)")
    if extent + float(np.max(np.abs(camera.position))) > 1e37:
        raise ValueError("scene: coordinates exceed the float32 range of the outputs")
    scale_exp = int(np.frexp(extent)[1])
    near_scaled = float(np.ldexp(near, -scale_exp))
    if not near_scaled > 2.0 ** -100:
        least = np.ldexp(1.0, scale_exp - 100)
        raise ValueError(f"near: {near!r} is too small for float32 at this scene's extent "
                         f"({extent:.3g} from the camera): at least {least:.3g}")
    cam = camera_constants(camera, near_scaled, 2.0 ** scale_exp)
    passes = ([spec.raster(True, coverage, fp64)] if key64 else
              [spec.raster(False, coverage, fp64, pass_=p) for p in (1, 2)])

    tri_buf = pool.empty(ntri * 36)
    upload_events = []
    if fp64:
        pos = camera.position
        upload_events.append(_cl.kernel(ctx, passes[0], "raster_corners")(
            q, 9 * ntri, wait_for=waits, world=sd.world_buffer(ctx), n=9 * ntri, cx=pos[0],
            cy=pos[1], cz=pos[2], inv_scale=2.0 ** -scale_exp, tri=tri_buf))
    else:
        upload_events.append(cl.enqueue_copy(q, tri_buf, sd.host_corners(camera.position,
                                                                          scale_exp),
                                             is_blocking=False, wait_for=waits))
    cam_buf, e_cam = pool.upload(q, cam, wait_for=waits)
    upload_events.append(e_cam)
    host_ms = (time.perf_counter() - t_host) * 1e3

    key_dtype = np.uint64 if key64 else np.uint32
    key_words = npix if key64 else 2 * npix
    key_bytes = key_words * np.dtype(key_dtype).itemsize
    keys = pool.empty(key_bytes)
    cov = pool.empty((npix if coverage else 1) * 4)
    rec_f = pool.empty(ntri * BIG_TRIANGLE_F.size * 4)
    rec_i = pool.empty(ntri * BIG_TRIANGLE_I.size * 4)
    counters = pool.empty(RASTER_COUNTERS.size * 4)
    counts = np.zeros(RASTER_COUNTERS.size, np.int32)

    fills = [cl.enqueue_fill_buffer(q, keys, key_dtype(np.iinfo(key_dtype).max), 0, key_bytes,
                                    wait_for=waits)]
    if coverage:
        fills.append(cl.enqueue_fill_buffer(q, cov, np.uint32(0), 0, npix * 4, wait_for=waits))

    max_slots = MAX_SLOTS_GPU if dev.type & cl.device_type.GPU else MAX_SLOTS_CPU
    setup_events, big_events = [], []
    prev = upload_events + fills
    big_total = 0
    for opts in passes:
        k_setup = _cl.kernel(ctx, opts, "raster_setup")
        k_big = _cl.kernel(ctx, opts, "raster_big")
        e_zero = cl.enqueue_fill_buffer(q, counters, np.int32(0), 0, RASTER_COUNTERS.size * 4,
                                        wait_for=prev)
        e_setup = k_setup(q, ntri, wait_for=[e_zero] + prev, tri=tri_buf, ntri=ntri,
                          cam=cam_buf, width=width, height=height, keys=keys, coverage=cov,
                          rec_f=rec_f, rec_i=rec_i, counters=counters)
        setup_events.append(e_setup)
        # the one sync inside: the big-triangle launch is sized by the setup's count
        cl.enqueue_copy(q, counts, counters, is_blocking=True, wait_for=[e_setup])
        nbig = int(counts[RASTER_COUNTERS.offset["big"]])
        max_tiles = int(counts[RASTER_COUNTERS.offset["max_tiles"]])
        big_total = nbig
        prev = [e_setup]
        if nbig:
            slots = min(max_slots, 1 << max(0, (max_tiles - 1).bit_length()),
                        max(1, 2 ** 30 // nbig))   # global size < 2^31
            e_big = k_big(q, nbig * slots, wait_for=prev, rec_f=rec_f, rec_i=rec_i,
                          counters=counters, slots=slots, cam=cam_buf, width=width,
                          height=height, keys=keys, coverage=cov)
            big_events.append(e_big)
            prev = [e_big]

    f = _Frame()
    f.context, f.queue, f.key64, f.options = ctx, q, key64, passes[-1]
    f.width, f.height, f.npix, f.camera = width, height, npix, camera
    f.scene_data, f.tri, f.cam, f.keys, f.coverage = sd, tri_buf, cam_buf, keys, cov
    f.events, f.near, f.big_triangles = prev, float(near), big_total
    f.scale = 2.0 ** scale_exp
    # pooled temporaries held until the caller's final sync (their blocks may not be handed
    # out again while a kernel that uses them can still run)
    f.temps = [rec_f, rec_i, counters]
    f.phases = dict(host_ms=host_ms, upload=upload_events, clear=fills, setup=setup_events,
                    big=big_events)
    return f


def _span(events):
    events = [e for e in events if e is not None]
    if not events:
        return 0.0
    return (max(e.profile.end for e in events) - min(e.profile.start for e in events)) * 1e-6


def _profiled(q):
    return bool(q.properties & cl.command_queue_properties.PROFILING_ENABLE)


def _timings(f, resolve_events, read_events=()):
    p = f.phases
    setup = sum(_span([e]) for e in p["setup"])
    big = sum(_span([e]) for e in p["big"])
    return {"host_prep": p["host_ms"], "upload": _span(p["upload"]), "clear": _span(p["clear"]),
            "setup_small": setup, "big": big, "resolve": _span(resolve_events),
            "readback": _span(list(read_events)), "visibility": setup + big}


def _resolve_arrays(f, coverage=False):
    """Interleaved resolve of a _Frame into host arrays (rasterize_arrays' dict, no extras)."""
    ctx, q, npix, pool = f.context, f.queue, f.npix, _cl.buffers(f.context)
    out_pos, out_nrm = pool.empty(npix * 12), pool.empty(npix * 12)
    out_depth, out_tri, out_mat = pool.empty(npix * 4), pool.empty(npix * 4), pool.empty(npix * 4)
    e_res = _cl.kernel(ctx, f.options, "raster_resolve")(
        q, npix, wait_for=f.events, keys=f.keys, tri=f.tri, nrm=f.scene_data.nrm,
        material=f.scene_data.mat, cam=f.cam, width=f.width, npix=npix, position=out_pos,
        normal=out_nrm, depth=out_depth, tri_id=out_tri, material_id=out_mat)
    h, w = f.height, f.width
    result = {
        "position": np.empty((h, w, 3), np.float32),
        "normal": np.empty((h, w, 3), np.float32),
        "depth": np.empty((h, w), np.float32),
        "triangle_id": np.empty((h, w), np.int32),
        "material_id": np.empty((h, w), np.int32),
    }
    bufs = {"position": out_pos, "normal": out_nrm, "depth": out_depth, "triangle_id": out_tri,
            "material_id": out_mat}
    if coverage:
        result["coverage"] = np.empty((h, w), np.uint32)
        bufs["coverage"] = f.coverage
    read_events = [cl.enqueue_copy(q, result[name], buf, is_blocking=False, wait_for=[e_res])
                   for name, buf in bufs.items()]
    cl.wait_for_events(read_events)
    f.temps = None
    # positions come back camera-relative (float32); world = camera + relative, in float64
    world = result["position"].astype(np.float64)
    world += f.camera.position
    world[result["triangle_id"] < 0] = 0.0
    result["position"] = world
    return result, [e_res], read_events


def rasterize_arrays(shader, scene, camera, *, near=None, atomics="auto", coverage=False,
                     queue=None, wait_for=None):
    """Rasterise `scene` (MeshScene) as seen by `camera` (Camera) on `shader`'s device.

    Returns a dict of host arrays, row 0 at the top:
      position     (H, W, 3) float64, world coordinates (0 on background): the camera
                   position plus the float32 camera-relative position
      normal       (H, W, 3) float32, interpolated corner normal, un-normalised (0 on background)
      depth        (H, W) float32, view depth along camera.forward (+inf on background)
      triangle_id  (H, W) int32 index into scene.triangles (-1 on background)
      material_id  (H, W) int32 from scene.material_ids (-1 on background)
      coverage     (H, W) uint32, only with coverage=True: fragments per pixel (overdraw)
      big_triangles  how many triangles went to the tiled kernel
      atomics      the atomic path used, "int64" or "int32"
      timings      {phase: ms} from OpenCL profiling, only if the queue has profiling enabled
    near: view depth below which surfaces are clipped (> 0); None: NEAR_RELATIVE times the
    distance to the farthest corner of the scene's bounding box.
    atomics: "int64" (needs cl_khr_int64_base/extended_atomics), "int32" (two-pass fallback,
    same result), "auto" (int64 where available). The first call on a context checks the path
    it takes by rasterising a tiny known scene (atomics_work, memoised per context): "auto"
    falls back to int32 where int64 fails it; a RuntimeError naming the device is raised where
    the path asked for (or, with "auto", both) fails, never an empty image.
    Blocking. Every enqueue runs on `queue` (default shader.queue) after `wait_for`.
    """
    f = _visibility(shader, scene, camera, near, atomics, coverage, queue, wait_for)
    result, res_events, read_events = _resolve_arrays(f, coverage)
    result["big_triangles"] = f.big_triangles
    result["near"] = f.near
    result["atomics"] = "int64" if f.key64 else "int32"
    if _profiled(f.queue):
        result["timings"] = _timings(f, res_events, read_events)
    return result


# -- the device-resident G-buffer -----------------------------------------------------------------
class RasterGBuffer(DeviceGBuffer):
    """A rasterised G-buffer on the device: a DeviceGBuffer (shade it directly) whose float32
    planes the raster pass wrote, camera-relative with origin = camera_position = the camera's
    position; material ids index the scene's materials (-1 background).

    Also: camera, near, big_triangles, atomics (the path used: "int64" or "int32"), timings
    ({phase: ms} when the queue profiles, else None);
    `depth` and `triangle_id` ((H, W) float32 view depth, +inf on background; int32 triangle
    index, -1 on background), read back from the device on first use; `to_host()`, the host
    GBuffer with `.depth` and `.triangle_id` (what rasterize returned before it stayed on the
    device). The frame's key buffer and the scene's device copy stay alive with it.
    A textured scene's G-buffer also holds per-pixel diffuse planes (pixel_channels
    ("diffuse",)): each material's diffuse colour times its texture's sample, at the time of
    the call; the shading then takes kd from them, and ka, ks, n from its material table."""

    def __init__(self, frame, planes32, make_planes, pixel_channels=()):
        super().__init__(frame.context, frame.height, frame.width, frame.camera.position,
                         frame.camera.position, pixel_channels, False, False, True,
                         make_planes, planes={np.dtype(np.float32): planes32})
        self._frame = frame
        self.camera = frame.camera
        self.near = frame.near
        self.big_triangles = frame.big_triangles
        self.atomics = "int64" if frame.key64 else "int32"
        self.timings = None
        self._host_keys = None

    def _keys(self):
        if self._host_keys is None:
            f = self._frame
            host = np.empty(f.npix if f.key64 else 2 * f.npix,
                            np.uint64 if f.key64 else np.uint32)
            cl.enqueue_copy(f.queue, host, f.keys, wait_for=f.events, is_blocking=True)
            if f.key64:
                tri = (host & np.uint64(0xFFFFFFFF)).astype(np.uint32)
                zbits = (host >> np.uint64(32)).astype(np.uint32)
            else:
                zbits, tri = host[:f.npix], host[f.npix:]
            hit = tri != np.uint32(0xFFFFFFFF)
            depth = zbits.view(np.float32) * np.float32(f.scale)   # as the resolve: exact
            depth[~hit] = np.inf
            tid = tri.view(np.int32).copy()
            tid[~hit] = -1
            depth, tid = depth.reshape(f.height, f.width), tid.reshape(f.height, f.width)
            depth.setflags(write=False)
            tid.setflags(write=False)
            self._host_keys = (depth, tid)
        return self._host_keys

    @property
    def depth(self):
        """(H, W) float32 view depth along camera.forward, +inf on background (read-only)."""
        return self._keys()[0]

    @property
    def triangle_id(self):
        """(H, W) int32 index into scene.triangles, -1 on background (read-only)."""
        return self._keys()[1]

    def to_host(self):
        """The host GBuffer of this frame (position float64 world: the camera + the float32
        camera-relative position; interpolated normal, un-normalised; material_id, -1
        background; camera_position; for a textured scene the per-pixel diffuse, float32, 0 on
        background), with `.depth` and `.triangle_id` attached: the arrays of
        rasterize_arrays for the same scene and camera. Blocking."""
        out, _, _ = _resolve_arrays(self._frame)
        diffuse = None
        if "diffuse" in self.pixel_channels:   # the planes the textured resolve wrote
            planes = self.planes(np.float32)
            host = np.empty((3, self.plane), np.float32)
            at = pixel_plane_offsets(PIXEL_BITS["diffuse"])["diffuse"] * self.plane * 4
            cl.enqueue_copy(self._frame.queue, host, planes["pixel_material"],
                            src_offset=at, wait_for=self._frame.events, is_blocking=True)
            diffuse = np.ascontiguousarray(host[:, :self.npix].T).reshape(
                self.height, self.width, 3)
        gbuf = GBuffer(position=out["position"], normal=out["normal"],
                       camera_position=self.camera.position, material_id=out["material_id"],
                       diffuse=diffuse)
        gbuf.depth = out["depth"]
        gbuf.triangle_id = out["triangle_id"]
        return gbuf

    def __repr__(self):
        return (f"RasterGBuffer({self.height}x{self.width}, background={self.has_background}, "
                f"max_id={self.max_id})")


def _check_textured(scene):
    """The textured resolve indexes its per-material tables by material id: the scene's
    materials and textures (either may have been replaced since it was made) must cover them."""
    n = len(scene.materials)
    if len(scene.textures) != n:
        raise ValueError(f"scene.textures: {len(scene.textures)} entries for {n} materials "
                         "(one Texture or None per material)")
    if scene.triangle_count and int(scene.material_ids.max()) >= n:
        raise ValueError(f"scene.materials: material ids go up to "
                         f"{int(scene.material_ids.max())} but there are {n} materials")


def rasterize(shader, scene, camera, *, near=None, atomics="auto", queue=None, wait_for=None):
    """Rasterise `scene` into a RasterGBuffer: a device-resident DeviceGBuffer (shade it with
    shader.shade; its float32 planes are written by the raster pass, float64 ones widened from
    them on first use), camera-relative with origin = camera.position; `.depth`,
    `.triangle_id` and `.to_host()` bring the host arrays back on demand. A textured scene's
    also holds the per-pixel diffuse planes (textures sampled; see the module docstring). See
    rasterize_arrays for the arguments. Blocking: returns when the planes are written and
    checked."""
    if isinstance(camera, Camera) and camera.width * camera.height > MAX_DEVICE_PIXELS:
        raise ValueError(f"camera: {camera.width}x{camera.height} is too large for a device "
                         f"G-buffer (at most {MAX_DEVICE_PIXELS} pixels); rasterize_arrays "
                         f"goes to {MAX_PIXELS}")
    if isinstance(scene, MeshScene) and scene.has_textures:
        _check_textured(scene)
    f = _visibility(shader, scene, camera, near, atomics, False, queue, wait_for)
    ctx, q, npix, pool = f.context, f.queue, f.npix, _cl.buffers(f.context)
    sd = f.scene_data
    plane = _cl.round_up(npix, PLANE_PAD)
    position = pool.empty((3 * plane + PLANE_PAD) * 4)
    normal = pool.empty(3 * plane * 4)
    ids = pool.empty((plane + PLANE_PAD) * 4)
    counters = pool.empty(UPLOAD_COUNTERS.size * 4)
    e_zero = cl.enqueue_fill_buffer(q, counters, np.int32(0), 0, UPLOAD_COUNTERS.size * 4,
                                    wait_for=f.events)
    args = dict(keys=f.keys, tri=f.tri, nrm=sd.nrm, material=sd.mat, cam=f.cam,
                width=f.width, npix=npix, plane=plane, position=position, normal=normal,
                ids=ids, counters=counters)
    waits, pixel_channels, extra, kd_positive, kd_max = f.events + [e_zero], (), {}, None, None
    if sd.textured:
        # the diffuse colours per call (scene.materials may have been replaced), the texels
        # once per scene (_SceneData)
        kd = np.array([m.diffuse for m in scene.materials], np.float64)
        tex_f, e_tex = pool.upload(q, TEXTURE_F.pack(len(kd), kd=kd).astype(np.float32))
        waits.append(e_tex)
        pixel_material = pool.empty(3 * plane * 4)
        args.update(uv=sd.uv, tex_f=tex_f, tex_i=sd.tex_i, n_materials=len(kd),
                    texels=sd.texels, diffuse=pixel_material)
        pixel_channels, extra = ("diffuse",), {"pixel_material": pixel_material}
        kd_positive = bool(np.any(kd > 0))
        # an upper bound of the diffuse plane (pyphongcl/precision.py): kd times its texels'
        # largest value (bilinear weights are convex), 1 where untextured
        tex_top = [1.0 if t is None else float(np.max(t.image)) for t in scene.textures]
        kd_max = float(np.max(kd * np.array(tex_top)[:, None], initial=0.0)) * (1 + 2.0 ** -20)
    e_res = _cl.kernel(ctx, f.options, "raster_resolve_textured" if sd.textured
                       else "raster_resolve_planar")(q, plane + PLANE_PAD, wait_for=waits,
                                                     **args)
    c = np.empty(UPLOAD_COUNTERS.size, np.int32)
    e_read = cl.enqueue_copy(q, c, counters, wait_for=[e_res], is_blocking=True)
    f.events, f.temps = [e_res], None
    if c[_CNT["nonfinite"]]:
        raise ValueError(f"position: {int(c[_CNT['nonfinite']])} non-finite pixel(s) (NaN or "
                         "Inf) on non-background pixels (the scene's coordinates or normals "
                         "overflow float32 here)")
    facts = dict(max_id=int(c[_CNT["max_id"]]), has_background=bool(c[_CNT["any"]]),
                 positive={} if kd_positive is None else {"diffuse": kd_positive},
                 nonfinite_count=0, maximum={} if kd_max is None else {"diffuse": kd_max})
    planes32 = DevicePlanes(np.float32, {"position": position, "normal": normal, "ids": ids,
                                         **extra}, **facts)

    def widen(dtype, q2=None, waits=None):
        dtype = np.dtype(dtype)
        if dtype != np.float64:
            raise ValueError(f"a rasterised G-buffer has float32 and float64 planes, not "
                             f"{dtype.name}")
        if not _has_fp64(ctx.devices[0]):
            raise ValueError("float64 planes need cl_khr_fp64")
        qq = q2 or q
        k = _cl.kernel(ctx, f.options, "raster_widen")
        out, events = {"ids": ids}, []
        items = [("position", position, 3 * plane + PLANE_PAD), ("normal", normal, 3 * plane)]
        items += [(name, buf, 3 * plane) for name, buf in extra.items()]   # diffuse planes
        for name, src, n in items:
            out[name] = pool.empty(n * 8)
            events.append(k(qq, n, wait_for=list(waits or []) + [e_res], src=src, n=n,
                            dst=out[name]))
        cl.wait_for_events(events)
        return DevicePlanes(np.float64, out, **facts)

    dev = RasterGBuffer(f, planes32, widen, pixel_channels)
    if _profiled(q):
        dev.timings = _timings(f, [e_res], [e_read])
    return dev
