"""Shading pass: materials and lights packed by name (pyphongcl/layout.py), the canonical
variant they need, and the launch of kernels/phong.cl over a DeviceGBuffer.

    inputs = scene_inputs(dev, planes, materials, lights, model)
    variant = choose_variant(dev, planes, inputs, model, precision, energy_conserving, ...)
    event, keep = enqueue(context, queue, dev, planes, inputs, variant, ia, bg, out, lists, ...)
    parts = split(inputs, max_lights, const_bytes)     # a frame too big for one launch
    event = enqueue_encode(context, queue, dev, variant, image, out, [event])   # split + 8-bit

Output formats (Variant.output, kernels/output.h): "float" (the precision's real type),
"half" (float16), "srgb8" and "linear8" (uint8), stored by the shading kernel itself; a frame
split across launches sums in a float image and is encoded at the end by kernels/encode.cl.

Per frame this uploads only what is small and may change, into pooled buffers (pyphongcl/
_cl.py): the kernel's two tables (layout.py: `lights`, the unranged point and directional
lights; `scene`, the material table, the ranged lights and the shadowed lights) and its one
SHADE_UNIFORMS record; with a FrameMemo (passes/memo.py, the Shader's) nothing when they are
those of the frame before.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Iterable, Sequence
from typing import Any, Optional, Protocol, cast

import numpy as np
import pyopencl as cl
from numpy.typing import DTypeLike, NDArray

from .. import _cl
from ..layout import (DIR_LIGHTS, MATERIAL, PIXEL_BITS, POINT_LIGHTS, RANGED_LIGHTS,
                      SHADE_UNIFORMS, SRC_CONST, SRC_PIXEL, SRC_TABLE)
from ..lights import FALLOFFS, RangedLights, collect_lights, split_shadowed
from ..materials import collect_materials, material_table
from ..variants import HIGH_N_MIN, OUTPUTS, Variant, encode_spec

#: most lights one launch of the shading kernel loops over (Shader(max_lights_per_launch=)):
#: more are split across launches that add into the image. Some implementations stop long
#: loops (Mesa rusticl after 65,535 iterations) and desktop GPUs have display watchdogs.
MAX_LIGHTS_PER_LAUNCH = 16384
#: point lights farther than this from the camera-relative origin are shaded as directional
#: lights: float32 |L|^2 would overflow near 1.8e19; at 2^60 (1.2e18) the direction across a
#: scene of extent E changes by E / 1.2e18 radians, far below float32 resolution for E < 1e10.
FAR_LIGHT = 2.0 ** 60


@dataclasses.dataclass(frozen=True)
class ShadingInputs:
    """What one frame shades with, in float64 on the host: the material table (layout
    MATERIAL), unranged point lights (world positions, intensities), directional lights
    (to-light unit vectors, intensities) and the ranged lights; zero-intensity lights dropped,
    far point lights moved to the directional set."""

    table: np.ndarray
    point_position: np.ndarray
    point_intensity: np.ndarray
    dir_to_light: np.ndarray
    dir_intensity: np.ndarray
    ranged: RangedLights
    #: light sets with shadow maps (pyphongcl.shadows): shaded in their own loop
    #: (kernels/shadow.h), never merged into the arrays above
    shadowed: tuple = ()

    @property
    def n_unranged(self):
        return len(self.point_position) + len(self.dir_to_light)


def scene_inputs(dev, planes, materials, lights, model, need_table=True):
    """ShadingInputs for shading `dev` (its `planes`) with `materials` and `lights`."""
    lights, shadowed = split_shadowed(lights)
    (pp, pi), (dl, di), rl = collect_lights(lights, ranged=True)
    # a light with zero intensity adds nothing: leave it out of the loop
    rl = rl.select(rl.intensity.max(axis=1, initial=0.0) > 0)
    table = None
    if need_table:
        mats = collect_materials(materials)
        if len(dev.pixel_channels) < len(PIXEL_BITS):   # some channel is read from the table
            if materials is not None and not mats:
                raise ValueError("materials: an empty list, but the G-buffer's pixels read "
                                 "their material from it; pass None for the default "
                                 "material (pp.Material())")
            if materials is not None and dev.has_ids and planes.max_id >= max(len(mats), 1):
                raise ValueError(f"materials: {len(mats)} material(s) given, but material_id "
                                 f"goes up to {planes.max_id}")
        table = material_table(mats[: planes.max_id + 1] if mats else mats, model)
    keep = pi.max(axis=1, initial=0.0) > 0
    pp, pi = pp[keep], pi[keep]
    keep = di.max(axis=1, initial=0.0) > 0
    dl, di = dl[keep], di[keep]
    # far point lights become directional (FAR_LIGHT), in the device frame
    rel = dev.to_frame(pp)
    dist = np.linalg.norm(rel, axis=1)
    far = dist > FAR_LIGHT
    if np.any(far):
        dl = np.concatenate([dl, rel[far] / dist[far, None]])
        di = np.concatenate([di, pi[far]])
        pp, pi = pp[~far], pi[~far]
    # table is None only with need_table=False, whose callers read no table (the field stays
    # typed as the array the readers of a table get)
    return ShadingInputs(cast(np.ndarray, table), pp, pi, dl, di, rl, tuple(shadowed))


def choose_variant(dev, planes, inputs, model, precision, energy_conserving, light_block,
                   tiled, target="cpu", correct_div_sqrt=False):
    """The canonical Variant of kernels/phong.cl that this frame needs."""
    table, ranged = inputs.table, inputs.ranged

    def source(channel, rows):
        if channel in dev.pixel_channels:
            return SRC_PIXEL
        vals = table[rows]
        return SRC_CONST if np.all(vals == vals[:, :1]) else SRC_TABLE

    def present(channel, rows):
        if channel in dev.pixel_channels:
            return planes.positive.get(channel, True)
        return bool(np.any(table[rows] > 0))

    n_rows = MATERIAL.rows("n")
    n_src = source("shininess", n_rows)
    n_max = max_shininess(dev, planes, table)
    shininess_int = None
    if n_src == SRC_CONST and float(table[n_rows][0, 0]).is_integer():
        shininess_int = int(table[n_rows][0, 0])
    return Variant(
        precision=precision, model=model, target=target, correct_div_sqrt=correct_div_sqrt,
        has_point=len(inputs.point_intensity) > 0, has_directional=len(inputs.dir_intensity) > 0,
        has_diffuse=present("diffuse", MATERIAL.rows("kd")),
        has_specular=present("specular", MATERIAL.rows("ks")),
        ka_src=source("ambient", MATERIAL.rows("ka")), kd_src=source("diffuse", MATERIAL.rows("kd")),
        ks_src=source("specular", MATERIAL.rows("ks")), n_src=n_src,
        shininess_int=shininess_int, ambient_per_pixel=dev.ambient_per_pixel,
        has_background=planes.has_background, view_per_pixel=dev.view_per_pixel,
        energy_conserving=bool(energy_conserving),
        light_block=light_block, has_ranged=len(ranged) > 0,
        range_linear=bool(np.any(ranged.kind == FALLOFFS.index("linear"))),
        range_invsq=bool(np.any(ranged.kind == FALLOFFS.index("inverse-square"))),
        has_spot=bool(np.any(ranged.is_spot)), tiled=bool(tiled),
        high_n=bool(n_max > HIGH_N_MIN[precision]), view_zero=planes.zero_view,
        pixel_planes=sum(PIXEL_BITS[c] for c in dev.pixel_channels),
        has_shadows=bool(inputs.shadowed)).canonical()


def max_shininess(dev, planes, table):
    """The largest exponent n any valid pixel can read: the table's (all of it is used: it is
    cut to the largest id) or the per-pixel plane's (its upload check's maximum; inf where
    not known)."""
    if "shininess" in dev.pixel_channels:
        top = planes.maximum.get("shininess") if planes.maximum is not None else None
        return float("inf") if top is None else top
    return float(np.max(table[MATERIAL.rows("n")]))


def pack_ranged(rl, dev):
    """The RANGED_LIGHTS rows (layout.py) of `rl` in the device frame of `dev`, float64:
    positions (x - origin) * s and lengths times s (s = dev.scale, a power of two); the
    inverse-square factor 1/d^2, computed there from scaled lengths, is s^-2 times the world
    one, so those lights' intensities are multiplied by s^2 (exact)."""
    lin = rl.kind == FALLOFFS.index("linear")
    inv = rl.kind == FALLOFFS.index("inverse-square")
    s = dev.scale
    r = rl.range * s
    span = np.where(lin, r - rl.falloff_start * s, 1.0)
    with np.errstate(over="ignore"):
        r2 = r * r                                     # inf for an unbounded spot
        dmin2 = np.where(inv, (rl.min_distance * s) ** 2, 1.0)
        return RANGED_LIGHTS.pack(
            len(rl), pos=dev.to_frame(rl.position),
            intensity=rl.intensity * np.where(inv, s * s, 1.0)[:, None], r2=r2,
            lin_a=np.where(lin, 1.0 / span, 0.0), lin_b=np.where(lin, r / span, 1.0),
            inv_r4=np.where(inv, 1.0 / np.where(inv, r2 * r2, 1.0), 0.0), invsq=inv,
            inv_dmin2=np.where(inv, 1.0 / dmin2, 1.0), dmin2=np.where(inv, dmin2, 0.0),
            axis=rl.direction, cos_outer=rl.cos_outer, spot_scale=rl.spot_scale)


