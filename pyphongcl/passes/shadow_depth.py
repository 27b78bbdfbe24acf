"""The shadow-depth pass: depth-only shadow maps rasterised on the device
(kernels/raster/shadow_depth.cl).

    maps = make_maps(shader, scene, light_sets, size=2048)    # [[ShadowMap per light] per set]
    depth, events, keep = render_depth(shader, scene, matrices, width, height)

A binning rasteriser, no atomics per texel. Per frame of maps:
  shadow_setup  one work-item per (triangle, face): the corners to clip space (the face's
                matrix), a clip-space frustum cull, the 2D homogeneous edge functions of
                kernels/raster/triangle.h (edge_coef: the same top-left fill rule and exact
                negation on shared edges, so no texel centre on a shared edge is missed), the
                NDC depth plane (z / w is affine in the texel coordinates:
                z(q) = sum_k z_k E_k(q) / det), the texel box of the part in front of the near
                plane, and a count per SHADOW_TILE x SHADOW_TILE tile the triangle can touch
                (its edge functions at the tile's corners)
  shadow_scan   the tiles' list offsets (one work-item: a prefix sum of the counts)
  shadow_bin    the same work-items append an entry (a copy of their record's fields: read in
                order by the raster, not fetched at random) to each tile's list
  shadow_raster per tile (cpu target: one work-item, its 16 rows of 16 texels in float16
                registers; gpu target: a work-group of one work-item per texel): the nearest
                depth of the tile's triangles (texel centres, 0 <= z <= 1), 1 where none;
                written once, so nothing is cleared first.
The triangle order within a tile's list varies from run to run, the result does not (a
minimum). The scene's corners are uploaded once per scene (pyphongcl/passes/raster_scene.py)
and made relative to its centre, scaled by a power of two, per call. The shading kernel's
inputs built from the maps: pyphongcl/passes/shadow_lights.py.
"""

from __future__ import annotations

import threading
import weakref

import numpy as np
import pyopencl as cl

from .. import _cl, spec
from .. import shadows as shadows_mod
from ..layout import (SHADOW_CHUNK, SHADOW_COUNTERS, SHADOW_ENTRY, SHADOW_RASTER_F,
                      SHADOW_RASTER_I, SHADOW_TILE, SHADOW_TRI_F, SHADOW_TRI_I, SHADOW_UNITS,
                      shadow_face_texels)
from ..lights import light_sets
from ..meshes import MeshScene
from .raster_scene import has_fp64, scene_data

__all__ = ["GPU_TILE_ITEMS", "chunk_spheres", "gpu_tiles_fit", "make_maps", "render_depth",
           "shadow_depth_options", "work_units"]

#: the pass's kernels
SHADOW_DEPTH_SOURCE = "raster/shadow_depth.cl"
#: work-items of the gpu target's raster kernel: one per texel of a tile
GPU_TILE_ITEMS = SHADOW_TILE * SHADOW_TILE


def shadow_depth_options(gpu):
    """The ProgramSpec of kernels/raster/shadow_depth.cl (pyphongcl/spec.py shadow_depth): the
    gpu target's raster kernel (one work-item per texel) or the cpu target's (one per tile)."""
    return spec.shadow_depth(gpu)


