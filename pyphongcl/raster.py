"""Rasterise a MeshScene into a G-buffer on the Shader's OpenCL device (kernels/raster.cl).

    gbuf = rasterize(shader, scene, camera)             # host GBuffer, + .depth, .triangle_id
    out = rasterize_arrays(shader, scene, camera)       # dict of the raw (H, W[, 3]) arrays

A visibility buffer: per triangle, 2D homogeneous edge functions (no clipping; corners behind
the eye are exact) with the top-left fill rule, and an atom_min of a 64-bit key (view depth as
float bits, high word; triangle id, low word) per covered pixel centre; then per pixel, the
winning triangle's barycentrics (ray/triangle, camera-relative float32) give the position,
interpolated normal and material id. Triangles with more than SMALL_AREA pixels in their box are
rasterised by many work-items, TILE x TILE pixels each. See kernels/raster.cl for the numerics.

Conventions: exactly those of pyphongcl.scene.Camera.ray_directions (pixel centres at +0.5,
row 0 at the top). Depth is the distance along camera.forward (view depth, not ray length).
No back-face culling: both sides of every triangle are drawn, and the normal is the
interpolated corner normal as given (it may face away from the viewer; un-normalised).
"""

from __future__ import annotations

import numbers
import time

import numpy as np
import pyopencl as cl

from . import _cl
from .gbuffer import GBuffer
from .layout import RASTER_CAMERA
from .meshes import MeshScene
from .scene import Camera

#: triangles whose pixel box holds more pixels than this go to the tiled big-triangle kernel
SMALL_AREA = 256
#: big-triangle tile edge, in pixels
TILE = 8
#: most work-items per big triangle (each takes every slots-th tile), by device type
MAX_SLOTS_CPU = 256
MAX_SLOTS_GPU = 4096
#: default near plane, relative to the farthest corner of the scene's bounding box
NEAR_RELATIVE = 1e-6
MAX_TRIANGLES = 2 ** 26   # 16 * index fits in int32 (big-triangle records)
MAX_PIXELS = 2 ** 28      # 3 * index fits in int32
MAX_SIDE = 2 ** 23        # pixel centres i + 0.5 exact in float32

ATOMICS = ("auto", "int64", "int32")
_INT64_EXTENSIONS = ("cl_khr_int64_base_atomics", "cl_khr_int64_extended_atomics")


def has_int64_atomics(device):
    """True if `device` has 64-bit atom_min (cl_khr_int64_base/extended_atomics)."""
    ext = device.extensions.split()
    return all(e in ext for e in _INT64_EXTENSIONS)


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


def default_near(scene, camera):
    """NEAR_RELATIVE times the distance from the camera to the farthest scene-box corner."""
    lo, hi = scene.bounds()
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    far = float(np.max(np.linalg.norm(corners - camera.position, axis=1)))
    return NEAR_RELATIVE * far


