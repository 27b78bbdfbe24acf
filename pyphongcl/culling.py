"""Tiled light culling: per-tile light lists built on the device, their statistics and a
heat map.

    img = shader.shade(dev, mats, lights, culling="auto", tile=16)   # or True / False
    stats = shader.last_culling_stats            # CullingStats of the last culled frame
    counts = shader.light_counts(dev, lights, tile=16)    # (tiles_y, tiles_x) int array
    rgb = pp.culling.heatmap(counts, 16, dev.height, dev.width)

Which lights are culled: ranged point lights and spot lights (pyphongcl.lights). Unranged point
lights and directional lights reach every pixel and are shaded by every tile, never culled.

Passes (kernels/cull.cl, run by pyphongcl/passes/tile_lists.py), all on the device, per frame:
  1. tile_bounds: per tile (tile_w x tile_h pixels) two boxes of its valid pixels' positions
     in the camera-relative frame of the uploaded planes (the nearer and the farther half of
     its distance range: a silhouette tile is not one box spanning the gap), and its number
     of valid pixels;
  2. with more than TWO_LEVEL_MIN lights: merge_bounds + tile_lights on coarse tiles of
     `ratio` x `ratio` tiles (about 64 x 64 pixels), each testing every light's bounding sphere
     and keeping a compacted copy of the survivors;
  3. tile_lights per tile over its coarse tile's survivors (or every light): the index list.
  4. the shading kernel (kernels/phong.cl with TILED) loops over its tile's list.
Overflow: a tile with more lights than the capacity keeps its true count; the shading kernel
shades it with every ranged light (brute force: slower, never wrong); an overflowed coarse
tile makes its tiles test every light. Both are counted in CullingStats.

Bounding spheres (camera-relative, float64 on the host): a point light's sphere is its range.
A spot cone of range r and outer half-angle a is bounded as in Wronski 2017 ("Cull that
cone!", bartwronski.com): for a <= 45 deg the sphere through the apex and the cap's rim,
centre r / (2 cos a) along the axis, radius r / (2 cos a); above 45 deg the sphere around the
rim circle, centre r cos a along the axis, radius r sin a. A spot without range is in every
list. Precision: radii are inflated by a relative 2e-4 plus 4e-6 of the centre's magnitude, so
float rounding in the device test never rejects a light the kernel's exact d^2 <= r^2 accepts.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pyopencl as cl
from numpy.typing import ArrayLike, DTypeLike

from ._validate import plain

if TYPE_CHECKING:   # names for the annotations only
    from typing_extensions import TypeGuard

    from .lights import RangedLights

#: fine-tile list capacity (lights per tile) when Shader(tile_capacity=None)
DEFAULT_CAPACITY = 1024
#: coarse-tile list capacity
COARSE_CAPACITY = 2048
#: coarse tiles are about this many pixels wide
COARSE_PIXELS = 64
#: below this many ranged lights the tiles test every light directly (one level)
TWO_LEVEL_MIN = 512
#: culling="auto" culls from this many ranged lights on (bench/culling.py: the culled frame
#: is faster than brute force already at 32 lights on the benchmark scenes)
AUTO_MIN_LIGHTS = 32
#: relative and absolute inflation of the culling radii (see the module docstring)
RADIUS_REL_MARGIN = 2e-4
RADIUS_ABS_MARGIN = 4e-6


def tile_shape(tile: int | Sequence[int]) -> tuple[int, int]:
    """tile: an int or (width, height) -> (tile_w, tile_h), validated."""
    def integer(v: object) -> TypeGuard[int]:
        return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))

    if integer(tile):
        tw = th = int(tile)
    elif (isinstance(tile, (tuple, list, np.ndarray)) and len(tile) == 2
          and all(integer(v) for v in tile)):
        tw, th = (int(v) for v in tile)
    else:
        raise TypeError(f"tile: expected an int or (width, height) ints, got {plain(tile)}")
    if not (1 <= tw <= 1024 and 1 <= th <= 1024):
        raise ValueError(f"tile: sizes must be in 1..1024, got {(tw, th)}")
    return tw, th


def bounding_spheres(ranged: RangedLights, origin: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(centre (K, 3) camera-relative, radius (K,)) of each ranged light's reach, float64."""
    c = ranged.position - np.asarray(origin, np.float64)
    r = ranged.range.astype(np.float64).copy()
    if np.any(ranged.is_spot):
        s = ranged.is_spot & np.isfinite(r)
        co = ranged.cos_outer[s]
        narrow = co >= np.sqrt(0.5)
        dist = np.where(narrow, r[s] / (2.0 * co), r[s] * co)
        rad = np.where(narrow, r[s] / (2.0 * co), r[s] * np.sqrt(np.maximum(1.0 - co * co, 0)))
        c[s] = c[s] + ranged.direction[s] * dist[:, None]
        r[s] = rad
    return c, r


