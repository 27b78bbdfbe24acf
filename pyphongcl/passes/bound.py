"""The error bound computed with the frame, and precision="auto" re-shading only the tiles that
need it (issue 22).

    planes = BoundPlanes(context, dev, tile, image_buf, offset)   # the plane after the image
    shading.enqueue(..., variant=with_bound(v), out=image_buf)    # kernels/bound.h
    event = planes.reduce(queue, [event])           # kernels/bound.cl: per tile and frame max
    planes.get(), planes.tile_maxima(), planes.frame_max()             # blocking reads

The shading kernel's ERROR_BOUND build (Variant.error_bound) writes every pixel's bound of
|image - float64 reference| in any channel, from the terms that pixel sums (kernels/bound.h);
it is a guarantee with the figures every kernel test asserts (pyphongcl/precision.py).

Auto (`escalate`): the frame is shaded in the cheapest mode with its bound; the tiles whose bound
exceeds the tolerance are shaded again, in place, in the next mode (float32, then float64): a
GROUP_LIST build shades only the work-groups that cover those tiles (the gpu target's tiled
build: those tiles' work-groups), writing the image and the bound there. A float64 pass over a
float32 image stores float32 (output "float32", kernels/output.h) from the float64 planes
(DeviceGBuffer.planes(np.float64), made once). The frame's bound is then the max over tiles.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pyopencl as cl

from .. import _cl, spec
from .. import precision as precision_mod


class BoundPlanes:
    """The bound plane of a frame (dev.plane float32 values, pixel y * width + x, at byte
    `offset` of the image buffer `buffer`, after the image) and its reduction to tiles of
    `tile` = (tile_w, tile_h) pixels and to the frame."""

    def __init__(self, context, dev, tile, buffer, offset):
        self.context, self.height, self.width = context, dev.height, dev.width
        self.tile = (int(tile[0]), int(tile[1]))
        self.tiles_x = -(-dev.width // self.tile[0])
        self.tiles_y = -(-dev.height // self.tile[1])
        pool = _cl.buffers(context)
        self.buffer, self.offset = buffer, int(offset)
        self.tiles = pool.empty(4 * self.tiles_x * self.tiles_y)
        self.frame = pool.empty(4)
        self.event = None

    def reduce(self, queue, wait_for=None):
        """Enqueue the per-tile and frame maxima of the plane; returns the event."""
        n = self.tiles_x * self.tiles_y
        zero = cl.enqueue_fill_buffer(queue, self.frame, np.int32(0), 0, 4, wait_for=wait_for)
        kernel = _cl.kernel(self.context, spec.bound_reduce(), "tile_max")
        self.event = kernel(queue, n, wait_for=[zero], image=self.buffer,
                            offset=self.offset // 4, width=self.width,
                            height=self.height, tile_w=self.tile[0], tile_h=self.tile[1],
                            tiles_x=self.tiles_x, n_tiles=n, tile_max=self.tiles,
                            frame_max=self.frame)
        return self.event

    def _read(self, queue, buf, shape):
        out = np.empty(shape, np.float32)
        cl.enqueue_copy(queue, out, buf, wait_for=[self.event] if self.event else None,
                        is_blocking=True)
        return out

    def get(self, queue):
        """The (H, W) float32 per-pixel bound (blocking)."""
        flat = np.empty(self.height * self.width, np.float32)
        cl.enqueue_copy(queue, flat, self.buffer, src_offset=self.offset,
                        wait_for=[self.event] if self.event else None, is_blocking=True)
        return flat.reshape(self.height, self.width)

    def tile_maxima(self, queue):
        """(tiles_y, tiles_x) float32: each tile's largest pixel bound (blocking)."""
        return self._read(queue, self.tiles, (self.tiles_y, self.tiles_x))

    def frame_max(self, queue):
        """The frame's largest pixel bound (blocking)."""
        return float(self._read(queue, self.frame, (1,))[0])


def with_bound(variant, groups=False, output=None):
    """`variant` with the ERROR_BOUND build (and, for re-shading, a group list and an output
    format)."""
    fields = dict(error_bound=True, group_list=bool(groups))
    if output is not None:
        fields["output"] = output
    return dataclasses.replace(variant, **fields).canonical()


def groups_of_tiles(tiles, tiles_x, tile, width, height, lanes, tile_local):
    """int32 work-group indices that cover the tiles `tiles` (flat indices, row-major over
    tiles_x columns): the tiles themselves for a one-work-group-per-tile build, else the
    groups of `lanes` consecutive pixels that hold any of their pixels."""
    tiles = np.asarray(tiles, np.int64)
    if tile_local:
        return tiles.astype(np.int32)
    tw, th = tile
    tx, ty = tiles % tiles_x, tiles // tiles_x
    rows = ty[:, None] * th + np.arange(th)[None, :]           # (tiles, th)
    ok = rows < height
    x0 = (tx * tw)[:, None]
    x1 = np.minimum((tx + 1) * tw, width)[:, None]
    first = (rows * width + x0) // lanes
    last = (rows * width + x1 - 1) // lanes
    first, last = first[ok], last[ok]
    span = int((last - first).max(initial=0)) + 1
    g = first[:, None] + np.arange(span)[None, :]
    return np.unique(g[g <= last[:, None]]).astype(np.int32)


def next_modes(first, shader):
    """The modes after `first` in precision.BY_COST that `shader` runs."""
    order = precision_mod.BY_COST
    return [m for m in order[order.index(first) + 1:] if m != "float64" or shader.has_fp64]


def describe(first, passes):
    """last_precision's text: 'fast', or 'fast+float64 on 3% of tiles' ('passes' are
    (mode, fraction of tiles) re-shaded)."""
    text = first
    for mode, frac in passes:
        pct = 100.0 * frac
        text += f"+{mode} on {pct:.2g}% of tiles" if pct < 10 else f"+{mode} on {pct:.0f}% of tiles"
    return text