def render_depth(shader, scene, matrices, width, height, queue=None, wait_for=None):
    """Rasterise `scene` (MeshScene) depth-only into len(matrices) faces of width x height
    texels, face f seen through matrices[f] (world-to-clip, (4, 4), depth [0, 1], z >= 0 only
    in front of the eye: orthographic or perspective with near > 0). Returns (buffer, events,
    keep): the faces one after another, row-major from their top row, NDC depth (1: empty),
    ready when the events complete; `keep`, the pass's buffers, to hold until then.
    last_phases: the kernels' events of the last call."""
    if not isinstance(scene, MeshScene):
        raise TypeError(f"scene: expected a pyphongcl MeshScene, got {type(scene).__name__}")
    if scene.triangle_count == 0:
        raise ValueError("scene: has no triangles")
    ctx, q = shader.context, queue or shader.queue
    dev = shader.device
    fp64 = has_fp64(dev)
    opts = shadow_depth_options(shader.target == "gpu")
    pool = _cl.buffers(ctx)
    waits = list(wait_for or [])
    ntri, nf = scene.triangle_count, len(matrices)
    if (ntri + SHADOW_CHUNK) * nf >= 2 ** 31 // max(SHADOW_TRI_F.size, SHADOW_TRI_I.size):
        raise ValueError(f"scene: {ntri} triangles x {nf} faces is too many for one call")
    sd = scene_data(ctx, scene, fp64)
    centre = 0.5 * (sd.lo + sd.hi)
    extent = float(max(np.max(sd.hi - centre), 1e-300))
    scale_exp = int(np.frexp(extent)[1])
    s = 2.0 ** scale_exp
    # corners v' = (world - centre) / s (float32); clip = M (centre + s v', 1)
    tri_buf = pool.empty(ntri * 36)
    events = [sd.upload_corners(ctx, q, fp64, centre, scale_exp, tri_buf, waits)]
    frame = np.eye(4)
    frame[:3, :3] *= s
    frame[:3, 3] = centre
    mats = np.stack([np.asarray(m, np.float64) @ frame for m in matrices])
    tiles_x, tiles_y = -(-width // SHADOW_TILE), -(-height // SHADOW_TILE)
    per_face = tiles_x * tiles_y
    n_tiles = per_face * nf
    faces_f = SHADOW_RASTER_F.pack(nf, m=mats.reshape(nf, 16)).astype(np.float32)
    faces_i = SHADOW_RASTER_I.pack(
        nf, width=width, height=height, tiles_x=tiles_x, tiles_y=tiles_y,
        tile0=np.arange(nf) * per_face,
        texel0=np.arange(nf) * shadow_face_texels(width, height)).astype(np.int32)
    ff, e1 = pool.upload(q, faces_f)
    fi, e2 = pool.upload(q, faces_i)
    units = work_units(scene, matrices)
    n_items = max(len(units), 1) * SHADOW_CHUNK
    ub, e3 = pool.upload(q, units if len(units) else np.zeros((1, SHADOW_UNITS.size), np.int32))
    rec_f = pool.empty(n_items * SHADOW_TRI_F.size * 4)
    rec_i = pool.empty(n_items * SHADOW_TRI_I.size * 4)
    counts = pool.empty(n_tiles * 4)
    starts = pool.empty((n_tiles + 1) * 4)
    cursor = pool.empty(n_tiles * 4)
    counters = pool.empty(SHADOW_COUNTERS.size * 4)
    depth = pool.empty(nf * shadow_face_texels(width, height) * 4)
    e_zero = cl.enqueue_fill_buffer(q, counts, np.int32(0), 0, n_tiles * 4, wait_for=waits)
    common = dict(tri=tri_buf, ntri=ntri, n_faces=nf, n_items=n_items if len(units) else 0,
                  units=ub, faces_f=ff, faces_i=fi, rec_f=rec_f, rec_i=rec_i)
    e_setup = _cl.kernel(ctx, opts, "shadow_setup")(
        q, n_items, wait_for=events + [e_zero], tile_count=counts, **common)
    e_scan = _cl.kernel(ctx, opts, "shadow_scan")(
        q, 1, wait_for=[e_setup], tile_count=counts, n_tiles=n_tiles, tile_start=starts,
        tile_cursor=cursor, counters=counters)
    total = np.zeros(SHADOW_COUNTERS.size, np.int32)
    cl.enqueue_copy(q, total, counters, wait_for=[e_scan], is_blocking=True)
    n_list = int(total[SHADOW_COUNTERS.offset["total"]])
    lists = pool.empty(max(n_list, 1) * SHADOW_ENTRY.size * 4)
    e_bin = _cl.kernel(ctx, opts, "shadow_bin")(
        q, n_items, wait_for=[e_scan], tile_cursor=cursor, tile_list=lists, **common)
    k_raster = _cl.kernel(ctx, opts, "shadow_raster")
    rargs = dict(n_faces=nf, faces_i=fi, tile_start=starts,
                 tile_list=lists, n_tiles=n_tiles, depth=depth)
    if shader.target == "gpu":
        e_ras = k_raster(q, n_tiles * GPU_TILE_ITEMS, wait_for=[e_bin], local=GPU_TILE_ITEMS,
                         **rargs)
    else:
        e_ras = k_raster(q, n_tiles, wait_for=[e_bin], **rargs)
    keep = [tri_buf, ff, fi, ub, rec_f, rec_i, counts, starts, cursor, counters, lists]
    global last_phases   # the events of the last call (bench/shadows.py profiles them)
    last_phases = dict(setup=e_setup, scan=e_scan, bin=e_bin, raster=e_ras, list=n_list)
    return depth, [e_ras], keep


last_phases = None

_CHUNKS = {}
_CHUNKS_LOCK = threading.Lock()


def chunk_spheres(scene):
    """(C, 4) bounding spheres (centre, radius; world) of the scene's chunks of SHADOW_CHUNK
    consecutive triangles, computed once per MeshScene (while its triangles array is the same
    object)."""
    key = id(scene)
    with _CHUNKS_LOCK:
        entry = _CHUNKS.get(key)
    if entry is not None and entry[0]() is scene and entry[1] is scene.triangles:
        return entry[2]
    tri = np.asarray(scene.triangles, np.float64)
    n = len(tri)
    pad = -n % SHADOW_CHUNK
    corners = np.concatenate([tri, np.repeat(tri[-1:], pad, axis=0)]).reshape(
        -1, SHADOW_CHUNK * 3, 3)
    centre = 0.5 * (corners.min(axis=1) + corners.max(axis=1))
    radius = np.linalg.norm(corners - centre[:, None], axis=2).max(axis=1) * (1 + 1e-6)
    spheres = np.concatenate([centre, radius[:, None]], axis=1)
    with _CHUNKS_LOCK:
        if key not in _CHUNKS:
            weakref.finalize(scene, _CHUNKS.pop, key, None)
        _CHUNKS[key] = (weakref.ref(scene), scene.triangles, spheres)
    return spheres


def work_units(scene, matrices):
    """(U, SHADOW_UNITS.size) int32: the (chunk, face) pairs whose chunk's bounding sphere
    meets the face's clip volume (-w <= x, y <= w, 0 <= z <= w; world-to-clip `matrices`),
    face by face."""
    sph = chunk_spheres(scene)
    ch = np.concatenate([sph[:, :3], np.ones((len(sph), 1))], axis=1)
    out = []
    for f, m in enumerate(matrices):
        m = np.asarray(m, np.float64)
        planes = np.stack([m[3] + m[0], m[3] - m[0], m[3] + m[1], m[3] - m[1], m[2],
                           m[3] - m[2]])
        dist = ch @ planes.T                              # (C, 6), scaled by |plane.xyz|
        keep = np.all(dist >= -sph[:, 3:] * np.linalg.norm(planes[:, :3], axis=1), axis=1)
        idx = np.nonzero(keep)[0]
        out.append(SHADOW_UNITS.pack(len(idx), chunk=idx, face=f).T)
    return np.ascontiguousarray(np.concatenate(out), np.int32)


def gpu_tiles_fit(shader):
    """Whether the gpu raster kernel runs one work-group per tile on this device."""
    k = _cl.kernel(shader.context, shadow_depth_options(True), "shadow_raster")
    return GPU_TILE_ITEMS <= k.max_local_size


def make_maps(shader, scene, lights, size=2048, pcf=shadows_mod.DEFAULT_PCF, bias=None,
              normal_offset=None, bounds=None, queue=None, wait_for=None):
    """One list of ShadowMaps per light set of `lights` (a set: one list), each map fitted to
    the box `bounds` ((lo, hi); default the scene's bounding box) for its light
    (pyphongcl.shadows.light_matrices, on the box's eight corners) and rasterised on the
    device, all of them in one buffer and one set of launches."""
    single = not isinstance(lights, (list, tuple))
    sets = light_sets(lights)
    if isinstance(size, bool) or int(size) != size or not 16 <= size <= shadows_mod.MAX_SIDE:
        raise ValueError(f"size: expected texels per side, 16..{shadows_mod.MAX_SIDE}, got "
                         f"{size!r}")
    size = int(size)
    if isinstance(pcf, bool) or int(pcf) != pcf or not 1 <= pcf <= shadows_mod.MAX_PCF:
        raise ValueError(f"pcf: expected an integer kernel size 1..{shadows_mod.MAX_PCF}, "
                         f"got {pcf!r}")
    if not isinstance(scene, MeshScene):
        raise TypeError(f"scene: expected a pyphongcl MeshScene, got {type(scene).__name__}")
    if shader.target == "gpu" and not gpu_tiles_fit(shader):
        raise RuntimeError(f"shadow_maps: device {shader.device.name.strip()!r} cannot run "
                           f"{GPU_TILE_ITEMS} work-items per group; use Shader(target='cpu')")
    if bounds is None:   # the box the rasteriser keeps per scene
        sd = scene_data(shader.context, scene, has_fp64(shader.device))
        lo, hi = sd.lo, sd.hi
    else:
        lo, hi = (np.asarray(b, np.float64) for b in bounds)
    if not (np.shape(lo) == (3,) and np.shape(hi) == (3,) and np.all(np.isfinite(lo))
            and np.all(np.isfinite(hi)) and np.all(np.asarray(hi) >= np.asarray(lo))):
        raise ValueError(f"bounds: expected (lo, hi), two finite points with lo <= hi, got "
                         f"{bounds!r}")
    points = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                       for z in (lo[2], hi[2])])
    per_light = [shadows_mod.light_matrices(s, points, size, pcf) for s in sets]
    flat = [m for ms in per_light for mm in ms for m in mm]
    if not flat:
        return [] if single else [[] for _ in sets]
    depth, events, keep = render_depth(shader, scene, flat, size, size, queue, wait_for)
    q = queue or shader.queue
    kw = {}
    if bias is not None:
        kw["bias"] = bias
    if normal_offset is not None:
        kw["normal_offset"] = normal_offset
    out, face = [], 0
    for ms in per_light:
        maps = []
        for m in ms:
            dd = shadows_mod.DeviceDepth(shader.context, q, depth,
                                         face * shadow_face_texels(size, size), len(m), size,
                                         size, events, keep)
            maps.append(shadows_mod.ShadowMap(dd, m, pcf=pcf, **kw))
            face += len(m)
        out.append(maps)
    return out[0] if single else out
