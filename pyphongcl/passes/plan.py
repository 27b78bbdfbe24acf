"""Frame plan: one frame's decisions and its pass sequence (what `Shader.enqueue_shade` runs).

    plan = FramePlan(shader, gbuffer, materials, lights, precision="auto", ...)  # decisions
    event, image = plan.run()       # cull, shade, encode: enqueued, nothing waited for
    plan.precision, plan.error_bound, plan.tile_lists    # what the Shader reports afterwards

A plan is built per call and made in this order, each decision from the ones before:

    dev, planes       the DeviceGBuffer (a host GBuffer is uploaded: passes/upload.py) and its
                      planes of the frame's real type (float32 serves "float32" and "fast")
    inputs            the packed materials and lights (passes/shading.py scene_inputs; the
                      Shader's FrameMemo returns the last frame's while nothing has changed)
    precision, error_bound   "auto" resolved: fast, its tiles escalated by `run` (below);
                      where tiles cannot be re-shaded in place, the cheapest mode whose
                      a-priori bound (pyphongcl/precision.py) is at most the tolerance;
                      explicit modes run as asked, with their a-priori bound (None where it
                      cannot be formed), or with error_bound=True the frame's own
    tile, tiled, variant     the tile shape, whether the ranged lights are culled per tile,
                      the canonical shading Variant (one work-group per tile where it fits)
    parts             the launches: more lights than one launch may loop over are split
                      (shading.split) into launches that add up in the image
    shade_variant, encoded   where the output format is stored: by the shading kernel when
                      the frame is one launch, else a float sum that kernels/encode.cl encodes
    out_buf, shade_buf       the image buffer (pooled, or `out`'s) and the float sum's

`run` then enqueues the passes on the plan's queue, each waiting for the one before: per part
its tile lists (passes/tile_lists.py; the cull) and its shading (the shading kernel reads the
shadow maps of shadowed light sets, made beforehand by Shader.shadow_maps), then the encoding.
With the bound (error_bound=True, or "auto"): its reduction to tile and frame maxima
(passes/bound.py), and for "auto" the tiles above the tolerance shaded again in float32, then
float64, in place; `run` then waits for the frame's bound.

Parameters (Shader.enqueue_shade, Shader.shade):

precision: "float64", "float32", "fast" (pyphongcl.variants.PRECISIONS) or "auto": every
pixel within `tolerance`, the largest absolute error allowed in any channel, in linear units
(default precision.DEFAULT_TOLERANCE, half an 8-bit level), at the least cost: fast with the
bound computed with the frame, the tiles above it re-shaded (passes/bound.py; precision then
reads e.g. "fast+float64 on 3% of tiles"). Tolerances below precision.TILE_MIN_TOLERANCE,
frames of several launches, encoded outputs and `out=` take the cheapest mode whose a-priori
bound for this scene (pyphongcl/precision.py) is at most `tolerance`. A ValueError naming
`tolerance` when no mode reaches it.

error_bound: True computes each pixel's bound of |image - float64 reference| with the frame
(output "float", not with `out=`): the image's `bound` (passes/bound.BoundPlanes). "auto" that picks float64 for a
G-buffer uploaded in float32 makes its float64 planes once (from the host GBuffer, which holds
the float64 data; a rasterised G-buffer widens its float32 planes on the device).

output: the image format stored on the device: "float" (float64 for precision="float64", else
float32), "half" (float16, linear), "srgb8" ((H, W, 3) uint8, sRGB-encoded and clamped: the
bytes write_image puts in a PNG) or "linear8" (uint8, round(clamp(x, 0, 1) * 255), as
to_rgb8). A frame split across launches (max_lights_per_launch) sums in float and is encoded
after its last launch.

out: a DeviceImage from an earlier call of the same size, precision and output, whose buffer
is reused (no allocation per frame); the caller orders its reads by the events.

culling: "auto" (tiled culling from culling.AUTO_MIN_LIGHTS ranged lights on), True (always,
when there are ranged lights), False (brute force over every light); tile: the tile size, an
int or (width, height) in pixels (pyphongcl.culling).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .. import _cl
from .. import culling as culling_mod
from .. import precision as precision_mod
from .._validate import plain, rgb
from ..gbuffer import GBuffer
from ..variants import PRECISIONS
from . import bound as bound_mod
from . import shading
from .tile_lists import build_tile_lists, local_tile_lists
from .shading import DeviceImage

MODELS = ("phong", "blinn-phong")


def real_type(precision):
    """The device's real type of an explicit mode: float64 for "float64", else float32."""
    return np.float64 if precision == "float64" else np.float32


