"""Shader: the facade over the passes (pyphongcl/passes/) on one OpenCL device.

    shader = Shader()                       # device choice: pyphongcl.device
    dev = shader.upload(gbuf)               # device-resident G-buffer, reused frame after frame
    img = shader.shade(dev, materials, lights, precision="fast")   # (H, W, 3) float32
    event, image = shader.enqueue_shade(dev, materials, lights, queue=q, wait_for=[...])
    img = shader.shade(dev, materials, ranged_lights, culling="auto", tile=16)  # tiled culling
    shader.last_culling_stats                # per-tile light counts of the last culled frame

Ranged point lights and spot lights (pyphongcl.lights) are shaded by a loop of their own;
with culling (pyphongcl.culling) each 16-pixel work-item loops only over its tile's list.

Programs are built once per (context, source, options) and memoised for the life of the
process (pyphongcl/_cl.py; PoCL also caches the binaries on disk, in POCL_CACHE_DIR). `shade`
uploads only what changed per call: the lights, the material table and the uniforms, all small,
into pooled buffers.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pyopencl as cl

from . import _cl
from . import culling as culling_mod
from . import device as device_mod
from . import precision as precision_mod
from .gbuffer import GBuffer
from .passes import shading
from .passes.culling import build_tile_lists, local_tile_lists
from .passes.memo import FrameMemo
from .passes.raster import rasterize
from .passes.shading import DeviceImage
from .passes.upload import DeviceGBuffer, upload
from .variants import PRECISIONS
from ._validate import plain as _plain, rgb

__all__ = ["DeviceGBuffer", "DeviceImage", "Shader"]


def _real(precision):
    return np.float64 if precision == "float64" else np.float32


class Shader:
    """Deferred Phong/Blinn-Phong shading on one OpenCL device.

    device: None (PYPHONGCL_DEVICE, else first GPU, else first CPU; see pyphongcl.device), a
    selection string in PYPHONGCL_DEVICE syntax, or a pyopencl Device, Context or
    CommandQueue. target: the kernels' shape, "cpu" (16 pixels per work-item in vector
    registers), "gpu" (one pixel per work-item) or "auto" (gpu for GPU and accelerator devices,
    else cpu). max_lights_per_launch: lights one kernel launch loops over at most; a frame with
    more is shaded in several launches that add up in the image (never a dropped light).
    Not thread-safe: use one Shader per thread.
    """

    def __init__(self, device=None, light_block=256, tile_capacity=None, target="auto",
                 max_lights_per_launch=shading.MAX_LIGHTS_PER_LAUNCH):
        if isinstance(device, cl.CommandQueue):
            self.queue = device
            self.context = device.context
        elif isinstance(device, cl.Context):
            self.context = device
            self.queue = cl.CommandQueue(device)
        else:
            if device is None or isinstance(device, str):
                device = device_mod.choose_device(device)
            elif not isinstance(device, cl.Device):
                raise TypeError(f"device: expected None, a selection string, or a pyopencl "
                                f"Device, Context or CommandQueue, got {type(device).__name__}")
            self.context = cl.Context([device])
            self.queue = cl.CommandQueue(self.context)
        self.device = self.queue.device
        #: "cpu" or "gpu" (pyphongcl.device.target_for)
        self.target = device_mod.target_for(self.device, target)
        if (isinstance(max_lights_per_launch, bool) or int(max_lights_per_launch)
                != max_lights_per_launch or max_lights_per_launch < 1):
            raise ValueError(f"max_lights_per_launch: expected an integer >= 1, got "
                             f"{max_lights_per_launch!r}")
        self.max_lights_per_launch = int(max_lights_per_launch)
        fp = cl.device_fp_config
        #: float32 builds ask for correctly rounded division and sqrt where the device has them
        self.correct_div_sqrt = bool(self.device.single_fp_config
                                     & fp.CORRECTLY_ROUNDED_DIVIDE_SQRT)
        if int(light_block) != light_block or light_block < 0:
            raise ValueError(f"light_block: expected an integer >= 0, got {_plain(light_block)}")
        #: lights summed per block before adding to the total (kernels/phong.cl); 0 = one sum
        self.light_block = int(light_block)
        self.upload_count = 0  # G-buffer plane uploads (tests assert frames do not re-upload)
        if tile_capacity is not None and (int(tile_capacity) != tile_capacity
                                          or tile_capacity < 1):
            raise ValueError(f"tile_capacity: expected an integer >= 1, got {_plain(tile_capacity)}")
        #: ranged lights a tile's list holds (pyphongcl.culling); past it, brute force
        self.tile_capacity = (culling_mod.DEFAULT_CAPACITY if tile_capacity is None
                              else int(tile_capacity))
        #: pyphongcl.culling.TileLists of the last culled frame (None: not culled); of its
        #: first launch when its lights were split across launches (last_culling_stats
        #: covers them all)
        self.last_tile_lists = None
        self._frame_tile_lists, self._frame_unranged = [], 0
        #: the mode the last shade ran in ("auto" resolved) and its a-priori bound of the
        #: largest absolute error in any channel (pyphongcl/precision.py); None before
        self.last_precision = self.last_error_bound = None
        self._fast_rsqrt_kind = None
        #: the last frame's packed lights and materials, reused while they are unchanged
        #: (pyphongcl/passes/memo.py)
        self._memo = FrameMemo()

    def __repr__(self):
        return (f"Shader({self.device.name.strip()!r} on {self.device.platform.name.strip()!r}, "
                f"target={self.target!r})")

    @property
    def fast_rsqrt_kind(self):
        """kernels/common.h RSQRT_KIND of this device's fast kernels (a probe, once): which
        reciprocal square root their light loop uses; the error bounds depend on it."""
        if self._fast_rsqrt_kind is None:
            self._fast_rsqrt_kind = precision_mod.rsqrt_kind(self.context, "fast", self.target)
        return self._fast_rsqrt_kind

    @property
    def has_fp64(self):
        return "cl_khr_fp64" in self.device.extensions

    # -- G-buffer pass ------------------------------------------------------------------------
    def rasterize(self, scene, camera, near=None, atomics="auto", queue=None, wait_for=None):
        """Rasterise a MeshScene (pp.load_scene) for a pp.Camera into a device-resident
        G-buffer (a RasterGBuffer, a DeviceGBuffer: shade it directly) whose material ids
        index scene.materials (-1 = background), camera-relative with origin = the camera
        position. `.depth` and `.triangle_id` (host arrays) and `.to_host()` (a host GBuffer)
        read it back on demand. near: the near-plane distance (default: 1e-6 of the scene's
        far extent); atomics: "auto", "int64" or "int32" (see pyphongcl/passes/raster.py).
        Blocking."""
        return rasterize(self, scene, camera, near=near, atomics=atomics, queue=queue,
                         wait_for=wait_for)

    def shadow_maps(self, scene, lights, size=2048, pcf=3, bias=None, normal_offset=None,
                    bounds=None, queue=None, wait_for=None):
        """Shadow maps of a MeshScene for `lights` (a light set: a list of one ShadowMap per
        light; a list of sets: one such list per set), rasterised depth-only on the device,
        all in one buffer that stays there (pyphongcl/passes/shadows.py; conventions in
        pyphongcl/shadows.py): directional lights orthographic, fitted to the scene's
        bounding box (or `bounds`, (lo, hi): the region the maps must hold); spot lights their
        cone; point lights six cube faces; size x size texels per face; pcf, bias,
        normal_offset: the maps' filter (ShadowMap; None: its defaults).
        Attach them with set.with_shadow_maps(maps) or shadow_maps=maps. Not blocking but
        for one small read-back (the tile lists' length)."""
        from .passes.shadow_depth import make_maps

        return make_maps(self, scene, lights, size=size, pcf=pcf, bias=bias,
                         normal_offset=normal_offset, bounds=bounds, queue=queue,
                         wait_for=wait_for)

    # -- upload --------------------------------------------------------------------------------
    def upload(self, gbuffer, precision="float32", origin=None, queue=None, wait_for=None):
        """Copy `gbuffer` to the device once; the result can be shaded frame after frame.

        precision chooses which planes are made now (float32 serves "float32" and "fast");
        the other type is made on first use. origin: the point subtracted (in float64, on the
        host) from positions and lights before they are rounded to the device type; None
        means the camera position (or, with per-pixel view, the centre of the valid
        positions). (0, 0, 0) shades in world coordinates, losing float32 precision far
        from the origin. Blocking: returns when the data is checked.
        """
        if isinstance(gbuffer, DeviceGBuffer):
            if gbuffer.context != self.context:
                raise ValueError("gbuffer: uploaded by another Shader (another OpenCL "
                                 "context); upload it to this one")
            return gbuffer
        if not isinstance(gbuffer, GBuffer):
            raise TypeError(f"gbuffer: expected a GBuffer or DeviceGBuffer, got "
                            f"{type(gbuffer).__name__}")
        self._check_precision(precision)
        return upload(self.context, queue or self.queue, gbuffer, _real(precision), origin,
                      wait_for, on_host_copy=self._count_upload)

    def _count_upload(self):
        self.upload_count += 1

    # -- shading -------------------------------------------------------------------------------
    def _check_precision(self, precision):
        if precision not in PRECISIONS:
            raise ValueError(f"precision: expected one of {PRECISIONS}, got {precision!r}")
        if precision == "float64" and not self.has_fp64:
            raise ValueError(f"precision='float64': device {self.device.name.strip()!r} has no "
                             "double-precision support (cl_khr_fp64); use 'float32'")

    def variant(self, dev, materials, lights, model="phong", precision="float32",
                energy_conserving=False, culling="auto"):
        """The canonical Variant that shading `dev` (a GBuffer or DeviceGBuffer) with these
        inputs compiles. A host GBuffer is uploaded first (its checks decide the variant)."""
        self._check_precision(precision)
        dev = self.upload(dev, precision=precision)
        planes = dev.planes(_real(precision))
        inputs = shading.scene_inputs(dev, planes, materials, lights, model)
        return self._variant(dev, planes, inputs, model, precision, energy_conserving,
                             self._use_culling(culling, inputs.ranged))

    def _variant(self, dev, planes, inputs, model, precision, energy_conserving, tiled,
                 tile=(16, 16)):
        v = shading.choose_variant(dev, planes, inputs, model, precision, energy_conserving,
                                   self.light_block, tiled, self.target, self.correct_div_sqrt)
        if v.tiled and v.target == "gpu":
            # one work-group per tile where the device takes tile_w x tile_h work-items
            local = dataclasses.replace(v, tile_local=True).canonical()
            if shading.local_tiles_fit(self.context, local, tile):
                return local
        return v

    @property
    def last_culling_stats(self):
        """pyphongcl.culling.CullingStats of the last culled frame (reads the per-tile counts
        back, blocking), or None if the last frame was not culled."""
        if not self._frame_tile_lists:
            return None
        return culling_mod.merge_stats([t.stats() for t in self._frame_tile_lists],
                                       self._frame_unranged)

    def light_counts(self, gbuffer, lights, tile=16, precision="float32"):
        """(tiles_y, tiles_x) int array: ranged lights (point with range, spot) whose reach can
        touch each tile's valid pixels; 0 for background-only tiles. Runs the culling passes
        on the device only (no shading)."""
        self._check_precision(precision)
        dev = self.upload(gbuffer, precision=precision)
        planes = dev.planes(_real(precision))
        inputs = shading.scene_inputs(dev, planes, None, lights, "phong", need_table=False)
        lists = build_tile_lists(self.context, self.queue, dev, planes, inputs.ranged,
                                 culling_mod.tile_shape(tile), self.tile_capacity,
                                 n_unranged=inputs.n_unranged)
        return lists.stats().counts

    @staticmethod
    def _use_culling(culling, rl):
        if culling not in (True, False, "auto"):
            raise ValueError(f"culling: expected 'auto', True or False, got {_plain(culling)}")
        if len(rl) == 0 or culling is False:
            return False
        return culling is True or len(rl) >= culling_mod.AUTO_MIN_LIGHTS

    def enqueue_shade(self, gbuffer, materials=None, lights=None, ambient_light=(0.0, 0.0, 0.0),
                      model="phong", precision="float32", background=(0.0, 0.0, 0.0),
                      energy_conserving=False, queue=None, wait_for=None, out=None,
                      culling="auto", tile=16, tolerance=None, output="float"):
        """Enqueue shading; returns (event, DeviceImage). Nothing here waits for its kernel (the
        small per-frame uploads are blocking writes: on an in-order queue they wait for what
        was enqueued before them).

        precision: "float64", "float32", "fast" (pyphongcl.variants.PRECISIONS) or "auto":
        the cheapest mode whose a-priori error bound for this scene (pyphongcl/precision.py:
        its exponents, lights, intensities and materials) is at most `tolerance`, the
        largest absolute error allowed in any channel, in linear units (default
        precision.DEFAULT_TOLERANCE, half an 8-bit level); a ValueError naming `tolerance`
        when no mode reaches it. After the call `last_precision` is the mode that ran and
        `last_error_bound` its bound (None where the bound cannot be formed, e.g. a device
        G-buffer's per-pixel planes of unknown range with an explicit mode).

        output: the image format stored on the device: "float" (float64 for
        precision="float64", else float32), "half" (float16, linear), "srgb8" ((H, W, 3)
        uint8, sRGB-encoded and clamped: the bytes write_image puts in a PNG) or "linear8"
        (uint8, round(clamp(x, 0, 1) * 255), as to_rgb8). A frame split across launches
        (max_lights_per_launch) sums in float and is encoded after its last launch.

        out: a DeviceImage from an earlier call of the same size, precision and output,
        whose buffer is reused (no allocation per frame); the caller orders its reads by the
        events.
        culling: "auto" (tiled culling from culling.AUTO_MIN_LIGHTS ranged lights on), True
        (always, when there are ranged lights), False (brute force over every light); tile:
        the tile size, an int or (width, height) in pixels (pyphongcl.culling)."""
        if model not in ("phong", "blinn-phong"):
            raise ValueError(f"model: expected 'phong' or 'blinn-phong', got {model!r}")
        shading.check_output(output)
        auto = precision == "auto"
        if not auto:
            self._check_precision(precision)
            if tolerance is not None:
                raise ValueError("tolerance: only with precision='auto' (an explicit mode "
                                 "runs as asked; its bound is in last_error_bound)")
        else:
            tolerance = precision_mod.DEFAULT_TOLERANCE if tolerance is None else tolerance
            if (isinstance(tolerance, bool) or not isinstance(tolerance, (int, float, np.number))
                    or not tolerance > 0):
                raise ValueError(f"tolerance: expected a number > 0 (the largest absolute "
                                 f"error in any channel), got {_plain(tolerance)}")
        if not isinstance(energy_conserving, (bool, np.bool_)):
            raise TypeError("energy_conserving: expected True or False")
        ia = rgb("ambient_light", ambient_light)
        bg = rgb("background", background)
        q = queue or self.queue
        dev = self.upload(gbuffer, precision="float32" if auto else precision, queue=q,
                          wait_for=wait_for)
        self.last_precision = self.last_error_bound = None
        planes = dev.planes(_real("float32" if auto else precision), q, wait_for)
        inputs = self._memo.scene_inputs(dev, planes, materials, lights, model)
        memo = self._memo
        try:
            maxima = memo.derived(
                ("maxima", inputs, planes.dtype.str, model, tuple(map(float, ia)),
                 tuple(map(float, bg)), bool(energy_conserving)),
                lambda: precision_mod.scene_maxima(dev, planes, shading.bound_inputs(inputs),
                                                   model, ia, bg, bool(energy_conserving)))
        except ValueError:
            if auto:
                raise
            maxima = None
        if auto:
            available = [p for p in PRECISIONS if p != "float64" or self.has_fp64]
            precision, bound = precision_mod.choose(maxima, model, float(tolerance), available,
                                                    self.fast_rsqrt_kind)
            if precision == "float64":   # the inputs hold (they read only max_id)
                planes = dev.planes(np.float64, q, wait_for)
        else:
            bound = (None if maxima is None else
                     maxima.bound(precision, model, self.fast_rsqrt_kind))
        #: the mode the last shade ran in, and its a-priori error bound (pyphongcl/precision.py)
        self.last_precision, self.last_error_bound = precision, bound
        real = _real(precision)
        tile = culling_mod.tile_shape(tile)
        tiled = self._use_culling(culling, inputs.ranged)
        variant = memo.derived(
            ("variant", inputs, planes.dtype.str, model, precision, bool(energy_conserving),
             tiled, tile),
            lambda: self._variant(dev, planes, inputs, model, precision, energy_conserving,
                                  tiled, tile))
        dtype = shading.output_dtype(output, real)
        nbytes = shading.image_bytes(dev, dtype)
        if out is None:
            out_buf = _cl.buffers(self.context).empty(nbytes)   # back to the pool with the image
        elif not isinstance(out, DeviceImage):
            raise TypeError(f"out: expected a DeviceImage, got {type(out).__name__}")
        elif (out.dtype != dtype or out.output != output or out.queue.context != self.context
              or (out.height, out.width) != (dev.height, dev.width)):
            raise ValueError(f"out: a {out.height}x{out.width} {out.output!r} "
                             f"{np.dtype(out.dtype).name} image cannot hold this "
                             f"{dev.height}x{dev.width} {output!r} {dtype.name} result")
        else:
            out_buf = out.buffer
        # more lights than one launch may loop over: several launches adding into the image
        const_bytes = self.device.max_constant_buffer_size if self.target == "gpu" else None
        parts = shading.split(inputs, self.max_lights_per_launch, const_bytes,
                              np.dtype(real).itemsize)
        # the output format: stored by the shading kernel when the frame is one launch (and
        # its build still takes a tile per work-group); else a float sum, encoded at the end
        shade_variant, shade_buf, encoded = variant, out_buf, None
        if output != "float":
            encoded = dataclasses.replace(variant, output=output).canonical()
            if len(parts) == 1 and (not encoded.tile_local or shading.local_tiles_fit(
                    self.context, encoded, tile)):
                shade_variant, encoded = encoded, None
            else:
                shade_buf = _cl.buffers(self.context).empty(shading.image_bytes(dev, real))
        waits = list(wait_for or [])
        self.last_tile_lists, self._frame_tile_lists = None, []
        self._frame_unranged = inputs.n_unranged
        keep = []
        for i, part in enumerate(parts):
            lists = None
            if variant.tile_local:   # every launch is one work-group per tile
                lists = local_tile_lists(self.context, q, dev, planes, part.ranged, tile,
                                         self.tile_capacity, waits, part.n_unranged)
            elif tiled and len(part.ranged):
                lists = build_tile_lists(self.context, q, dev, planes, part.ranged, tile,
                                         self.tile_capacity, waits, part.n_unranged,
                                         memo=self._memo)
            if lists is not None:
                self._frame_tile_lists.append(lists)
                keep.append(lists)
            event, part_keep = shading.enqueue(self.context, q, dev, planes, part,
                                               shade_variant, ia, bg, shade_buf, lists, tile,
                                               waits, accumulate=i > 0, memo=self._memo)
            keep += part_keep
            waits = [event]
        if encoded is not None:
            event = shading.enqueue_encode(self.context, q, dev, encoded, shade_buf, out_buf,
                                           waits)
            keep.append(shade_buf)
        self.last_tile_lists = self._frame_tile_lists[0] if self._frame_tile_lists else None
        return event, DeviceImage(q, out_buf, dev.height, dev.width, dtype, event, keep,
                                  output=output)

    def shade(self, gbuffer, materials=None, lights=None, ambient_light=(0.0, 0.0, 0.0),
              model="phong", precision="float32", background=(0.0, 0.0, 0.0),
              energy_conserving=False, queue=None, wait_for=None, culling="auto", tile=16,
              out_dtype=None, tolerance=None, output="float"):
        """Shade and return the (H, W, 3) image (blocking; see enqueue_shade): float64 for
        precision="float64" (computed and returned in doubles end to end), float32 for
        "float32" and "fast"; out_dtype (np.float32 or np.float64) asks for another type.
        output: "float" (that), "half" (float16), "srgb8" or "linear8" (uint8), encoded on
        the device (enqueue_shade); out_dtype only applies to output="float".

        Inputs are finite (validated), so an inf in the image means a sum of intensities
        beyond the range of the device type (~3.4e38 in float32): reported as a
        RuntimeWarning, never silent.
        """
        shading.check_output(output)
        if out_dtype is not None:
            if output != "float":
                raise ValueError(f"out_dtype: only for output='float' (output={output!r} "
                                 f"returns {shading.output_dtype(output, np.float32).name})")
            shading.check_out_dtype(out_dtype)
        _, image = self.enqueue_shade(gbuffer, materials, lights, ambient_light, model,
                                      precision, background, energy_conserving, queue,
                                      wait_for, culling=culling, tile=tile,
                                      tolerance=tolerance, output=output)
        with np.errstate(over="ignore"):
            img = image.get(out_dtype=out_dtype)
        if img.dtype.kind != "f":   # 8-bit: clamped on the device, nothing can overflow
            return img
        # one max() pass (no NaN can occur; an overflow is +inf): counted only if present
        overflow = 0 if np.isfinite(img.max(initial=0.0)) else np.count_nonzero(~np.isfinite(img))
        if overflow:
            limit = np.finfo(img.dtype).max
            warnings.warn(f"{overflow} image value(s) overflowed {img.dtype.name} "
                          f"(> {limit:.3g}): the light intensities sum beyond its range; "
                          "scale them down", RuntimeWarning, stacklevel=2)
        return img
