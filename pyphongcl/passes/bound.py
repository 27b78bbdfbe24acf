"""The error bound computed with the frame, and precision="auto" re-shading only the tiles that
need it (issue 22).

    planes = BoundPlanes(dev, tile, image_buf, offset)   # after the image: plane, tile maxima
    event = planes.zero(queue, waits)                     # before the frame's first launch
    shading.enqueue(..., variant=with_bound(v), out=image_buf, wait_for=[event])
    planes.get(), planes.tile_maxima(), planes.frame_max()   # blocking reads

The shading kernel's ERROR_BOUND build (Variant.error_bound) writes every pixel's bound of
|image - float64 reference| in any channel, from the terms that pixel sums (kernels/bound.h);
it is a guarantee with the figures every kernel test asserts (pyphongcl/precision.py). The
same launch raises the maxima of the tiles (kernels/phong.cl raise_tile_maxima), so reading
a frame's bound costs a read of one int per tile, no pass of its own.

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

from .. import precision as precision_mod
from . import shading


class BoundPlanes:
    """The bound plane of a frame (dev.plane float32 values, pixel y * width + x, at byte
    `offset` of the image buffer `buffer`, after the image), then its maxima over tiles of
    `tile` = (tile_w, tile_h) pixels (tiles_y x tiles_x int32 bits of non-negative floats,
    row-major), which the shading kernel raises."""

    def __init__(self, dev, tile, buffer, offset):
        self.height, self.width = dev.height, dev.width
        self.tile = (int(tile[0]), int(tile[1]))
        self.tiles_x, self.tiles_y = shading.tiles_of(dev, self.tile)
        self.buffer, self.offset = buffer, int(offset)
        self.tiles_offset = self.offset + 4 * dev.plane
        self.event = None

    def zero(self, queue, wait_for=None):
        """Enqueue zeroing the tile maxima (before a shading launch that raises them, the
        frame's first or a re-shading pass); returns the event."""
        return cl.enqueue_fill_buffer(queue, self.buffer, np.int32(0), self.tiles_offset,
                                      4 * self.tiles_x * self.tiles_y, wait_for=wait_for)

    def done(self, event):
        """The event after which the plane and the maxima hold the frame's (its last launch)."""
        self.event = event

    def get(self, queue):
        """The (H, W) float32 per-pixel bound (blocking)."""
        flat = np.empty(self.height * self.width, np.float32)
        cl.enqueue_copy(queue, flat, self.buffer, src_offset=self.offset,
                        wait_for=[self.event] if self.event else None, is_blocking=True)
        return flat.reshape(self.height, self.width)

    def get_with_image(self, image, out_dtype=None):
        """(the (H, W, 3) image as image.get(out_dtype=out_dtype) returns it, the (H, W)
        bound): one blocking read of both (one buffer; two reads cost a second wait, ~1% of a
        480x300 frame)."""
        npix = self.height * self.width
        host = np.empty(self.offset + 4 * npix, np.uint8)
        waits = [e for e in (image.event, self.event) if e is not None]
        cl.enqueue_copy(image.queue, host, self.buffer, wait_for=waits, is_blocking=True)
        img = host[:npix * 3 * image.dtype.itemsize].view(image.dtype)
        bound = host[self.offset:].view(np.float32)
        dt = image.dtype if out_dtype is None else shading.check_out_dtype(out_dtype)
        with np.errstate(over="ignore"):
            img = img.reshape(self.height, self.width, 3).astype(dt, copy=False)
        return img, bound.reshape(self.height, self.width)

    def tile_maxima(self, queue):
        """(tiles_y, tiles_x) float32: each tile's largest pixel bound (blocking)."""
        out = np.empty((self.tiles_y, self.tiles_x), np.float32)
        cl.enqueue_copy(queue, out, self.buffer, src_offset=self.tiles_offset,
                        wait_for=[self.event] if self.event else None, is_blocking=True)
        return out

    def frame_max(self, queue):
        """The frame's largest pixel bound (blocking)."""
        return float(self.tile_maxima(queue).max(initial=0.0))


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
    # the union of the ranges [first, last]: +1 at each start, -1 after each end, summed
    n = int(last.max(initial=-1)) + 2
    cover = np.cumsum(np.bincount(first, minlength=n) - np.bincount(last + 1, minlength=n))
    return np.flatnonzero(cover[:-1] > 0).astype(np.int32)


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
