"""The visibility pass: a MeshScene rasterised into a device-resident planar G-buffer
(kernels/raster/visibility.cl).

    dev = rasterize(shader, scene, camera)      # RasterGBuffer: a DeviceGBuffer, shade() it
    gbuf = dev.to_host()                        # host GBuffer, + .depth, .triangle_id
    dev.depth, dev.triangle_id                  # (H, W) host arrays, read back on first use
    out = rasterize_arrays(shader, scene, camera)   # dict of the raw (H, W[, 3]) host arrays

A visibility buffer: per triangle, 2D homogeneous edge functions (no clipping; corners behind
the eye are exact) with the top-left fill rule, and an atomic minimum of a 64-bit key (view
depth as float bits, high word; triangle id, low word) per covered pixel centre; then per
pixel, the winning triangle's barycentrics (ray/triangle, camera-relative float32) give the
position, interpolated normal and material id. Triangles with more than SMALL_AREA pixels in
their box are rasterised by many work-items, TILE x TILE pixels each. See
kernels/raster/visibility.cl and kernels/raster/triangle.h for the numerics.

This module: the launches (visibility, resolve) and the public calls. Beside it:
raster_scene.py (the scene's device copy, the camera block), raster_atomics.py (which atomic
path a device takes: 64-bit keys or the two-pass 32-bit fallback, self-checked once per
context), raster_gbuffer.py (RasterGBuffer, the result).

`rasterize` leaves everything on the device: raster_resolve_planar writes the float32 planes of
kernels/phong.cl directly (camera-relative positions, origin = the camera position; normals
scaled per pixel by a power of two; material ids, -1 on background and padding), and the key
buffer stays behind for the depth and triangle ids. Nothing comes back to the host but four
counters (largest material id, background present, non-finite values) and, for the big-triangle
launch, two more. The float64 planes are widened from the float32 ones on first use
(kernels/raster/convert.cl).

Per call, every buffer comes from the context's pool (pyphongcl._cl.buffers): a call after the
first allocates nothing once the previous result is dropped.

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
import time

import numpy as np
import pyopencl as cl

from .. import _cl
from .._validate import plain
from ..layout import (BIG_TRIANGLE_F, BIG_TRIANGLE_I, PLANE_PAD, RASTER_COUNTERS, TEXTURE_F,
                      UPLOAD_COUNTERS)
from ..meshes import MeshScene
from ..scene import Camera
from .raster_atomics import (ATOMICS, atomic_path, atomics_work, has_int64_atomics,
                             probe_atomics)
from .raster_gbuffer import RasterGBuffer
from .raster_scene import (_SCENES, CONVERT_SOURCE, NEAR_RELATIVE, box_far, camera_constants,
                           convert_options, default_near, scene_data)
from .raster_scene import has_fp64 as _has_fp64
from .raster_scene import scene_data as _scene_data   # the name tests and the shadow pass knew
from .upload import MAX_PIXELS as MAX_DEVICE_PIXELS
from .upload import DevicePlanes

__all__ = ["ATOMICS", "MAX_PIXELS", "MAX_SIDE", "MAX_TRIANGLES", "NEAR_RELATIVE", "SMALL_AREA",
           "TILE", "RasterGBuffer", "atomics_work", "camera_constants", "default_near",
           "has_int64_atomics", "probe_atomics", "rasterize", "rasterize_arrays",
           "visibility_options"]

#: the visibility pass's kernels
VISIBILITY_SOURCE = "raster/visibility.cl"
#: triangles whose pixel box holds more pixels than this go to the tiled big-triangle kernel
SMALL_AREA = 256
#: big-triangle tile edge, in pixels
TILE = 8
#: most work-items per big triangle (each takes every slots-th tile), by device type
MAX_SLOTS_CPU = 256
MAX_SLOTS_GPU = 4096
MAX_TRIANGLES = 2 ** 26   # 16 * index fits in int32 (big-triangle records)
MAX_PIXELS = 2 ** 28      # 3 * index fits in int32 (rasterize_arrays; rasterize: upload's limit)
MAX_SIDE = 2 ** 23        # pixel centres i + 0.5 exact in float32
_CNT = UPLOAD_COUNTERS.offset


def visibility_options(key64, coverage=False, pass_=None):
    """Build options of kernels/raster/visibility.cl: 64-bit keys or the 32-bit path's pass
    (pass_ 1 or 2; None with 64-bit keys), overdraw counting, the tiling constants."""
    opts = (f"-DKEY64={int(bool(key64))}", f"-DCOUNT_COVERAGE={int(bool(coverage))}",
            f"-DSMALL_AREA={SMALL_AREA}", f"-DTILE={TILE}")
    return opts if pass_ is None else opts + (f"-DPASS={int(pass_)}",)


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
    key64 = atomics == "int64" if probe else atomic_path(shader, atomics)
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
        k_setup = _cl.kernel(ctx, VISIBILITY_SOURCE, opts, "raster_setup")
        k_big = _cl.kernel(ctx, VISIBILITY_SOURCE, opts, "raster_big")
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
    e_res = _cl.kernel(ctx, VISIBILITY_SOURCE, f.options, "raster_resolve")(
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
    e_res = _cl.kernel(ctx, VISIBILITY_SOURCE, f.options, "raster_resolve_textured" if sd.textured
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
        k = _cl.kernel(ctx, CONVERT_SOURCE, convert_options(), "raster_widen")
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
