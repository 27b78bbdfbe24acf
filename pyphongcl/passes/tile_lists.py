"""Culling pass: per-tile ranged-light lists on the device (kernels/cull.cl), for the shading
pass's TILED variants. What is culled and how is in pyphongcl/culling.py (the public side:
statistics, heat map, bounding spheres).

    lists = build_tile_lists(context, queue, dev, planes, ranged, tile, capacity, wait_for)

Every buffer is pooled (pyphongcl/_cl.py): a frame after the first allocates nothing new.
"""

from __future__ import annotations

import numpy as np

from .. import _cl, spec
from .. import culling   # its tunables (culling.COARSE_CAPACITY, ...) are read at call time
from ..layout import BOUNDS_STRIDE, CULL_LEVEL, LIST_PAD, TILE_LIST_LOCAL


def build_tile_lists(context, queue, dev, planes, ranged, tile, capacity, wait_for=None,
                     n_unranged=0, memo=None):
    """Enqueue the culling passes for `ranged` (a RangedLights) over the DeviceGBuffer `dev`
    whose planes are `planes` (DevicePlanes); returns a TileLists (nothing waits). memo: a
    FrameMemo (passes/memo.py) that keeps the bounding spheres of `ranged` across frames."""
    pool, dummy, device = _cl.buffers(context), _cl.dummy(context), context.devices[0]
    dtype = planes.dtype
    tw, th = tile
    tiles_x, tiles_y = -(-dev.width // tw), -(-dev.height // th)
    n_tiles = tiles_x * tiles_y
    program = spec.culling("float64" if dtype == np.float64 else "float32")
    item = dtype.itemsize
    def spheres():
        sph, idx, kpad = culling.sphere_planes(ranged, dev.origin, dtype, dev.scale)
        (sph_buf, e_sph), (idx_buf, e_idx) = pool.upload(queue, sph), pool.upload(queue, idx)
        return sph_buf, e_sph, idx_buf, e_idx, kpad

    sph_buf, e_sph, idx_buf, e_idx, kpad = (
        spheres() if memo is None else
        memo.derived(("spheres", ranged, np.dtype(dtype).str, tuple(dev.origin), dev.scale),
                     spheres))
    capacity = int(min(capacity, kpad))
    # the kernels index the lists with 32-bit ints, and one buffer holds them all: a smaller
    # capacity where many tiles would pass 2^31 entries or the device's largest allocation
    # (tiles with longer lists are then shaded brute force, as any overflow)
    room = min((2**31 - 1) // n_tiles, device.max_mem_alloc_size // (4 * n_tiles)) - LIST_PAD
    if room < 1 or 16 * n_tiles >= 2**31:
        raise ValueError(f"tile: {tw}x{th} tiles make {n_tiles} tiles on this "
                         f"{dev.width}x{dev.height} image, too many; use larger tiles")
    capacity = min(capacity, room)

    def kernel(name):
        return _cl.kernel(context, program, name)

    waits = list(wait_for or []) + [e for e in (e_sph, e_idx) if e is not None]
    bounds = pool.empty(BOUNDS_STRIDE * n_tiles * item)
    valid = pool.empty(4 * n_tiles)
    events = [kernel("tile_bounds")(
        queue, n_tiles, wait_for=waits, n_tiles=n_tiles, tiles_x=tiles_x, tile_w=tw, tile_h=th,
        width=dev.width, height=dev.height, plane=dev.plane, position=planes["position"],
        ids=planes["ids"], bounds=bounds, valid=valid)]
    keep = [sph_buf, idx_buf, bounds]
    tile_lights = kernel("tile_lights")
    coarse = None
    parent = dict(par_sph=dummy, par_idx=dummy, par_count=dummy)
    parent_level = dict(par_stride=0, par_cap=0, par_x=0, ratio=0)
    common = dict(all_sph=sph_buf, all_idx=idx_buf)

    def level(**fields):   # tile_lights' scalars, one CULL_LEVEL record passed by value
        return CULL_LEVEL.pack(dtype, n_all=kpad, **fields)[0]

    if kpad > culling.TWO_LEVEL_MIN:
        ratio = max(1, culling.COARSE_PIXELS // max(tw, th))
        cx, cy = -(-tiles_x // ratio), -(-tiles_y // ratio)
        ncoarse = cx * cy
        ccap = int(min(culling.COARSE_CAPACITY, kpad))
        cstride = ncoarse * (ccap + LIST_PAD)
        cbounds = pool.empty(BOUNDS_STRIDE * ncoarse * item)
        cvalid = pool.empty(4 * ncoarse)
        ccount = pool.empty(4 * ncoarse)
        csph = pool.empty(4 * cstride * item)
        cidx = pool.empty(4 * cstride)
        e = kernel("merge_bounds")(
            queue, ncoarse, wait_for=events, n_coarse=ncoarse, coarse_x=cx, ratio=ratio,
            tiles_x=tiles_x, tiles_y=tiles_y, bounds=bounds, valid=valid,
            coarse_bounds=cbounds, coarse_valid=cvalid)
        events.append(tile_lights(
            queue, ncoarse, wait_for=[e], bounds=cbounds, valid=cvalid, **common, **parent,
            level=level(n_tiles=ncoarse, tiles_x=cx, **parent_level, capacity=ccap, compact=1,
                        out_stride=cstride),
            count=ccount, out_sph=csph, out_idx=cidx))
        parent = dict(par_sph=csph, par_idx=cidx, par_count=ccount)
        parent_level = dict(par_stride=cstride, par_cap=ccap, par_x=cx, ratio=ratio)
        coarse = (ccount, ncoarse, ccap)
        keep += [cbounds, cvalid, csph, cidx]
    counts = pool.empty(4 * n_tiles)
    lists = pool.empty(4 * n_tiles * (capacity + LIST_PAD))
    events.append(tile_lights(
        queue, n_tiles, wait_for=events[-1:], bounds=bounds, valid=valid, **common, **parent,
        level=level(n_tiles=n_tiles, tiles_x=tiles_x, **parent_level, capacity=capacity,
                    compact=0, out_stride=0),
        count=counts, out_sph=dummy, out_idx=lists))
    return culling.TileLists((tw, th), tiles_x, tiles_y, capacity, counts, lists, valid, events,
                             coarse, len(ranged), n_unranged, queue, keep)


def local_tile_lists(context, queue, dev, planes, ranged, tile, capacity, wait_for=None,
                     n_unranged=0):
    """The inputs of the gpu target's one-kernel tiled shading (kernels/phong.cl TILE_LOCAL:
    each work-group builds its tile's list in local memory): the bounding spheres uploaded,
    and pooled per-tile count and valid-pixel buffers that the shading kernel fills. Returns
    a TileLists without lists (capacity at most layout.TILE_LIST_LOCAL) with `.spheres` and
    `.n_spheres`; the shading event is appended to its events by the caller."""
    pool = _cl.buffers(context)
    tw, th = tile
    tiles_x, tiles_y = -(-dev.width // tw), -(-dev.height // th)
    n_tiles = tiles_x * tiles_y
    sph, _, kpad = culling.sphere_planes(ranged, dev.origin, planes.dtype, dev.scale)
    sph_buf, e_sph = pool.upload(queue, sph)
    counts, valid = pool.empty(4 * n_tiles), pool.empty(4 * n_tiles)
    result = culling.TileLists((tw, th), tiles_x, tiles_y, min(capacity, TILE_LIST_LOCAL),
                               counts, None, valid,
                               list(wait_for or []) + [e_sph], None, len(ranged), n_unranged,
                               queue)
    result.spheres, result.n_spheres = sph_buf, kpad
    return result