def check_precision(shader, precision):
    """A ValueError naming `precision` unless it is an explicit mode `shader` can run."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision: expected one of {PRECISIONS}, got {precision!r}")
    if precision == "float64" and not shader.has_fp64:
        raise ValueError(f"precision='float64': device {shader.device.name.strip()!r} has no "
                         "double-precision support (cl_khr_fp64); use 'float32'")


def use_culling(culling, ranged):
    """Whether the frame culls its ranged lights `ranged` per tile (`culling` checked)."""
    if culling not in (True, False, "auto"):
        raise ValueError(f"culling: expected 'auto', True or False, got {plain(culling)}")
    if len(ranged) == 0 or culling is False:
        return False
    return culling is True or len(ranged) >= culling_mod.AUTO_MIN_LIGHTS


def check_host_dtype(output, out_dtype):
    """Shader.shade's `output` and `out_dtype` (the host type, only for output="float")."""
    shading.check_output(output)
    if out_dtype is not None:
        if output != "float":
            raise ValueError(f"out_dtype: only for output='float' (output={output!r} "
                             f"returns {shading.output_dtype(output, np.float32).name})")
        shading.check_out_dtype(out_dtype)


def frame_variant(shader, dev, planes, inputs, model, precision, energy_conserving, tiled,
                  tile=(16, 16)):
    """The canonical shading Variant of a frame on `shader`'s device: a tiled gpu build takes
    one work-group per tile where the device runs tile_w x tile_h work-items in one."""
    v = shading.choose_variant(dev, planes, inputs, model, precision, energy_conserving,
                               shader.light_block, tiled, shader.target,
                               shader.correct_div_sqrt)
    if v.tiled and v.target == "gpu":
        local = dataclasses.replace(v, tile_local=True).canonical()
        if shading.local_tiles_fit(shader.context, local, tile):
            return local
    return v


def shader_variant(shader, gbuffer, materials, lights, model, precision, energy_conserving,
                   culling):
    """Shader.variant: the canonical Variant a frame of these inputs on `shader` compiles
    (decided as FramePlan decides it, nothing enqueued but a host GBuffer's upload)."""
    check_precision(shader, precision)
    dev = shader.upload(gbuffer, precision=precision)
    planes = dev.planes(real_type(precision))
    inputs = shading.scene_inputs(dev, planes, materials, lights, model)
    return frame_variant(shader, dev, planes, inputs, model, precision, energy_conserving,
                         use_culling(culling, inputs.ranged))


def light_counts(shader, gbuffer, lights, tile, precision):
    """Shader.light_counts: a frame's cull passes alone (no shading), their per-tile counts
    of ranged lights."""
    check_precision(shader, precision)
    dev = shader.upload(gbuffer, precision=precision)
    planes = dev.planes(real_type(precision))
    inputs = shading.scene_inputs(dev, planes, None, lights, "phong", need_table=False)
    lists = build_tile_lists(shader.context, shader.queue, dev, planes, inputs.ranged,
                             culling_mod.tile_shape(tile), shader.tile_capacity,
                             n_unranged=inputs.n_unranged)
    return lists.stats().counts


def _check_tolerance(precision, tolerance):
    """The tolerance "auto" works to (checked); None for an explicit mode."""
    if precision != "auto":
        if tolerance is not None:
            raise ValueError("tolerance: only with precision='auto' (an explicit mode "
                             "runs as asked; its bound is in last_error_bound)")
        return None
    tolerance = precision_mod.DEFAULT_TOLERANCE if tolerance is None else tolerance
    if (isinstance(tolerance, bool) or not isinstance(tolerance, (int, float, np.number))
            or not tolerance > 0):
        raise ValueError(f"tolerance: expected a number > 0 (the largest absolute "
                         f"error in any channel), got {plain(tolerance)}")
    return float(tolerance)


