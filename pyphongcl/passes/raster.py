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

This module: the public calls and the planar resolve. Beside it: raster_visibility.py (the
visibility launches, the resolve to host arrays, the build options), raster_scene.py (the
scene's device copy, the camera block), raster_atomics.py (which atomic path a device takes:
64-bit keys or the two-pass 32-bit fallback, self-checked once per context),
raster_gbuffer.py (RasterGBuffer, the result).

`rasterize` leaves everything on the device: raster_resolve_planar writes the float32 planes of
kernels/phong.cl directly (camera-relative positions, origin = the camera position; normals
scaled per pixel by a power of two; material ids, -1 on background and padding), and the key
buffer stays behind for the depth and triangle ids. Its code is straight-line (8-lane vectors
and streaming stores on AVX CPUs, fenced once a work-group); raster_resolve_counts then
resolves the rare cases it leaves as codes in the ids and fills four counters (largest material
id, background present, non-finite values), the only thing that comes back to the host with,
for the big-triangle launch, two more. The float64 planes are widened from the float32 ones on
first use (kernels/raster/convert.cl).

Per call, every buffer comes from the context's pool (pyphongcl._cl.buffers): a call after the
first allocates nothing once the previous result is dropped.

Textures (a MeshScene with scene.has_textures): raster_resolve_textured, after those two, also
writes the per-pixel diffuse planes ("pixel_material", the upload pass's layout with the
diffuse channel alone, so the G-buffer has pixel_channels ("diffuse",)): per pixel the
material's diffuse colour (from scene.materials at the call) times its base-colour texture,
bilinear with repeat wrap (kernels/texture.h) at the interpolated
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

import numpy as np
import pyopencl as cl

from .. import _cl
from ..layout import PLANE_PAD, TEXTURE_F, UPLOAD_COUNTERS
from ..meshes import MeshScene
from ..scene import Camera
from .raster_atomics import atomic_path, atomics_work, has_int64_atomics  # noqa: F401
from .raster_atomics import probe_atomics  # noqa: F401
from .raster_gbuffer import RasterGBuffer
from .raster_scene import (scenes, CONVERT_SOURCE, NEAR_RELATIVE,  # noqa: F401
                           camera_constants, convert_options, default_near)
from .raster_scene import has_fp64 as _has_fp64
from .raster_scene import scene_data as _scene_data  # noqa: F401  (the name tests knew)
from .raster_visibility import (ATOMICS, MAX_PIXELS, MAX_SIDE,  # noqa: F401
                                MAX_TRIANGLES, RESOLVE_BLOCK, SMALL_AREA, TILE,
                                VISIBILITY_SOURCE,
                                check_args, profiled, resolve_arrays, timings, visibility,
                                visibility_options)
from .upload import MAX_PIXELS as MAX_DEVICE_PIXELS
from .upload import DevicePlanes

__all__ = ["ATOMICS", "MAX_PIXELS", "MAX_SIDE", "MAX_TRIANGLES", "NEAR_RELATIVE", "SMALL_AREA",
           "TILE", "RasterGBuffer", "atomics_work", "camera_constants", "default_near",
           "has_int64_atomics", "probe_atomics", "rasterize", "rasterize_arrays",
           "visibility_options"]
_CNT = UPLOAD_COUNTERS.offset


def _frame(shader, scene, camera, near, atomics, coverage, queue, wait_for):
    """The arguments checked, the atomic path chosen (self-checked once per context), the
    visibility launches enqueued: a raster_visibility._Frame."""
    waits = check_args(shader, scene, camera, near, atomics, queue, wait_for)
    key64 = atomic_path(shader, atomics)
    return visibility(shader, scene, camera, near, key64, coverage, queue, waits)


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
    f = _frame(shader, scene, camera, near, atomics, coverage, queue, wait_for)
    result, res_events, read_events = resolve_arrays(f, coverage)
    result["big_triangles"] = f.big_triangles
    result["near"] = f.near
    result["atomics"] = "int64" if f.key64 else "int32"
    if profiled(f.queue):
        result["timings"] = timings(f, res_events, read_events)
    return result



