"""Shadow pass: depth-only shadow maps rasterised on the device, and the packing of shadowed
lights for the shading kernel (kernels/shadow.h).

    maps = make_maps(shader, scene, light_sets, size=2048)    # [[ShadowMap per light] per set]
    rows, faces, faces_i, depth, events, keep = pack_shadowed(context, queue, dev, sets)

Depth-only rasteriser (kernels/raster.cl, SHADOW_DEPTH): a binning rasteriser, no atomics
per texel. Per frame of maps:
  shadow_setup  one work-item per (triangle, face): the corners to clip space (the face's
                matrix), a clip-space frustum cull, the 2D homogeneous edge functions of
                kernels/raster.cl (edge_coef: the same top-left fill rule and exact negation on
                shared edges, so no texel centre on a shared edge is missed), the NDC depth plane
                (z / w is affine in the texel coordinates: z(q) = sum_k z_k E_k(q) / det), the
                texel box of the part in front of the near plane, and a count per
                SHADOW_TILE x SHADOW_TILE tile the triangle can touch (its edge functions at the
                tile's corners)
  shadow_scan   the tiles' list offsets (one work-item: a prefix sum of the counts)
  shadow_bin    the same work-items append an entry (a copy of their record's fields: read in
                order by the raster, not fetched at random) to each tile's list
  shadow_raster per tile (cpu target: one work-item, its 16 rows of 16 texels in float16
                registers; gpu target: a work-group of one work-item per texel): the nearest
                depth of the tile's triangles (texel centres, 0 <= z <= 1), 1 where none;
                written once, so nothing is cleared first.
The triangle order within a tile's list varies from run to run, the result does not (a
minimum). The scene's corners are uploaded once per scene (pyphongcl/passes/raster.py) and made
relative to its centre, scaled by a power of two, per call.
"""

from __future__ import annotations

import threading
import weakref

import numpy as np
import pyopencl as cl

from .. import _cl, spec
from ..layout import (RANGED_LIGHTS, SHADOW_COUNTERS, SHADOW_ENTRY, SHADOW_FACES, SHADOW_FACES_I,
                      SHADOW_LIGHTS, SHADOW_RASTER_F, SHADOW_RASTER_I, SHADOW_CHUNK,
                      SHADOW_TILE, SHADOW_TRI_F, SHADOW_TRI_I, SHADOW_UNITS,
                      shadow_face_texels)
from ..lights import DirectionalLights, PointLights, SpotLights, _ranged_rows, light_sets
from ..meshes import MeshScene
from .. import shadows as shadows_mod

#: work-items of the gpu target's raster kernel: one per texel of a tile
GPU_TILE_ITEMS = SHADOW_TILE * SHADOW_TILE


def _options(fp64, gpu):
    return spec.shadow_depth(fp64, gpu)


def render_depth(shader, scene, matrices, width, height, queue=None, wait_for=None):
    """Rasterise `scene` (MeshScene) depth-only into len(matrices) faces of width x height
    texels, face f seen through matrices[f] (world-to-clip, (4, 4), depth [0, 1], z >= 0 only
    in front of the eye: orthographic or perspective with near > 0). Returns (buffer, events,
    keep): the faces one after another, row-major from their top row, NDC depth (1: empty),
    ready when the events complete; `keep`, the pass's buffers, to hold until then.
    last_phases: the kernels' events of the last call."""
    from . import raster as raster_pass

    if not isinstance(scene, MeshScene):
        raise TypeError(f"scene: expected a pyphongcl MeshScene, got {type(scene).__name__}")
    if scene.triangle_count == 0:
        raise ValueError("scene: has no triangles")
    ctx, q = shader.context, queue or shader.queue
    dev = shader.device
    fp64 = raster_pass._has_fp64(dev)
    gpu = shader.target == "gpu"
    opts = _options(fp64, gpu)
    pool = _cl.buffers(ctx)
    waits = list(wait_for or [])
    ntri, nf = scene.triangle_count, len(matrices)
    if (ntri + SHADOW_CHUNK) * nf >= 2 ** 31 // max(SHADOW_TRI_F.size, SHADOW_TRI_I.size):
        raise ValueError(f"scene: {ntri} triangles x {nf} faces is too many for one call")
    sd = raster_pass._scene_data(ctx, scene, fp64)
    centre = 0.5 * (sd.lo + sd.hi)
    extent = float(max(np.max(sd.hi - centre), 1e-300))
    scale_exp = int(np.frexp(extent)[1])
    s = 2.0 ** scale_exp
    # corners v' = (world - centre) / s (float32); clip = M (centre + s v', 1)
    tri_buf = pool.empty(ntri * 36)
    events = []
    if fp64:
        events.append(_cl.kernel(ctx, opts, "raster_corners")(
            q, 9 * ntri, wait_for=waits, world=sd.world_buffer(ctx), n=9 * ntri,
            cx=centre[0], cy=centre[1], cz=centre[2], inv_scale=1.0 / s, tri=tri_buf))
    else:
        events.append(cl.enqueue_copy(q, tri_buf, sd.host_corners(centre, scale_exp),
                                      is_blocking=False, wait_for=waits))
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
    if gpu:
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
    k = _cl.kernel(shader.context, _options(False, True), "shadow_raster")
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
        from . import raster as raster_pass

        sd = raster_pass._scene_data(shader.context, scene, raster_pass._has_fp64(shader.device))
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


