"""Shader: the facade over the passes (pyphongcl/passes/) on one OpenCL device.

    shader = Shader()                       # device choice: pyphongcl.device
    dev = shader.upload(gbuf)               # device-resident G-buffer, reused frame after frame
    img = shader.shade(dev, materials, lights, precision="fast")   # (H, W, 3) float32
    event, image = shader.enqueue_shade(dev, materials, lights, queue=q, wait_for=[...])
    img = shader.shade(dev, materials, ranged_lights, culling="auto", tile=16)  # tiled culling
    shader.last_culling_stats                # per-tile light counts of the last culled frame

Each frame is a pyphongcl.passes.plan.FramePlan: its decisions (precision, variant, tiles,
launches, output encoding) and its passes (cull, shade, encode), uploading only the small
per-frame inputs (lights, material table, uniforms) into pooled buffers.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyopencl as cl
from numpy.typing import ArrayLike, DTypeLike, NDArray

from . import culling as culling_mod
from . import device as device_mod
from . import precision as precision_mod
from .device import DeviceSpec
from .gbuffer import GBuffer
from .materials import Materials
from .meshes import MeshScene
from .passes import shading
from .passes.bound import BoundPlanes
from .passes.memo import FrameMemo
from .passes.plan import (FramePlan, check_host_dtype, check_precision, light_counts,
                          real_type, shader_variant)
from .passes.raster import rasterize
from .passes.raster_gbuffer import RasterGBuffer
from .passes.shading import DeviceImage, checked_image
from .passes.upload import DeviceGBuffer, upload
from .reference import LightSets
from .scene import Camera
from .shadows import ShadowMap
from .variants import Variant
from ._types import Events, GBufferArg, Queue, Tile
from ._validate import count as _checked_count

__all__ = ["DeviceGBuffer", "DeviceImage", "Shader"]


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

    def __init__(self, device: DeviceSpec = None, light_block: int = 256,
                 tile_capacity: int | None = None, target: str = "auto",
                 max_lights_per_launch: int = shading.MAX_LIGHTS_PER_LAUNCH) -> None:
        self.context, self.queue = device_mod.queue_for(device)
        self.device = self.queue.device
        #: "cpu" or "gpu" (pyphongcl.device.target_for)
        self.target = device_mod.target_for(self.device, target)
        self.max_lights_per_launch = _checked_count("max_lights_per_launch", max_lights_per_launch, 1)
        fp = cl.device_fp_config
        #: float32 builds ask for correctly rounded division and sqrt where the device has them
        self.correct_div_sqrt = bool(self.device.single_fp_config
                                     & fp.CORRECTLY_ROUNDED_DIVIDE_SQRT)
        #: lights summed per block before adding to the total (kernels/phong.cl); 0 = one sum
        self.light_block = _checked_count("light_block", light_block, 0)
        self.upload_count = 0  # G-buffer plane uploads (tests assert frames do not re-upload)
        #: ranged lights a tile's list holds (pyphongcl.culling); past it, brute force
        self.tile_capacity = (culling_mod.DEFAULT_CAPACITY if tile_capacity is None
                              else _checked_count("tile_capacity", tile_capacity, 1))
        #: pyphongcl.culling.TileLists of the last culled frame (None: not culled), of its
        #: first launch if split across launches (last_culling_stats covers them all)
        self.last_tile_lists: culling_mod.TileLists | None = None
        self._frame_tile_lists: list[culling_mod.TileLists] = []
        self._frame_unranged = 0
        #: the mode the last shade ran in ("auto" resolved); None: none ran
        self.last_precision: str | None = None
        #: its a-priori bound of the largest absolute error in any channel (pyphongcl/precision.py)
        self.last_error_bound: float | None = None
        self._fast_rsqrt_kind: int | None = None
        #: the last frame's packed inputs, reused while unchanged (pyphongcl/passes/memo.py)
        self._memo = FrameMemo()

    def __repr__(self) -> str:
        return (f"Shader({self.device.name.strip()!r} on {self.device.platform.name.strip()!r}, "
                f"target={self.target!r})")

    @property
    def fast_rsqrt_kind(self) -> int:
        """kernels/common.h RSQRT_KIND of this device's fast kernels (a probe, once): which
        reciprocal square root their light loop uses; the error bounds depend on it."""
        if self._fast_rsqrt_kind is None:
            self._fast_rsqrt_kind = precision_mod.rsqrt_kind(self.context, "fast", self.target)
        return self._fast_rsqrt_kind

    @property
    def has_fp64(self) -> bool:
        return "cl_khr_fp64" in self.device.extensions

    # -- G-buffer pass ------------------------------------------------------------------------
    def rasterize(self, scene: MeshScene, camera: Camera, near: float | None = None,
                  atomics: str = "auto", queue: Queue = None, wait_for: Events = None
                  ) -> RasterGBuffer:
        """Rasterise a MeshScene (pp.load_scene) for a pp.Camera into a RasterGBuffer (a
        DeviceGBuffer: shade it directly; material ids index scene.materials, -1 = background;
        camera-relative, origin = the camera position; `.depth`, `.triangle_id`, `.to_host()`
        read it back). near: the near-plane distance (default: 1e-6 of the scene's far
        extent); atomics: "auto", "int64" or "int32" (pyphongcl/passes/raster.py). Blocking."""
        return rasterize(self, scene, camera, near=near, atomics=atomics, queue=queue,
                         wait_for=wait_for)

    def shadow_maps(self, scene: MeshScene, lights: LightSets, size: int = 2048, pcf: int = 3,
                    bias: float | None = None, normal_offset: float | None = None,
                    bounds: tuple[ArrayLike, ArrayLike] | None = None, queue: Queue = None,
                    wait_for: Events = None) -> list[ShadowMap] | list[list[ShadowMap]]:
        """Shadow maps of a MeshScene for `lights` (a light set: a list of one ShadowMap per
        light; a list of sets: one such list per set), rasterised depth-only into one device
        buffer (pyphongcl/passes/shadow_depth.py; conventions in pyphongcl/shadows.py): directional
        lights orthographic, fitted to the scene's box (or `bounds`, (lo, hi)); spot lights
        their cone; point lights six cube faces; size x size texels per face; pcf, bias,
        normal_offset: the maps' filter (ShadowMap; None: its defaults). Attach them with
        set.with_shadow_maps(maps) or shadow_maps=maps. Not blocking but for one small
        read-back (the tile lists' length)."""
        from .passes.shadow_depth import make_maps

        return make_maps(self, scene, lights, size=size, pcf=pcf, bias=bias,
                         normal_offset=normal_offset, bounds=bounds, queue=queue,
                         wait_for=wait_for)

    # -- upload --------------------------------------------------------------------------------
    def upload(self, gbuffer: GBufferArg, precision: str = "float32",
               origin: ArrayLike | None = None, queue: Queue = None,
               wait_for: Events = None) -> DeviceGBuffer:
        """Copy `gbuffer` to the device once; the result can be shaded frame after frame.
        precision chooses which planes are made now (float32 serves "float32" and "fast");
        the other type is made on first use. origin: the point subtracted (in float64, on the
        host) from positions and lights before they are rounded to the device type; None
        means the camera position (or, with per-pixel view, the centre of the valid
        positions). (0, 0, 0) shades in world coordinates, losing float32 precision far
        from the origin. Blocking: returns when the data is checked."""
        if isinstance(gbuffer, DeviceGBuffer):
            if gbuffer.context != self.context:
                raise ValueError("gbuffer: uploaded by another Shader (another OpenCL "
                                 "context); upload it to this one")
            return gbuffer
        if not isinstance(gbuffer, GBuffer):
            raise TypeError(f"gbuffer: expected a GBuffer or DeviceGBuffer, got "
                            f"{type(gbuffer).__name__}")
        check_precision(self, precision)
        return upload(self.context, queue or self.queue, gbuffer, real_type(precision), origin,
                      wait_for, on_host_copy=self._count_upload)

    def _count_upload(self):
        self.upload_count += 1

    # -- shading -------------------------------------------------------------------------------
    def variant(self, dev: GBufferArg, materials: Materials, lights: LightSets,
                model: str = "phong", precision: str = "float32",
                energy_conserving: bool = False, culling: bool | str = "auto") -> Variant:
        """The canonical Variant that shading `dev` (a GBuffer or DeviceGBuffer) with these
        inputs compiles. A host GBuffer is uploaded first (its checks decide the variant)."""
        return shader_variant(self, dev, materials, lights, model, precision,
                              energy_conserving, culling)

    @property
    def last_culling_stats(self) -> culling_mod.CullingStats | None:
        """pyphongcl.culling.CullingStats of the last culled frame (reads the per-tile counts
        back, blocking), or None if the last frame was not culled."""
        if not self._frame_tile_lists:
            return None
        return culling_mod.merge_stats([t.stats() for t in self._frame_tile_lists],
                                       self._frame_unranged)

    def light_counts(self, gbuffer: GBufferArg, lights: LightSets, tile: Tile = 16,
                     precision: str = "float32") -> NDArray[np.int32]:
        """(tiles_y, tiles_x) int array: ranged lights (point with range, spot) whose reach can
        touch each tile's valid pixels; 0 for background-only tiles. Runs the culling passes
        on the device only (no shading)."""
        return light_counts(self, gbuffer, lights, tile, precision)

    def enqueue_shade(self, gbuffer: GBufferArg, materials: Materials = None,
                      lights: LightSets = None, ambient_light: ArrayLike = (0.0, 0.0, 0.0),
                      model: str = "phong", precision: str = "float32",
                      background: ArrayLike = (0.0, 0.0, 0.0), energy_conserving: bool = False,
                      queue: Queue = None, wait_for: Events = None,
                      out: DeviceImage | None = None, culling: bool | str = "auto",
                      tile: Tile = 16, tolerance: float | None = None, output: str = "float",
                      error_bound: bool = False) -> tuple[cl.Event, DeviceImage]:
        """Enqueue shading; returns (event, DeviceImage). Nothing here waits for its kernel (the
        small per-frame uploads are blocking writes: on an in-order queue they wait for what
        was enqueued before them). The parameters (precision, tolerance, output, out, culling,
        tile), the frame's decisions and passes: pyphongcl/passes/plan.py. Afterwards
        last_precision is what ran ("auto": e.g. "fast+float64 on 3% of tiles"),
        last_error_bound its bound of the largest absolute error in any channel (None: not
        formed): a-priori (pp.precision), or with error_bound=True and "auto" the frame's own.
        error_bound=True (output "float"): the kernel also computes each pixel's bound of
        |image - float64 reference| (pyphongcl/passes/bound.py), image.bound.get(queue) the (H, W)
        float32 plane; the call then waits for the frame's bound, as "auto" always does."""
        self.last_precision = self.last_error_bound = None
        self.last_tile_lists, self._frame_tile_lists = None, []
        plan = FramePlan(self, gbuffer, materials, lights, ambient_light, model, precision,
                         background, energy_conserving, queue, wait_for, out, culling, tile,
                         tolerance, output, error_bound)
        self._frame_tile_lists, self._frame_unranged = plan.tile_lists, plan.n_unranged
        event, image = plan.run()
        self.last_precision, self.last_error_bound = plan.precision, plan.error_bound
        self.last_tile_lists = plan.tile_lists[0] if plan.tile_lists else None
        return event, image

    def shade(self, gbuffer: GBufferArg, materials: Materials = None, lights: LightSets = None,
              ambient_light: ArrayLike = (0.0, 0.0, 0.0), model: str = "phong",
              precision: str = "float32", background: ArrayLike = (0.0, 0.0, 0.0),
              energy_conserving: bool = False, queue: Queue = None, wait_for: Events = None,
              culling: bool | str = "auto", tile: Tile = 16, out_dtype: DTypeLike | None = None,
              tolerance: float | None = None, output: str = "float", error_bound: bool = False
              ) -> NDArray[Any] | tuple[NDArray[Any], NDArray[np.float32]]:
        """Shade and return the (H, W, 3) image (blocking; see enqueue_shade): float64 for
        precision="float64" (computed and returned in doubles end to end), float32 for
        "float32" and "fast"; out_dtype (np.float32 or np.float64) asks for another type.
        output: "float" (that), "half" (float16), "srgb8" or "linear8" (uint8), encoded on
        the device (enqueue_shade); out_dtype only applies to output="float".
        error_bound=True returns (image, bound): bound the (H, W) float32 per-pixel bound of
        |image - float64 reference| in any channel, computed with the frame (enqueue_shade).

        Inputs are finite (validated), so an inf in the image means a sum of intensities
        beyond the range of the device type (~3.4e38 in float32): reported as a
        RuntimeWarning, never silent."""
        check_host_dtype(output, out_dtype)
        _, image = self.enqueue_shade(gbuffer, materials, lights, ambient_light, model,
                                      precision, background, energy_conserving, queue,
                                      wait_for, culling=culling, tile=tile,
                                      tolerance=tolerance, output=output,
                                      error_bound=error_bound)
        if error_bound:   # image and bound in one read (passes/bound.py)
            assert isinstance(image.bound, BoundPlanes)   # the frame's (error_bound=True)
            img, bound = image.bound.get_with_image(image, out_dtype)
            return checked_image(img), bound
        with np.errstate(over="ignore"):
            img = image.get(out_dtype=out_dtype)
        if img.dtype.kind != "f":   # 8-bit: clamped on the device, nothing can overflow
            return img
        return checked_image(img)