def sphere_planes(ranged: RangedLights, origin: ArrayLike, dtype: DTypeLike,
                  scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, int]:
    """The 4 planes (cx, cy, cz, r^2 inflated) padded to a multiple of 16 with r^2 = -1, and
    the light indices; in the device frame (x - origin) * scale (scale: a power of two, see
    pyphongcl/passes/upload.py DeviceGBuffer.scale)."""
    k = len(ranged)
    kpad = max(16, -(-k // 16) * 16)
    c, r = bounding_spheres(ranged, origin)
    c, r = c * scale, r * scale
    mag = np.max(np.abs(c), axis=1, initial=0.0) if k else np.zeros(0)
    rr = (r + RADIUS_ABS_MARGIN * (mag + np.where(np.isfinite(r), r, 0))) * (1 + RADIUS_REL_MARGIN)
    sph = np.zeros((4, kpad))
    sph[3] = -1.0
    sph[:3, :k] = c.T
    sph[3, :k] = rr * rr
    idx = np.zeros(kpad, np.int32)
    idx[:k] = np.arange(k, dtype=np.int32)
    return np.ascontiguousarray(sph, dtype=dtype), idx, kpad


@dataclasses.dataclass
class CullingStats:
    """Per-tile statistics of one culled frame.

    counts: (tiles_y, tiles_x) ranged lights per tile (true counts, also past the capacity);
    valid: (tiles_y, tiles_x) valid (non-background) pixels per tile; overflow_tiles: tiles
    whose count exceeded the capacity (shaded by brute force); coarse_overflow_tiles: coarse
    tiles past their capacity; n_ranged: ranged lights in the frame; n_unranged: unranged
    lights every pixel also evaluates; shaded: (tiles_y, tiles_x) ranged lights each tile's
    pixels evaluate (its count, or every ranged light where it overflowed; merge_stats sums it
    over the launches of a frame whose lights were split)."""

    tile: tuple
    counts: np.ndarray
    valid: np.ndarray
    capacity: int
    overflow_tiles: int
    coarse_overflow_tiles: int
    n_ranged: int
    n_unranged: int
    shaded: np.ndarray = None   # type: ignore[assignment]  # __post_init__ fills it

    def __post_init__(self) -> None:
        if self.shaded is None:
            self.shaded = np.where(self.counts > self.capacity, self.n_ranged, self.counts)

    @property
    def mean_lights_per_tile(self) -> float:
        """Mean over the tiles that hold at least one valid pixel."""
        occupied = self.valid > 0
        return float(self.counts[occupied].mean()) if occupied.any() else 0.0

    @property
    def max_lights_per_tile(self) -> int:
        return int(self.counts.max(initial=0))

    @property
    def evaluations(self) -> int:
        """Light-pixel evaluations of ranged lights over valid pixels (overflowed tiles count
        every ranged light), plus the unranged lights at every valid pixel."""
        return int((self.shaded.astype(np.int64) * self.valid).sum()
                   + self.n_unranged * int(self.valid.sum()))

    def __repr__(self) -> str:
        """One line: the per-tile arrays summarised, not printed."""
        ty, tx = self.counts.shape
        tw, th = self.tile
        occupied = int(np.count_nonzero(self.valid > 0))
        return (f"CullingStats({tx}x{ty} tiles of {tw}x{th} px ({occupied} with pixels), "
                f"{self.n_ranged} ranged + {self.n_unranged} unranged lights, lights per tile "
                f"mean {self.mean_lights_per_tile:.1f} max {self.max_lights_per_tile}, "
                f"{self.overflow_tiles} overflowed tiles (capacity {self.capacity}), "
                f"{self.coarse_overflow_tiles} overflowed coarse tiles, "
                f"{self.evaluations:,} light-pixel evaluations)")


def merge_stats(parts: Sequence[CullingStats], n_unranged: int | None = None) -> CullingStats:
    """One CullingStats for a frame culled in several launches (its ranged lights split):
    counts and shaded summed per tile, overflow_tiles the tiles that overflowed in any launch;
    n_unranged: the frame's unranged lights (default: summed over the parts)."""
    if len(parts) == 1 and n_unranged is None:
        return parts[0]
    first = parts[0]
    over = np.zeros(first.counts.shape, bool)
    for p in parts:
        over |= p.counts > p.capacity
    return CullingStats(first.tile, sum(p.counts for p in parts),  # type: ignore[arg-type]
                        first.valid, first.capacity,
                        int(np.count_nonzero(over)),
                        sum(p.coarse_overflow_tiles for p in parts),
                        sum(p.n_ranged for p in parts),
                        sum(p.n_unranged for p in parts) if n_unranged is None else n_unranged,
                        sum(p.shaded for p in parts))  # type: ignore[arg-type]


def heatmap(counts: ArrayLike, tile: int | Sequence[int], height: int, width: int,
            vmax: float | None = None) -> np.ndarray:
    """An (height, width, 3) float32 RGB image of per-tile light counts: black (0 lights)
    through blue, green and yellow to white at vmax (default: the largest count). Linear RGB
    in [0, 1], ready for pp.io.write_image."""
    counts = np.asarray(counts)
    tw, th = tile_shape(tile)
    ty, tx = -(-height // th), -(-width // tw)
    if counts.shape != (ty, tx):
        raise ValueError(f"counts: expected shape {(ty, tx)} for a {height}x{width} image in "
                         f"{tw}x{th} tiles, got {counts.shape}")
    top = float(counts.max(initial=0)) if vmax is None else float(vmax)
    u = np.clip(counts / top, 0.0, 1.0) if top > 0 else np.zeros(counts.shape)
    stops = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    colours = np.array([(0, 0, 0), (0.1, 0.2, 0.9), (0.1, 0.8, 0.3), (1.0, 0.9, 0.1),
                        (1, 1, 1)], np.float64)
    rgb = np.stack([np.interp(u, stops, colours[:, c]) for c in range(3)], axis=-1)
    img = np.repeat(np.repeat(rgb, th, axis=0), tw, axis=1)[:height, :width]
    return np.ascontiguousarray(img, dtype=np.float32)


class TileLists:
    """Device buffers of one frame's culling: per-tile counts and index lists (and the
    intermediate bounds), with the events of the passes."""

    queue: cl.CommandQueue   # every caller passes one (stats reads the counts back with it)

    def __init__(self, tile: tuple[int, int], tiles_x: int, tiles_y: int, capacity: int,
                 counts: cl.Buffer, lists: cl.Buffer, valid: cl.Buffer,
                 events: Sequence[cl.Event], coarse: tuple[cl.Buffer, int, int] | None = None,
                 n_ranged: int = 0, n_unranged: int = 0, queue: cl.CommandQueue | None = None,
                 keep: Iterable[Any] = ()) -> None:
        self.tile, self.tiles_x, self.tiles_y = tile, tiles_x, tiles_y
        self.keep = list(keep)   # pooled intermediates, alive as long as the lists
        self.capacity, self.counts, self.lists, self.valid = capacity, counts, lists, valid
        self.events, self.coarse = events, coarse
        self.n_ranged, self.n_unranged = n_ranged, n_unranged
        self.queue = queue   # type: ignore[assignment]  # the class's `queue` says why

    def stats(self) -> CullingStats:
        """Read the counts back (blocking) as CullingStats."""
        n = self.tiles_x * self.tiles_y
        counts = np.empty(n, np.int32)
        valid = np.empty(n, np.int32)
        cl.enqueue_copy(self.queue, counts, self.counts, wait_for=self.events, is_blocking=True)
        cl.enqueue_copy(self.queue, valid, self.valid, wait_for=self.events, is_blocking=True)
        coarse_over = 0
        if self.coarse is not None:
            cbuf, ncoarse, ccap = self.coarse
            cc = np.empty(ncoarse, np.int32)
            cl.enqueue_copy(self.queue, cc, cbuf, wait_for=self.events, is_blocking=True)
            coarse_over = int(np.count_nonzero(cc > ccap))
        shape = (self.tiles_y, self.tiles_x)
        return CullingStats(self.tile, counts.reshape(shape), valid.reshape(shape),
                            self.capacity, int(np.count_nonzero(counts > self.capacity)),
                            coarse_over, self.n_ranged, self.n_unranged)
