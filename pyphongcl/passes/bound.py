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

Auto (passes/plan.py `_escalate`): the frame is shaded in the cheapest mode with its bound; the
tiles whose bound exceeds the tolerance are shaded again, in place, in the next mode (float32,
then float64), writing the image and the bound there. A SELECT_TILES build shades only the
work-items (the gpu target's tiled build: work-groups) in a tile whose maximum is above the
tolerance (select_bits), so the passes need no host read between them:
  region 0   the first launch's maxima     float32 pass: the tiles above in 0, raises 1
  region 1   the float32 pass's            float64 pass: the tiles above in 1, raises 2
  region 2   the float64 pass's
(a tile the float32 pass did not re-shade is above in merge(0, 1) exactly where it is in 1).
Every pass is enqueued at once where its planes are on the device already (the float32 ones
always; the float64 ones once a frame of this G-buffer needed them: making them costs more than
a frame); otherwise the host reads the maxima first and makes them only if a tile needs them.
A float64 pass over a float32 image stores float32 (output "float32", kernels/output.h). The
host then reads the regions once and merges them (merge); the frame's bound is the max over
tiles.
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

    @property
    def n_tiles(self):
        return self.tiles_x * self.tiles_y

    def zero(self, queue, wait_for=None):
        """Enqueue zeroing every region of tile maxima (shading.TILE_REGIONS, before the
        frame's first launch); returns the event."""
        return cl.enqueue_fill_buffer(queue, self.buffer, np.int32(0), self.tiles_offset,
                                      4 * self.n_tiles * shading.TILE_REGIONS,
                                      wait_for=wait_for)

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

    def tile_maxima(self, queue, region=0, regions=1):
        """(tiles_y, tiles_x) float32: each tile's largest pixel bound in region `region` (0:
        the frame's launches'); regions=k: (k, tiles_y, tiles_x), k regions from there in
        one read (blocking)."""
        shape = (self.tiles_y, self.tiles_x) if regions == 1 else (regions, self.tiles_y,
                                                                   self.tiles_x)
        out = np.empty(shape, np.float32)
        cl.enqueue_copy(queue, out, self.buffer,
                        src_offset=self.tiles_offset + 4 * self.n_tiles * region,
                        wait_for=[self.event] if self.event else None, is_blocking=True)
        return out

    def frame_max(self, queue):
        """The frame's largest pixel bound (blocking)."""
        return float(self.tile_maxima(queue).max(initial=0.0))


def with_bound(variant, select=False, output=None):
    """`variant` with the ERROR_BOUND build (and, for re-shading, the selection of the tiles
    above the tolerance and an output format)."""
    fields = dict(error_bound=True, select_tiles=bool(select))
    if output is not None:
        fields["output"] = output
    return dataclasses.replace(variant, **fields).canonical()


def select_bits(tolerance):
    """SELECT_TILES's threshold: the int bits of the largest float32 <= `tolerance`, so that
    the kernel re-shades every tile whose float32 maximum exceeds `tolerance` (and the host,
    comparing the same bits, knows which it did)."""
    t = np.float32(tolerance)
    if float(t) > tolerance:
        t = np.nextafter(t, np.float32(0))
    return int(np.array(t, np.float32).view(np.int32))


def merge(tiles, again, over):
    """The tile maxima after a re-shading pass: `again` (the pass's) where `over` (the tiles
    it re-shaded: those before it, `tiles`, above the tolerance), else the larger of the two
    (a work-item of a re-shaded tile may have covered some of its pixels)."""
    return np.where(over, again, np.maximum(tiles, again))


def select_range(over, tiles_x, tile, width, height, lanes, tile_local):
    """(first, count): the work-items of `lanes` pixels (tile_local: the tiles) that cover
    the rows of tiles holding every tile of `over` (a flat bool per tile, some True): a
    SELECT_TILES launch over them misses none of its tiles."""
    hit = np.flatnonzero(over)
    row0, row1 = int(hit[0]) // tiles_x, int(hit[-1]) // tiles_x + 1   # rows of tiles
    if tile_local:
        return row0 * tiles_x, (row1 - row0) * tiles_x
    first = row0 * tile[1] * width // lanes
    end = -(-min(row1 * tile[1], height) * width // lanes)
    return first, end - first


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
