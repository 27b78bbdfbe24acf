"""The visibility pass's launches: a MeshScene and a camera -> per-pixel (depth, triangle) keys
on the device (kernels/raster/visibility.cl), and the keys resolved into host arrays.

    waits = check_args(shader, scene, camera, near, atomics, queue, wait_for)
    f = visibility(shader, scene, camera, near, key64, coverage, queue, waits)   # a _Frame
    arrays, resolve_events, read_events = resolve_arrays(f)

The public calls (rasterize, rasterize_arrays) are in pyphongcl/passes/raster.py, which picks
the atomic path (raster_atomics.py) before calling `visibility`.
"""

from __future__ import annotations

import numbers
import time

import numpy as np
import pyopencl as cl

from .. import _cl, spec
from .._validate import plain
from ..layout import BIG_TRIANGLE_F, BIG_TRIANGLE_I, RASTER_COUNTERS
from ..meshes import MeshScene
from ..scene import Camera
from .raster_scene import NEAR_RELATIVE, box_far, camera_constants, scene_data
from .raster_scene import has_fp64 as _has_fp64

__all__ = ["ATOMICS", "MAX_PIXELS", "MAX_SIDE", "MAX_TRIANGLES", "SMALL_AREA", "TILE",
           "VISIBILITY_SOURCE", "check_args", "resolve_arrays", "visibility",
           "visibility_options"]

#: the visibility pass's kernels
VISIBILITY_SOURCE = "raster/visibility.cl"
#: triangles whose pixel box holds more pixels than this go to the tiled big-triangle kernel
SMALL_AREA = spec.RASTER_SMALL_AREA
#: big-triangle tile edge, in pixels
TILE = spec.RASTER_TILE
#: pixels per work-item of raster_resolve_planar (kernels/raster/visibility.cl): the key
#: buffer holds this many entries beyond the image, as the kernel reads whole blocks
RESOLVE_BLOCK = spec.RASTER_RESOLVE_BLOCK
#: most work-items per big triangle (each takes every slots-th tile), by device type
MAX_SLOTS_CPU = 256
MAX_SLOTS_GPU = 4096
MAX_TRIANGLES = 2 ** 26   # 16 * index fits in int32 (big-triangle records)
MAX_PIXELS = 2 ** 28      # 3 * index fits in int32 (rasterize_arrays; rasterize: upload's limit)
MAX_SIDE = 2 ** 23        # pixel centres i + 0.5 exact in float32
#: the `atomics` argument: "auto" (int64 where the device has and passes it), or a path
ATOMICS = ("auto", "int64", "int32")


def visibility_options(key64, coverage=False, pass_=None):
    """The ProgramSpec of kernels/raster/visibility.cl (pyphongcl/spec.py raster): 64-bit keys
    or the 32-bit path's pass (pass_ 1 or 2; None with 64-bit keys), overdraw counting."""
    return spec.raster(key64, coverage, pass_)


def check_args(shader, scene, camera, near, atomics, queue, wait_for):
    """The arguments of rasterize / rasterize_arrays checked (TypeError / ValueError naming
    the argument); returns wait_for as a list."""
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



# -- visibility ---------------------------------------------------------------------------------
class _Frame:
    """One call's visibility result on the device: the keys and what resolving them needs."""


def visibility(shader, scene, camera, near, key64, coverage, queue, waits):
    """Upload (what is not cached), clear, setup and big-triangle kernels: a _Frame whose
    `keys` hold the winning (depth, triangle) per pixel once `events` complete. The arguments
    as check_args passed them; key64: the atomic path (True: 64-bit keys)."""
    q = queue or shader.queue
    ctx, dev = shader.context, shader.device
    pool = _cl.buffers(ctx)
    fp64 = _has_fp64(dev)
    width, height = camera.width, camera.height
    npix, ntri = width * height, scene.triangle_count
    t_host = time.perf_counter()

    sd = scene_data(ctx, scene, fp64)
    if near is None:
        near = NEAR_RELATIVE * box_far(sd.lo, sd.hi, camera)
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
    passes = [visibility_options(True, coverage)] if key64 else \
        [visibility_options(False, coverage, 1), visibility_options(False, coverage, 2)]

    tri_buf = pool.empty(ntri * 36)
    upload_events = [sd.upload_corners(ctx, q, fp64, camera.position, scale_exp, tri_buf,
                                       waits)]
    # not pool.upload (blocking): a wait the call does not need, and on a loaded machine each
    # blocking wait adds the time to get the thread scheduled again; pyopencl keeps `cam`
    # alive until the copy completes
    cam_buf = pool.empty(cam.nbytes)
    upload_events.append(cl.enqueue_copy(q, cam_buf, cam, is_blocking=False, wait_for=waits))
    host_ms = (time.perf_counter() - t_host) * 1e3

    key_dtype = np.uint64 if key64 else np.uint32
    key_words = (npix if key64 else 2 * npix) + RESOLVE_BLOCK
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


def span(events):
    events = [e for e in events if e is not None]
    if not events:
        return 0.0
    return (max(e.profile.end for e in events) - min(e.profile.start for e in events)) * 1e-6


def profiled(q):
    return bool(q.properties & cl.command_queue_properties.PROFILING_ENABLE)


def timings(f, resolve_events, read_events=()):
    p = f.phases
    setup = sum(span([e]) for e in p["setup"])
    big = sum(span([e]) for e in p["big"])
    return {"host_prep": p["host_ms"], "upload": span(p["upload"]), "clear": span(p["clear"]),
            "setup_small": setup, "big": big, "resolve": span(resolve_events),
            "readback": span(list(read_events)), "visibility": setup + big}


def resolve_arrays(f, coverage=False):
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