class FramePlan:
    """One frame's decisions (module docstring), made when built, and `run`, its passes.

    shader: the pyphongcl.Shader whose device, settings (target, light_block, tile_capacity,
    max_lights_per_launch) and FrameMemo the frame uses; the plan changes nothing on it (the
    Shader records precision, error_bound and tile_lists)."""

    def __init__(self, shader, gbuffer, materials=None, lights=None,
                 ambient_light=(0.0, 0.0, 0.0), model="phong", precision="float32",
                 background=(0.0, 0.0, 0.0), energy_conserving=False, queue=None,
                 wait_for=None, out=None, culling="auto", tile=16, tolerance=None,
                 output="float", error_bound=False):
        if model not in MODELS:
            raise ValueError(f"model: expected 'phong' or 'blinn-phong', got {model!r}")
        self.output = shading.check_output(output)
        auto = precision == "auto"
        if not auto:
            check_precision(shader, precision)
        self.tolerance = tolerance = _check_tolerance(precision, tolerance)
        if error_bound not in (True, False):
            raise TypeError(f"error_bound: expected True or False, got {plain(error_bound)}")
        if error_bound and self.output != "float":
            raise ValueError(f"error_bound: only with output='float' (got output={output!r})")
        if error_bound and out is not None:
            raise ValueError("error_bound: not with out= (the bound plane follows the image "
                             "in a buffer of the frame's own)")
        self.with_bound = bool(error_bound)
        if not isinstance(energy_conserving, (bool, np.bool_)):
            raise TypeError("energy_conserving: expected True or False")
        self.shader, self.model, self.energy_conserving = shader, model, bool(energy_conserving)
        self.memo = shader._memo   # the Shader's FrameMemo (passes/memo.py)
        self.ambient = rgb("ambient_light", ambient_light)
        self.background = rgb("background", background)
        self.queue = queue or shader.queue
        self.wait_for = list(wait_for or [])
        first = "float32" if auto else precision   # "auto": float32 planes decide
        if isinstance(gbuffer, GBuffer):   # a file without an index pass and several materials
            gbuffer.check_materials(materials)
        self.dev = shader.upload(gbuffer, precision=first, queue=self.queue, wait_for=wait_for)
        self.planes = self.dev.planes(real_type(first), self.queue, wait_for)
        self.inputs = self.memo.scene_inputs(self.dev, self.planes, materials, lights, model)
        #: "auto" decided per tile by the bound computed with the frame (passes/bound.py)
        self.auto_tiles = auto and out is None and self._tiles_can_escalate()
        self.with_bound = self.with_bound or self.auto_tiles
        self.precision, self.error_bound = self._resolve_precision(precision, tolerance)
        self.tile = culling_mod.tile_shape(tile)
        self.tiled = use_culling(culling, self.inputs.ranged)
        self.variant = self.memo.derived(
            ("variant", self.inputs, self.planes.dtype.str, model, self.precision,
             self.energy_conserving, self.tiled, self.tile), self._variant)
        self.real = real_type(self.precision)
        self.dtype = shading.output_dtype(self.output, self.real)
        self.out_buf = self._image_buffer(out)
        # more lights than one launch may loop over: several launches adding into the image
        const_bytes = shader.device.max_constant_buffer_size if shader.target == "gpu" else None
        self.parts = shading.split(self.inputs, shader.max_lights_per_launch, const_bytes,
                                   np.dtype(self.real).itemsize)
        self._plan_encoding()
        self.bound = None
        if self.with_bound:
            self.bound = bound_mod.BoundPlanes(self.dev, self.tile, self.out_buf,
                                               shading.image_bytes(self.dev, self.dtype))
            self.shade_variant = bound_mod.with_bound(self.shade_variant)
        #: the tile lists `run` builds (pyphongcl.culling.TileLists), one per culled launch
        self.tile_lists = []
        self._ran = False

    @property
    def n_unranged(self):
        """Unranged lights of the frame (never culled: in every tile's count)."""
        return self.inputs.n_unranged

    def _variant(self):
        return frame_variant(self.shader, self.dev, self.planes, self.inputs, self.model,
                             self.precision, self.energy_conserving, self.tiled, self.tile)

    def _tiles_can_escalate(self):
        """Whether "auto" can re-shade tiles in place: a float image shaded in one launch in
        every mode (else the a-priori bound decides for the whole frame)."""
        s = self.shader
        const_bytes = s.device.max_constant_buffer_size if s.target == "gpu" else None
        if self.tolerance < precision_mod.TILE_MIN_TOLERANCE:
            return False
        return self.output == "float" and len(shading.split(
            self.inputs, s.max_lights_per_launch, const_bytes, 8)) == 1

    def _resolve_precision(self, precision, tolerance):
        """(mode, its a-priori bound): "auto" resolved against `tolerance`; an explicit mode
        with its bound, None where the scene's maxima cannot be formed."""
        shader, dev, planes, model = self.shader, self.dev, self.planes, self.model
        auto = precision == "auto"
        if self.auto_tiles:   # the cheapest mode first; `run` escalates tiles
            return precision_mod.BY_COST[0], None
        try:
            maxima = self.memo.derived(
                ("maxima", self.inputs, planes.dtype.str, model, tuple(map(float, self.ambient)),
                 tuple(map(float, self.background)), self.energy_conserving),
                lambda: precision_mod.scene_maxima(
                    dev, planes, shading.bound_inputs(self.inputs), model, self.ambient,
                    self.background, self.energy_conserving))
        except ValueError:
            if auto:
                raise
            return precision, None
        if not auto:
            return precision, maxima.bound(precision, model, shader.fast_rsqrt_kind)
        available = [p for p in PRECISIONS if p != "float64" or shader.has_fp64]
        precision, bound = precision_mod.choose(maxima, model, tolerance, available,
                                                shader.fast_rsqrt_kind)
        if precision == "float64":   # the inputs hold (they read only max_id)
            self.planes = dev.planes(np.float64, self.queue, self.wait_for)
        return precision, bound

    def _image_buffer(self, out):
        """The image's buffer: a pooled one (back to the pool with the image) or `out`'s."""
        dev, dtype, output = self.dev, self.dtype, self.output
        context = self.shader.context
        if out is None:   # with the bound plane after the image (passes/bound.py)
            extra = shading.bound_bytes(dev, self.tile) if self.with_bound else 0
            return _cl.buffers(context).empty(shading.image_bytes(dev, dtype) + extra)
        if not isinstance(out, DeviceImage):
            raise TypeError(f"out: expected a DeviceImage, got {type(out).__name__}")
        if (out.dtype != dtype or out.output != output or out.queue.context != context
                or (out.height, out.width) != (dev.height, dev.width)):
            raise ValueError(f"out: a {out.height}x{out.width} {out.output!r} "
                             f"{np.dtype(out.dtype).name} image cannot hold this "
                             f"{dev.height}x{dev.width} {output!r} {dtype.name} result")
        return out.buffer

    def _plan_encoding(self):
        """Where the output format is stored: by the shading kernel when the frame is one
        launch (and its build still takes a tile per work-group), else a float sum in
        shade_buf that `encoded` (a Variant of kernels/encode.cl) turns into out_buf."""
        self.shade_variant, self.shade_buf, self.encoded = self.variant, self.out_buf, None
        if self.output == "float":
            return
        encoded = dataclasses.replace(self.variant, output=self.output).canonical()
        if len(self.parts) == 1 and (not encoded.tile_local or shading.local_tiles_fit(
                self.shader.context, encoded, self.tile)):
            self.shade_variant = encoded
        else:
            self.encoded = encoded
            self.shade_buf = _cl.buffers(self.shader.context).empty(
                shading.image_bytes(self.dev, self.real))

    def _cull(self, part, waits, planes=None, variant=None):
        """The tile lists of launch `part` (None: not culled), from `planes` (default: the
        frame's) for `variant` (default: the frame's)."""
        s = self.shader
        planes, variant = planes or self.planes, variant or self.variant
        if variant.tile_local:   # every launch is one work-group per tile
            return local_tile_lists(s.context, self.queue, self.dev, planes, part.ranged,
                                    self.tile, s.tile_capacity, waits, part.n_unranged)
        if self.tiled and len(part.ranged):
            return build_tile_lists(s.context, self.queue, self.dev, planes, part.ranged,
                                    self.tile, s.tile_capacity, waits, part.n_unranged,
                                    memo=self.memo)
        return None

    def run(self):
        """Enqueue the passes (module docstring); (event, DeviceImage). Once per plan: a
        second frame is a new plan (its inputs and buffers may have changed)."""
        if self._ran:
            raise RuntimeError("FramePlan.run: this frame was run already; build a new plan")
        self._ran = True
        context, q, dev = self.shader.context, self.queue, self.dev
        waits, keep = self.wait_for, []
        if self.bound is not None:   # the tile maxima the launches raise (passes/bound.py)
            waits = [self.bound.zero(q, waits)]
        for i, part in enumerate(self.parts):
            lists = self._cull(part, waits)
            if lists is not None:
                self.tile_lists.append(lists)
                keep.append(lists)
            event, part_keep = shading.enqueue(
                context, q, dev, self.planes, part, self.shade_variant, self.ambient,
                self.background, self.shade_buf, lists, self.tile, waits, accumulate=i > 0,
                memo=self.memo)
            keep += part_keep
            waits = [event]
        if self.bound is not None:
            self.bound.done(event)
            if self.auto_tiles:   # the frame's bound from its tiles' (one read a pass)
                event = self._escalate(event, keep)
            else:
                self.error_bound = self.bound.frame_max(q)   # the frame's own (blocking)
            waits = [event]
        if self.encoded is not None:
            event = shading.enqueue_encode(context, q, dev, self.encoded, self.shade_buf,
                                           self.out_buf, waits)
            keep.append(self.shade_buf)
        image = DeviceImage(q, self.out_buf, dev.height, dev.width, self.dtype, event, keep,
                            output=self.output)
        #: the frame's BoundPlanes (error_bound=True or "auto"); None without
        image.bound = self.bound
        return event, image

    def _escalate(self, event, keep):
        """"auto": the tiles whose bound exceeds the tolerance shaded again in place in the
        next mode (passes/bound.py), until none does; precision then says what ran. Each pass
        selects its tiles itself (SELECT_TILES). As many as the last auto frame ran are
        enqueued at once, where their planes are on the device already; the others only
        where the host then finds a tile still above. A ValueError naming `tolerance` where
        float64 leaves a tile above it."""
        q, bp, dev = self.queue, self.bound, self.dev
        modes = bound_mod.next_modes(self.precision, self.shader)
        assert len(modes) < shading.TILE_REGIONS   # a region each, zeroed with the frame
        above = bound_mod.select_bits(self.tolerance)
        at_once = 0
        for k, mode in enumerate(modes):
            # a pass enqueued for nothing costs its launch (1-2% of a frame) and its host
            # work, which competes with the kernel for the cores; a read between passes 7%
            if k >= self.memo.auto_passes or not dev.has_planes(real_type(mode)):
                break
            event = self._reshade(mode, k, event, keep, above)
            at_once += 1
        maxima = bp.tile_maxima(q, regions=at_once + 1).reshape(at_once + 1, -1)
        tiles, passes = maxima[0], []
        for k, mode in enumerate(modes):
            over = tiles.view(np.int32) > above   # the tiles this pass re-shades
            count = np.count_nonzero(over)
            if not count:   # none: nor does a later pass (its region stays zero)
                break
            if k < at_once:
                again = maxima[k + 1]
            else:   # its planes made now, where a tile needs them
                event = self._reshade(mode, k, event, keep, above, over)
                again = bp.tile_maxima(q, region=k + 1).ravel()
            passes.append((mode, count / over.size))
            tiles = bound_mod.merge(tiles, again, over)
        self.error_bound = worst = float(tiles.max(initial=0.0))
        if worst > self.tolerance:
            raise ValueError(f"tolerance: {self.tolerance:.3g} is below this frame's error "
                             f"bound in the most accurate mode ({worst:.3g}); raise it, or "
                             "scale the scene's intensities down")
        self.precision = bound_mod.describe(self.precision, passes)
        self.memo.auto_passes = len(passes)
        return event

    def _reshade(self, mode, k, event, keep, above, over=None):
        """Enqueue auto's re-shading pass `k` (0: the first) in `mode` after `event`: the
        SELECT_TILES build shading the tiles whose maximum in region k (the pass before's)
        is above `above` (int bits), raising region k + 1 (zeroed with the frame); launched
        over the frame, or over the rows of the tiles `over` (the host's flat bools, where it
        knows them). Its event."""
        s, q, dev, bp, part = self.shader, self.queue, self.dev, self.bound, self.parts[0]
        planes = dev.planes(real_type(mode), q, [event])
        # kept with the frame's inputs (0.25 ms a pass to choose again)
        variant = self.memo.derived(
            ("reshade_variant", self.inputs, mode, self.model, self.energy_conserving,
             self.tiled, tuple(self.tile)),
            lambda: bound_mod.with_bound(
                frame_variant(s, dev, planes, self.inputs, self.model, mode,
                              self.energy_conserving, self.tiled, self.tile),
                select=True, output="float32" if mode == "float64" else "float"))
        items = None if over is None else bound_mod.select_range(
            over, bp.tiles_x, self.tile, dev.width, dev.height, variant.lanes,
            variant.tile_local)
        lists = self._cull(part, [event], planes, variant)
        event, part_keep = shading.enqueue(
            s.context, q, dev, planes, part, variant, self.ambient, self.background,
            self.out_buf, lists, self.tile, [event], memo=self.memo, tile_region=k + 1,
            select=shading.Selection(above, region=k, items=items))
        keep += part_keep + ([lists] if lists is not None else [])
        bp.done(event)
        return event