def _host(arr, real):
    """`arr` as a contiguous array of the device type `real`."""
    with np.errstate(over="ignore"):
        # inf is meant where it occurs: r^2 of an unbounded spot, 1/r^4 of a tiny range
        return np.ascontiguousarray(arr, dtype=real)


def check_output(output):
    """`output` if it is one of OUTPUTS, else a ValueError naming it."""
    if not isinstance(output, str) or output not in OUTPUTS:
        raise ValueError(f"output: expected one of {OUTPUTS}, got {output!r}")
    return output


def output_dtype(output, real):
    """Host dtype of an image in format `output` shaded with the device type `real`."""
    return np.dtype({"float": real, "half": np.float16, "srgb8": np.uint8,
                     "linear8": np.uint8}[check_output(output)])


def image_bytes(dev, dtype):
    """Bytes of the (plane, 3) interleaved image of `dev` in `dtype`."""
    return dev.plane * 3 * np.dtype(dtype).itemsize


def tiles_of(dev, tile):
    """(tiles_x, tiles_y): tiles of `tile` = (tile_w, tile_h) pixels over `dev`'s image."""
    return -(-dev.width // int(tile[0])), -(-dev.height // int(tile[1]))


#: regions of tile maxima after the bound plane, all zeroed before a frame: its launches
#: raise region 0; "auto"'s re-shading passes (SELECT_TILES) raise regions 1 and 2
TILE_REGIONS = 3


@dataclasses.dataclass(frozen=True)
class Selection:
    """A SELECT_TILES launch (kernels/phong.cl tiles_over): `above`, the tolerance as the int
    bits of a float32 (passes/bound.py select_bits); `region`, the tile maxima it selects by
    (the region the pass before raised); `items`, the (first, count) work-items (TILE_LOCAL:
    tiles) launched, None for all."""
    above: int
    region: int = 0
    items: Optional[tuple[int, int]] = None


def bound_bytes(dev, tile):
    """Bytes that follow an ERROR_BOUND frame's image: the float32 bound plane, then
    TILE_REGIONS regions of the int32 bits of its tile maxima (kernels/phong.cl
    raise_tile_maxima)."""
    tiles_x, tiles_y = tiles_of(dev, tile)
    return 4 * dev.plane + 4 * TILE_REGIONS * tiles_x * tiles_y


def split(inputs, max_lights, const_bytes=None, itemsize=4):
    """`inputs` cut into ShadingInputs of at most `max_lights` lights each (point lights first,
    then ranged, then directional), in order; with `const_bytes` also at most that many bytes
    of packed point + directional lights per part (the gpu target reads them from __constant
    memory). One part (inputs itself) when everything fits. Every light is in exactly one
    part: nothing is dropped."""
    n_p, n_r, n_d = (len(inputs.point_position), len(inputs.ranged), len(inputs.dir_to_light))
    const_lights = (max(1, const_bytes // (POINT_LIGHTS.size * itemsize))
                    if const_bytes is not None else n_p + n_d + 1)
    if n_p + n_r + n_d <= max_lights and n_p + n_d <= const_lights:
        return [inputs]
    parts, p, r, d = [], 0, 0, 0
    while p < n_p or r < n_r or d < n_d:
        room, const_room = max_lights, const_lights
        p1 = min(n_p, p + min(room, const_room))
        room, const_room = room - (p1 - p), const_room - (p1 - p)
        r1 = min(n_r, r + room)
        room -= r1 - r
        d1 = min(n_d, d + min(room, const_room))
        parts.append(ShadingInputs(inputs.table, inputs.point_position[p:p1],
                                   inputs.point_intensity[p:p1], inputs.dir_to_light[d:d1],
                                   inputs.dir_intensity[d:d1],
                                   inputs.ranged.select(slice(r, r1))))
        p, r, d = p1, r1, d1
    if parts and inputs.shadowed:   # the shadowed lights (a few) go with the first launch
        parts[0] = dataclasses.replace(parts[0], shadowed=inputs.shadowed)
    return parts


def enqueue(context, queue, dev, planes, inputs, variant, ambient, background, out,
            tile_lists=None, tile=(16, 16), wait_for=None, accumulate=False, memo=None,
            tile_region=0, select=None):
    """Enqueue kernels/phong.cl into the buffer `out`; returns (event, per-frame buffers that
    must stay alive until the event completes). accumulate: add these lights' light to `out`
    (a later part of a frame split by `split`) instead of writing the whole colour; only for
    variant.output "float" (an encoded store cannot be added to). memo: a FrameMemo
    (passes/memo.py) that keeps the packed lights and table of these inputs across frames.
    With variant.error_bound `out` holds the float32 bound plane after the image
    (bound_bytes). tile_region: the region of tile maxima (0 .. TILE_REGIONS - 1) the
    ERROR_BOUND build raises; select: the SELECT_TILES build's Selection."""
    if accumulate and variant.output != "float":
        raise ValueError(f"accumulate: a {variant.output!r} image cannot be added to; shade "
                         "split frames in float and encode them (enqueue_encode)")
    real = planes.dtype
    pool, dummy = _cl.buffers(context), _cl.dummy(context)
    waits = list(wait_for or [])
    keep = []

    def upload(arr):
        if arr.size == 0:
            return dummy
        host = _host(arr, real)
        buf, evt = pool.upload(queue, host)   # a fresh (pooled) buffer: nothing to wait for
        keep.append(buf)
        waits.append(evt)
        return buf

    def kept(name, count, make, values=()):
        """upload(make()) of a (rows, count) array of these inputs (and of `values`, floats
        it is made from besides them); with a memo, the buffer of an earlier frame with the
        same inputs and values (make() is then not called)."""
        if count == 0:
            return dummy
        if memo is None:
            return upload(make())
        buf, evt = memo.upload(context, queue, (name, inputs, np.dtype(real).str, values),
                               lambda: _host(make(), real))
        keep.append(buf)
        waits.append(evt)
        return buf

    n_point, n_dir, n_ranged = (len(inputs.point_position), len(inputs.dir_to_light),
                                len(inputs.ranged))
    n_materials = inputs.table.shape[1]

    def unranged():   # the `lights` table (layout.py): point rows, then directional rows
        return np.concatenate([
            POINT_LIGHTS.pack(n_point, pos=dev.to_frame(inputs.point_position),
                              intensity=inputs.point_intensity).ravel(),
            DIR_LIGHTS.pack(n_dir, dir=inputs.dir_to_light, intensity=inputs.dir_intensity).ravel()])

    def scene(*shadow_tables):   # the `scene` table (layout.py): materials, ranged, shadowed
        parts = [inputs.table, pack_ranged(inputs.ranged, dev)] if n_ranged else [inputs.table]
        return np.concatenate([np.asarray(t, np.float64).ravel()
                               for t in parts + list(shadow_tables)])

    shadow = shadow_tables(context, queue, dev, inputs, variant, keep, waits)
    if shadow is None:
        n_shadow = n_faces = 0
        faces_i = depth = dummy
        scene_buf = kept("scene", 1, scene)
    else:
        rows, faces, faces_i, depth = shadow
        n_shadow, n_faces = rows.shape[1], faces.shape[1]
        scene_buf = upload(scene(rows, faces))
    tiled = tile_lists is not None
    local_tiles = tiled and variant.tile_local
    n_groups = dev.plane // variant.lanes
    tiles_x, tiles_y = tiles_of(dev, tile)
    uniforms = SHADE_UNIFORMS.pack(
        real, n_groups=n_groups, plane=dev.plane, width=dev.width, height=dev.height,
        npix=dev.npix, n_materials=n_materials, n_point=n_point, n_dir=n_dir,
        n_ranged=n_ranged, n_shadow=n_shadow, n_shadow_faces=n_faces, tile_w=tile[0],
        tile_h=tile[1], tiles_x=tiles_x,
        tile_capacity=tile_lists.capacity if tiled else 0,
        n_spheres=tile_lists.n_spheres if local_tiles else 0,
        accumulate=int(bool(accumulate)),
        tile_region=int(tile_region) * tiles_x * tiles_y,
        select_above=select.above if select else 0,
        select_region=select.region * tiles_x * tiles_y if select else 0,
        select_first=select.items[0] if select and select.items else 0,
        ambient=ambient, background=background,
        camera=dev.camera_relative)
    # kept by value: with the memo, a frame like the last one uploads nothing (a blocking
    # upload would also wait here for the culling passes enqueued before)
    if memo is None:
        uniform_buf, evt = pool.upload(queue, uniforms)
    else:
        uniform_buf, evt = memo.upload(
            context, queue, ("uniforms", inputs, tuple(uniforms.view(np.uint8).tolist())),
            lambda: uniforms)
    keep.append(uniform_buf)
    waits.append(evt)
    args = dict(
        uniforms=uniform_buf, position=planes["position"], normal=planes["normal"],
        view=planes.get("view", dummy), material_id=planes["ids"],
        pixel_material=planes.get("pixel_material", dummy),
        ambient_light=planes.get("ambient_light", dummy), out=out,
        lights=kept("lights", n_point + n_dir, unranged), scene=scene_buf,
        tile_count=dummy, tile_list=dummy, spheres=dummy, tile_valid=dummy,
        shadow_faces_i=faces_i, shadow_depth=depth)
    kernel = _cl.kernel(context, variant.spec(), "shade")
    items = select.items if select else None
    work_items, local = n_groups if items is None else items[1], None
    if local_tiles:
        # one work-group per tile, one work-item per pixel of the tile
        local = tile[0] * tile[1]
        work_items = (tile_lists.tiles_x * tile_lists.tiles_y if items is None
                      else items[1]) * local
        args.update(tile_count=tile_lists.counts, spheres=tile_lists.spheres,
                    tile_valid=tile_lists.valid)
        waits += tile_lists.events
    elif tiled:
        args.update(tile_count=tile_lists.counts, tile_list=tile_lists.lists)
        waits += tile_lists.events[-1:]
    event = kernel(queue, work_items, wait_for=[w for w in waits if w is not None],
                   local=local, **args)
    if tile_lists is not None and variant.tile_local:
        tile_lists.events.append(event)   # the counts are written by this kernel
    return event, keep


def enqueue_encode(context, queue, dev, variant, image, out, wait_for=None):
    """Enqueue kernels/encode.cl: the float image buffer `image` (dev.plane pixels of the
    precision's real type, interleaved rgb) into `out` in variant.output; returns the event."""
    if variant.output == "float":
        raise ValueError("output: 'float' needs no encoding")
    kernel = _cl.kernel(context, encode_spec(variant.precision, variant.target,
                                             variant.output), "encode")
    n_groups = dev.plane // variant.lanes
    return kernel(queue, n_groups, wait_for=wait_for, n_groups=n_groups, image=image, out=out)


def bound_inputs(inputs):
    """`inputs` with its shadowed lights counted as unshadowed ones (visibility <= 1): the
    lights the a-priori error bound (pyphongcl/precision.py scene_maxima) must cover."""
    if not inputs.shadowed:
        return inputs
    (pp, pi), (dl, di), rl = collect_lights([s.with_shadow_maps(None) for s in inputs.shadowed],
                                            ranged=True)
    merged = RangedLights(*(np.concatenate([getattr(inputs.ranged, f.name), getattr(rl, f.name)])
                            for f in dataclasses.fields(RangedLights)))
    return dataclasses.replace(
        inputs, point_position=np.concatenate([inputs.point_position, pp]),
        point_intensity=np.concatenate([inputs.point_intensity, pi]),
        dir_to_light=np.concatenate([inputs.dir_to_light, dl]),
        dir_intensity=np.concatenate([inputs.dir_intensity, di]), ranged=merged, shadowed=())


def shadow_tables(context, queue, dev, inputs, variant, keep, waits):
    """The shadowed loop's tables (kernels/shadow.h): (SHADOW_LIGHTS rows, SHADOW_FACES rows,
    the faces' first-texel buffer, the depth buffer), or None where the frame (or this launch
    of it) has no shadowed lights."""
    if not (variant.has_shadows and inputs.shadowed):
        return None
    from . import shadow_lights as shadow_pass

    rows, faces, faces_i, depth, events, held = shadow_pass.pack_shadowed(
        context, queue, dev, inputs.shadowed, pack_ranged)
    keep.extend(held)
    waits.extend(events)
    buf, evt = _cl.buffers(context).upload(queue, faces_i)
    keep.append(buf)
    waits.append(evt)
    return rows, faces, buf, depth


def local_tiles_fit(context, variant, tile):
    """Whether the tile_local build of `variant` can run one work-group per `tile`."""
    kernel = _cl.kernel(context, variant.spec(), "shade")
    return tile[0] * tile[1] <= kernel.max_local_size


class _BoundReader(Protocol):
    """DeviceImage.bound as its readers use it: passes/bound.py BoundPlanes (not imported here:
    bound imports precision, which imports this module)."""

    def get(self, queue: cl.CommandQueue) -> NDArray[np.float32]: ...


class DeviceImage:
    """A shaded image in device memory: (H, W, 3) interleaved, in format `output` ("float":
    dtype float32 or float64; "half": float16; "srgb8", "linear8": uint8); `dtype` is the
    host dtype `get` returns.

    Holds the frame's pooled input buffers (lights, table, uniforms) until it is dropped; on
    an in-order queue (the default) their reuse by a later frame is ordered after this
    frame's kernel. With several queues, keep the image until its event has completed."""

    #: the frame's per-pixel error bound planes (error_bound=True or "auto"), else None:
    #: `bound.get(queue)` reads the (H, W) float32 bound (passes/plan.py attaches it)
    bound: _BoundReader | None = None

    def __init__(self, queue: cl.CommandQueue, buffer: cl.Buffer, height: int, width: int,
                 dtype: DTypeLike, event: cl.Event, keep: Iterable[Any] = (),
                 output: str = "float") -> None:
        self.queue: cl.CommandQueue = queue
        self.buffer: cl.Buffer = buffer
        self.height: int = height
        self.width: int = width
        self.dtype: np.dtype[Any] = np.dtype(dtype)
        self.event: cl.Event = event
        self.output: str = check_output(output)
        self._keep = list(keep)

    def get(self, queue: Optional[cl.CommandQueue] = None,
            wait_for: Optional[Sequence[cl.Event]] = None,
            out_dtype: Optional[DTypeLike] = None) -> NDArray[Any]:
        """Copy to the host (blocking) as an (H, W, 3) array of the image's own type (float64
        for precision "float64", else float32; float16 for output "half", uint8 for "srgb8"
        and "linear8"), or, for output "float" only, of `out_dtype` (float32 or float64)."""
        if out_dtype is not None and self.output != "float":
            raise ValueError(f"out_dtype: only for output='float'; this image is "
                             f"{self.output!r} ({self.dtype.name})")
        dt = self.dtype if out_dtype is None else check_out_dtype(out_dtype)
        q = queue or self.queue
        npix = self.height * self.width
        host = np.empty((npix, 3), dtype=self.dtype)
        waits = [self.event] + list(wait_for or [])
        cl.enqueue_copy(q, host, self.buffer, wait_for=waits, is_blocking=True)
        return host.reshape(self.height, self.width, 3).astype(dt, copy=False)


def checked_image(img):
    """`img` (Shader.shade's host image), with a RuntimeWarning where a value overflowed to
    inf; the warning points at shade's caller."""
    # one max() pass (no NaN can occur; an overflow is +inf): counted only if present
    overflow = 0 if np.isfinite(img.max(initial=0.0)) else np.count_nonzero(~np.isfinite(img))
    if overflow:
        limit = np.finfo(img.dtype).max
        warnings.warn(f"{overflow} image value(s) overflowed {img.dtype.name} "
                      f"(> {limit:.3g}): the light intensities sum beyond its range; "
                      "scale them down", RuntimeWarning, stacklevel=3)
    return img


def check_out_dtype(out_dtype):
    """`out_dtype` as np.dtype float32 or float64, else a ValueError naming it."""
    try:
        dt = np.dtype(out_dtype)
    except TypeError:
        dt = None
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"out_dtype: expected None, float32 or float64, got {out_dtype!r}")
    return dt
