"""The device-resident result of the visibility pass (pyphongcl/passes/raster.py rasterize).

    dev = rasterize(shader, scene, camera)      # a RasterGBuffer: shade() it
    dev.depth, dev.triangle_id                  # (H, W) host arrays, read back on first use
    gbuf = dev.to_host()                        # host GBuffer, + .depth, .triangle_id
"""

from __future__ import annotations

from typing import NoReturn, Optional

import numpy as np
import pyopencl as cl
from numpy.typing import NDArray

from ..gbuffer import GBuffer
from ..layout import PIXEL_BITS, pixel_plane_offsets
from ..scene import Camera
from .raster_visibility import resolve_arrays
from .upload import DeviceGBuffer

__all__ = ["RasterGBuffer"]


class RasterGBuffer(DeviceGBuffer):
    """A rasterised G-buffer on the device: a DeviceGBuffer (shade it directly) whose float32
    planes the raster pass wrote, camera-relative with origin = camera_position = the camera's
    position; material ids index the scene's materials (-1 background).

    Also: camera, near, big_triangles, atomics (the path used: "int64" or "int32"), timings
    ({phase: ms} when the queue profiles, else None);
    `depth` and `triangle_id` ((H, W) float32 view depth, +inf on background; int32 triangle
    index, -1 on background), read back from the device on first use; `to_host()`, the host
    GBuffer with `.depth` and `.triangle_id` (what rasterize returned before it stayed on the
    device). The frame's key buffer and the scene's device copy stay alive with it.
    A textured scene's G-buffer also holds per-pixel diffuse planes (pixel_channels
    ("diffuse",)): each material's diffuse colour times its texture's sample, at the time of
    the call; the shading then takes kd from them, and ka, ks, n from its material table."""

    def __init__(self, frame, planes32, make_planes, pixel_channels=()):
        super().__init__(frame.context, frame.height, frame.width, frame.camera.position,
                         frame.camera.position, pixel_channels, False, False, True,
                         make_planes, planes={np.dtype(np.float32): planes32})
        self._frame = frame
        self.camera: Camera = frame.camera
        self.near: float = frame.near
        self.big_triangles: int = frame.big_triangles
        self.atomics: str = "int64" if frame.key64 else "int32"
        self.timings: Optional[dict[str, float]] = None
        self._host_keys: Optional[tuple[NDArray[np.float32], NDArray[np.int32]]] = None

    #: the host GBuffer's array fields: a RasterGBuffer holds them on the device
    _HOST_FIELDS = ("position", "normal", "view", "material_id", "ambient", "diffuse",
                    "specular", "shininess", "ambient_light")

    def __getattr__(self, name: str) -> NoReturn:
        # called only for names the object does not have: code written for the host GBuffer
        # rasterize returned before gets a pointer to what replaced it
        if name in RasterGBuffer._HOST_FIELDS:
            raise AttributeError(
                f"RasterGBuffer has no host array {name!r}: it stays on the device (shade it "
                f"directly); gbuf.to_host().{name} reads it back (a host GBuffer)")
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def _keys(self) -> tuple[NDArray[np.float32], NDArray[np.int32]]:
        if self._host_keys is None:
            f = self._frame
            host = np.empty(f.npix if f.key64 else 2 * f.npix,
                            np.uint64 if f.key64 else np.uint32)
            cl.enqueue_copy(f.queue, host, f.keys, wait_for=f.events, is_blocking=True)
            if f.key64:
                tri = (host & np.uint64(0xFFFFFFFF)).astype(np.uint32)
                zbits = (host >> np.uint64(32)).astype(np.uint32)
            else:
                zbits, tri = host[:f.npix], host[f.npix:]
            hit = tri != np.uint32(0xFFFFFFFF)
            depth = zbits.view(np.float32) * np.float32(f.scale)   # as the resolve: exact
            depth[~hit] = np.inf
            tid = tri.view(np.int32).copy()
            tid[~hit] = -1
            depth, tid = depth.reshape(f.height, f.width), tid.reshape(f.height, f.width)
            depth.setflags(write=False)
            tid.setflags(write=False)
            self._host_keys = (depth, tid)
        return self._host_keys

    @property
    def depth(self) -> NDArray[np.float32]:
        """(H, W) float32 view depth along camera.forward, +inf on background (read-only)."""
        return self._keys()[0]

    @property
    def triangle_id(self) -> NDArray[np.int32]:
        """(H, W) int32 index into scene.triangles, -1 on background (read-only)."""
        return self._keys()[1]

    def to_host(self) -> GBuffer:
        """The host GBuffer of this frame (position float64 world: the camera + the float32
        camera-relative position; interpolated normal, un-normalised; material_id, -1
        background; camera_position; for a textured scene the per-pixel diffuse, float32, 0 on
        background), with `.depth` and `.triangle_id` attached: the arrays of
        rasterize_arrays for the same scene and camera. Blocking."""
        out, _, _ = resolve_arrays(self._frame)
        diffuse = None
        if "diffuse" in self.pixel_channels:   # the planes the textured resolve wrote
            planes = self.planes(np.float32)
            host = np.empty((3, self.plane), np.float32)
            at = pixel_plane_offsets(PIXEL_BITS["diffuse"])["diffuse"] * self.plane * 4
            cl.enqueue_copy(self._frame.queue, host, planes["pixel_material"],
                            src_offset=at, wait_for=self._frame.events, is_blocking=True)
            diffuse = np.ascontiguousarray(host[:, :self.npix].T).reshape(
                self.height, self.width, 3)
        gbuf = GBuffer(position=out["position"], normal=out["normal"],
                       camera_position=self.camera.position, material_id=out["material_id"],
                       diffuse=diffuse)
        # extra attributes on the host GBuffer, which declares no such fields
        gbuf.depth = out["depth"]   # type: ignore[attr-defined]
        gbuf.triangle_id = out["triangle_id"]   # type: ignore[attr-defined]
        return gbuf

    def __repr__(self) -> str:
        return (f"RasterGBuffer({self.height}x{self.width}, background={self.has_background}, "
                f"max_id={self.max_id})")