# -- the shading kernel's inputs ---------------------------------------------------------------
_ATLAS = {}
_ATLAS_LOCK = threading.Lock()


def _atlas(context, queue, maps):
    """(buffer, texel0 per map, events, keep): every map's depth in one device buffer. Maps of
    one make_maps call already share one; others are copied into a new buffer once, kept
    (per context, the last set) while the same maps are shaded."""
    devs = [m._device for m in maps]
    for d in devs:
        if d is not None:
            d.settle()
    if devs and all(d is not None and d.context == context and d.buffer is devs[0].buffer
                    for d in devs):
        events = [e for d in devs for e in d.events]
        return devs[0].buffer, [d.texel0 for d in devs], events, [devs[0].buffer]
    key = tuple(id(m) for m in maps)
    with _ATLAS_LOCK:
        entry = _ATLAS.get(context.int_ptr)
    if entry is not None and entry[1] == key and all(r() is m for r, m in zip(entry[2], maps)):
        return entry[3], entry[4], [], [entry[3]]
    sizes = [m.faces * shadow_face_texels(m.width, m.height) for m in maps]
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    buf = cl.Buffer(context, cl.mem_flags.READ_ONLY, max(int(sum(sizes)), 1) * 4)
    for m, off, n in zip(maps, offsets, sizes):
        d = m._device
        if d is not None and d.context == context and m._depth is None:
            cl.enqueue_copy(queue, buf, d.buffer, byte_count=4 * n, src_offset=4 * d.texel0,
                            dst_offset=4 * int(off), wait_for=d.events)
        else:
            cl.enqueue_copy(queue, buf, shadows_mod.to_blocked(m.depth),
                            dst_offset=4 * int(off), is_blocking=True)
    queue.finish()
    with _ATLAS_LOCK:
        _ATLAS[context.int_ptr] = (context, key, [weakref.ref(m) for m in maps], buf,
                                   [int(o) for o in offsets])
    return buf, [int(o) for o in offsets], [], [buf]


def _directional_rows(s):
    k = len(s)
    z = np.zeros(k)
    return dict(point=z, pos=s.to_light, intensity=s.intensity, r2=np.full(k, np.inf),
                lin_a=z, lin_b=np.ones(k), inv_r4=z, invsq=z, inv_dmin2=np.ones(k), dmin2=z,
                axis=np.zeros((k, 3)), cos_outer=np.full(k, -2.0), spot_scale=np.ones(k))


def _positioned_rows(s, dev, pack_ranged):
    rl = pack_ranged(_ranged_rows(s), dev)
    out = {f: rl[RANGED_LIGHTS.rows(f)].T for f, _ in RANGED_LIGHTS.fields}
    out["point"] = np.ones(len(s))
    return out


def pack_shadowed(context, queue, dev, sets, pack_ranged):
    """The shadowed lights of `sets` (light sets with shadow maps) for kernels/shadow.h:
    (SHADOW_LIGHTS rows, SHADOW_FACES rows, SHADOW_FACES_I rows (int32), the depth buffer,
    events to wait for, buffers to keep), in the device frame of `dev`; pack_ranged: the
    shading pass's RANGED_LIGHTS packing (point and spot rows are those rows)."""
    fields, maps = [], []
    for s in sets:
        if isinstance(s, DirectionalLights):
            fields.append(_directional_rows(s))
        elif isinstance(s, (PointLights, SpotLights)):
            fields.append(_positioned_rows(s, dev, pack_ranged))
        maps.extend(s.shadow_maps)
    names = [f for f, _ in SHADOW_LIGHTS.fields]
    light_cols = {n: np.concatenate([np.asarray(f[n], np.float64).reshape(len(f["point"]), -1)
                                     for f in fields]) for n in names if n in fields[0]}
    buf, offsets, events, keep = _atlas(context, queue, maps)
    # per face: the world-to-clip matrix in the device frame p = (x - origin) * scale
    inv = np.eye(4)
    inv[:3, :3] /= dev.scale
    inv[:3, 3] = dev.origin
    face_m, face_t, face_off, face0, nfaces = [], [], [], [], []
    for m, off in zip(maps, offsets):
        face0.append(len(face_m))
        nfaces.append(m.faces)
        md = m.matrix @ inv
        face_m.extend(md.reshape(m.faces, 16))
        face_t.extend(shadows_mod.texel_sizes(md, m.width, m.height))
        face_off.extend(off + np.arange(m.faces) * shadow_face_texels(m.width, m.height))
    with np.errstate(over="ignore", invalid="ignore"):
        rows = SHADOW_LIGHTS.pack(
            len(maps), face0=face0, faces=nfaces, width=[m.width for m in maps],
            height=[m.height for m in maps], pcf=[m.pcf for m in maps],
            bias=[m.bias for m in maps], normal_offset=[m.normal_offset for m in maps],
            **light_cols)
    faces = SHADOW_FACES.pack(len(face_m), m=np.array(face_m), texel=face_t)
    faces_i = SHADOW_FACES_I.pack(len(face_m), texel0=face_off).astype(np.int32)
    return rows, faces, faces_i, buf, events, keep