def _check_args(shader, scene, camera, near, atomics, queue, wait_for):
    from .shader import Shader   # the facade imports this module lazily: no import cycle

    if not isinstance(shader, Shader):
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
            raise ValueError(f"near: expected a finite distance > 0, got {near!r}")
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
      timings      {phase: ms} from OpenCL profiling, only if the queue has profiling enabled
    near: view depth below which surfaces are clipped (> 0); None: NEAR_RELATIVE times the
    distance to the farthest corner of the scene's bounding box.
    atomics: "int64" (needs cl_khr_int64_base/extended_atomics), "int32" (two-pass fallback,
    same result), "auto" (int64 where available).
    Blocking. Every enqueue runs on `queue` (default shader.queue) after `wait_for`.
    """
    waits = _check_args(shader, scene, camera, near, atomics, queue, wait_for)
    q = queue or shader.queue
    ctx, dev, mf = shader.context, shader.device, cl.mem_flags
    key64 = has_int64_atomics(dev)
    if atomics == "int64" and not key64:
        raise ValueError(f"atomics='int64': device {dev.name.strip()!r} lacks "
                         f"{' or '.join(e for e in _INT64_EXTENSIONS if e not in dev.extensions)}"
                         "; use atomics='int32' (two-pass fallback) or 'auto'")
    if atomics == "int32":
        key64 = False
    if near is None:
        near = default_near(scene, camera)
    width, height = camera.width, camera.height
    npix, ntri = width * height, scene.triangle_count
    profiling = bool(q.properties & cl.command_queue_properties.PROFILING_ENABLE)
    t_host = time.perf_counter()

    # host: camera-relative float64 corners, scaled by a power of two (exact) so that the
    # largest is in [0.5, 1): the setup's products (|v|^3 in the plane offset, |h|^2 in the edge
    # coefficients) then neither overflow nor underflow float32 whatever the scene's units.
    # Visibility is invariant under the scaling; depths are scaled back in raster_resolve.
    rel = np.subtract(scene.triangles, camera.position)
    extent = float(np.max(np.abs(rel)))
    if not extent > 1e-30:
        raise ValueError(f"scene: all vertices lie within {extent:.3g} of the camera (at least "
                         "one must be farther than 1e-30)")
    if extent + float(np.max(np.abs(camera.position))) > 1e37:
        raise ValueError("scene: coordinates exceed the float32 range of the outputs")
    scale_exp = int(np.frexp(extent)[1])
    tri = np.ldexp(rel, -scale_exp).astype(np.float32).reshape(ntri, 9)
    near_scaled = float(np.ldexp(near, -scale_exp))
    if not near_scaled > 2.0 ** -100:
        least = np.ldexp(1.0, scale_exp - 100)
        raise ValueError(f"near: {near!r} is too small for float32 at this scene's extent "
                         f"({extent:.3g} from the camera): at least {least:.3g}")
    nrm = scene.normals
    nmax = float(np.max(np.abs(nrm)))
    if nmax > 2.0 ** 60 or 0 < nmax < 2.0 ** -60:   # keep float32 normals finite and normal
        nrm = np.ldexp(nrm, -int(np.frexp(nmax)[1]))
    nrm = nrm.astype(np.float32).reshape(ntri, 9)
    mat = np.ascontiguousarray(scene.material_ids, np.int32)
    cam = camera_constants(camera, near_scaled, 2.0 ** scale_exp)
    host_ms = (time.perf_counter() - t_host) * 1e3

    def upload(arr):
        buf = cl.Buffer(ctx, mf.READ_ONLY, arr.nbytes)
        return buf, cl.enqueue_copy(q, buf, arr, is_blocking=False, wait_for=waits)

    (tri_buf, e1), (nrm_buf, e2), (mat_buf, e3), (cam_buf, e4) = (
        upload(tri), upload(nrm), upload(mat), upload(cam))
    upload_events = [e1, e2, e3, e4]
    key_dtype = np.uint64 if key64 else np.uint32
    key_words = npix if key64 else 2 * npix
    keys = cl.Buffer(ctx, mf.READ_WRITE, key_words * np.dtype(key_dtype).itemsize)
    cov = cl.Buffer(ctx, mf.READ_WRITE, (npix if coverage else 1) * 4)
    rec_f = cl.Buffer(ctx, mf.READ_WRITE, ntri * 16 * 4)
    rec_i = cl.Buffer(ctx, mf.READ_WRITE, ntri * 8 * 4)
    counters = cl.Buffer(ctx, mf.READ_WRITE, 4 * 4)
    counts = np.zeros(4, np.int32)

    fills = [cl.enqueue_fill_buffer(q, keys, key_dtype(np.iinfo(key_dtype).max), 0,
                                    key_words * np.dtype(key_dtype).itemsize, wait_for=waits)]
    if coverage:
        fills.append(cl.enqueue_fill_buffer(q, cov, np.uint32(0), 0, npix * 4, wait_for=waits))

    base = (f"-DKEY64={int(key64)}", f"-DCOUNT_COVERAGE={int(bool(coverage))}",
            f"-DSMALL_AREA={SMALL_AREA}", f"-DTILE={TILE}")
    passes = [base] if key64 else [base + ("-DPASS=1",), base + ("-DPASS=2",)]
    max_slots = MAX_SLOTS_GPU if dev.type & cl.device_type.GPU else MAX_SLOTS_CPU
    setup_events, big_events, count_events = [], [], []
    prev = upload_events + fills
    big_total = 0
    for opts in passes:
        k_setup = _cl.kernel(ctx, "raster.cl", opts, "raster_setup")
        k_big = _cl.kernel(ctx, "raster.cl", opts, "raster_big")
        e_zero = cl.enqueue_fill_buffer(q, counters, np.int32(0), 0, 16, wait_for=prev)
        e_setup = k_setup(q, ntri, wait_for=[e_zero] + prev, tri=tri_buf, ntri=ntri,
                          cam=cam_buf, width=width, height=height, keys=keys, coverage=cov,
                          rec_f=rec_f, rec_i=rec_i, counters=counters)
        setup_events.append(e_setup)
        # the one sync inside: the big-triangle launch is sized by the setup's count
        e_count = cl.enqueue_copy(q, counts, counters, is_blocking=True, wait_for=[e_setup])
        count_events.append(e_count)
        nbig, max_tiles = int(counts[0]), int(counts[1])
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

    out_pos = cl.Buffer(ctx, mf.WRITE_ONLY, npix * 12)
    out_nrm = cl.Buffer(ctx, mf.WRITE_ONLY, npix * 12)
    out_depth = cl.Buffer(ctx, mf.WRITE_ONLY, npix * 4)
    out_tri = cl.Buffer(ctx, mf.WRITE_ONLY, npix * 4)
    out_mat = cl.Buffer(ctx, mf.WRITE_ONLY, npix * 4)
    k_res = _cl.kernel(ctx, "raster.cl", passes[-1], "raster_resolve")
    e_res = k_res(q, npix, wait_for=prev, keys=keys, tri=tri_buf, nrm=nrm_buf,
                  material=mat_buf, cam=cam_buf, width=width, npix=npix, position=out_pos,
                  normal=out_nrm, depth=out_depth, tri_id=out_tri, material_id=out_mat)

    result = {
        "position": np.empty((height, width, 3), np.float32),
        "normal": np.empty((height, width, 3), np.float32),
        "depth": np.empty((height, width), np.float32),
        "triangle_id": np.empty((height, width), np.int32),
        "material_id": np.empty((height, width), np.int32),
    }
    bufs = {"position": out_pos, "normal": out_nrm, "depth": out_depth, "triangle_id": out_tri,
            "material_id": out_mat}
    if coverage:
        result["coverage"] = np.empty((height, width), np.uint32)
        bufs["coverage"] = cov
    read_events = [cl.enqueue_copy(q, result[name], buf, is_blocking=False, wait_for=[e_res])
                   for name, buf in bufs.items()]
    cl.wait_for_events(read_events)
    # positions come back camera-relative (float32); world = camera + relative, in float64
    world = result["position"].astype(np.float64)
    world += camera.position
    world[result["triangle_id"] < 0] = 0.0
    result["position"] = world
    result["big_triangles"] = big_total
    result["near"] = float(near)
    if profiling:
        def span(events):
            if not events:
                return 0.0
            return (max(e.profile.end for e in events)
                    - min(e.profile.start for e in events)) * 1e-6

        result["timings"] = {
            "host_prep": host_ms,
            "upload": span(upload_events),
            "clear": span(fills),
            "setup_small": sum(span([e]) for e in setup_events),
            "big": sum(span([e]) for e in big_events),
            "resolve": span([e_res]),
            "readback": span(read_events),
            "visibility": (sum(span([e]) for e in setup_events)
                           + sum(span([e]) for e in big_events)),
        }
    return result


def rasterize(shader, scene, camera, *, near=None, atomics="auto", queue=None, wait_for=None):
    """Rasterise `scene` into a host GBuffer (position float64 world: camera + the float32
    camera-relative position, so shading far from the origin keeps its precision; interpolated normal,
    material_id with -1 background, camera_position = camera.position). The view depth and the
    triangle ids ride along as the attributes `depth` and `triangle_id` of the GBuffer.
    See rasterize_arrays for the arguments."""
    out = rasterize_arrays(shader, scene, camera, near=near, atomics=atomics, queue=queue,
                           wait_for=wait_for)
    gbuf = GBuffer(position=out["position"], normal=out["normal"],
                   camera_position=camera.position, material_id=out["material_id"])
    gbuf.depth = out["depth"]
    gbuf.triangle_id = out["triangle_id"]
    return gbuf