def row_divisor(width):
    """(magic, shift) with (p * magic) >> shift == p // width for every 0 <= p < 2^31: the
    planar resolve's row of pixel p without an integer division (Granlund & Montgomery 1994,
    Theorem 4.2 with N = 31: l = ceil(log2 width), magic = ceil(2^(31 + l) / width) < 2^32)."""
    if not 1 <= width < 2 ** 31:
        raise ValueError(f"width: expected 1 <= width < 2^31, got {width}")
    shift = 31 + (width - 1).bit_length()
    return -(-(1 << shift) // width), shift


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
    f = _frame(shader, scene, camera, near, atomics, False, queue, wait_for)
    ctx, q, npix, pool = f.context, f.queue, f.npix, _cl.buffers(f.context)
    sd = f.scene_data
    plane = _cl.round_up(npix, PLANE_PAD)
    position = pool.empty((3 * plane + PLANE_PAD) * 4)
    normal = pool.empty(3 * plane * 4)
    ids = pool.empty((plane + PLANE_PAD) * 4)
    counters = pool.empty(UPLOAD_COUNTERS.size * 4)
    e_zero = cl.enqueue_fill_buffer(q, counters, np.int32(0), 0, UPLOAD_COUNTERS.size * 4)
    magic, shift = row_divisor(f.width)
    k_res = _cl.kernel(ctx, f.options, "raster_resolve_planar")
    # plane / RESOLVE_BLOCK blocks, rounded up by the call to whole work-groups of the
    # kernel's size (the last work-item of each fences the group's streaming stores)
    blocks = plane // RESOLVE_BLOCK
    e_pix = k_res(q, blocks, wait_for=f.events, keys=f.keys, tri=f.tri, nrm=sd.nrm,
                  material=sd.mat, cam=f.cam, width=f.width, npix=npix, plane=plane,
                  row_magic=magic, row_shift=shift, blocks=blocks, position=position,
                  normal=normal, ids=ids)
    e_res = _cl.kernel(ctx, f.options, "raster_resolve_counts")(
        q, f.height, wait_for=[e_pix, e_zero], width=f.width, height=f.height, plane=plane,
        position=position, normal=normal, ids=ids, counters=counters)
    pixel_channels, extra, kd_positive, kd_max = (), {}, None, None
    if sd.textured:
        # the diffuse colours per call (scene.materials may have been replaced), the texels
        # once per scene (_SceneData)
        kd = np.array([m.diffuse for m in scene.materials], np.float64)
        tex_f, e_tex = pool.upload(q, TEXTURE_F.pack(len(kd), kd=kd).astype(np.float32))
        pixel_material = pool.empty(3 * plane * 4)
        e_res = _cl.kernel(ctx, f.options, "raster_resolve_textured")(
            q, plane, wait_for=[e_res] + ([e_tex] if e_tex is not None else []), keys=f.keys,
            tri=f.tri, nrm=sd.nrm, cam=f.cam, width=f.width, npix=npix, plane=plane, ids=ids,
            uv=sd.uv, tex_f=tex_f, tex_i=sd.tex_i, n_materials=len(kd), texels=sd.texels,
            diffuse=pixel_material)
        pixel_channels, extra = ("diffuse",), {"pixel_material": pixel_material}
        kd_positive = bool(np.any(kd > 0))
        # an upper bound of the diffuse plane (pyphongcl/precision.py): kd times its texels'
        # largest value (bilinear weights are convex), 1 where untextured
        tex_top = [1.0 if t is None else float(np.max(t.image)) for t in scene.textures]
        kd_max = float(np.max(kd * np.array(tex_top)[:, None], initial=0.0)) * (1 + 2.0 ** -20)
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
        k = _cl.kernel(ctx, convert_options(), "raster_widen")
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
    if profiled(q):
        dev.timings = timings(f, [e_pix, e_res], [e_read])
    return dev
