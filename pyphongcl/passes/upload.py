"""Upload pass: a host or pyopencl-array GBuffer -> a DeviceGBuffer in the planar layout the
shading and culling kernels read (kernels/gbuffer.cl: ids, planar channels, checks).

    dev = upload(context, queue, gbuf, np.float32, origin=None)
    planes = dev.planes(np.float32)          # DevicePlanes: buffers by name + what the checks found

A DeviceGBuffer's geometry and features are fixed when it is built: its size, the camera-relative
origin, which per-pixel channels it packs. The planes of one real type (float32 planes serve
"float32" and "fast", float64 planes "float64") are made once, on first use, and each
DevicePlanes is immutable: its buffers and the facts its checks found (largest material id,
background present, which channels hold a positive value, non-finite pixels turned background).

Layout (pyphongcl/layout.py): every plane holds `plane` = npix rounded up to PLANE_PAD reals;
position carries PLANE_PAD reals of slack after its 3 planes and ids after its plane
(kernels/cull.cl reads whole vectors from any valid pixel on); ids are -1 on background and
padding; per-pixel material channels are packed in layout.PIXEL_CHANNELS order.
"""

from __future__ import annotations

import types
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Optional, cast

import numpy as np
import numpy.typing as npt
import pyopencl as cl

from .. import _cl, spec
from ..device import target_for
from ..gbuffer import GBuffer, is_device_array
from .._validate import plain
from ..layout import (PIXEL_BITS, PIXEL_CHANNELS, PLANE_PAD, UPLOAD_COUNTERS,
                      pixel_plane_offsets)

#: pixels a planarize16 work-item holds (kernels/gbuffer16.cl: float16 / double16); planes are
#: padded to PLANE_PAD pixels, a multiple of it, so the launch covers every plane exactly
PLANARIZE16_PIXELS = 16
assert PLANE_PAD % PLANARIZE16_PIXELS == 0

#: largest image: 10 per-pixel material planes of 2^27 pixels stay below 2^31 elements
MAX_PIXELS = 2**27 - 64

_COUNTERS = UPLOAD_COUNTERS.offset


#: the OpenCL C type name of a plane type -> its precision name (pyphongcl/spec.py gbuffer)
_MODE = {"float": "float32", "double": "float64"}


class DevicePlanes(Mapping):
    """The device buffers of one real type (a read-only mapping: name -> cl.Buffer) and what
    the upload's checks found: max_id, has_background, positive {channel: bool},
    nonfinite_count (pixels turned background by nonfinite="background"), maximum {channel:
    an upper bound of its largest value on valid pixels} (None: not known, e.g. rasterised),
    zero_view (a valid pixel may have a zero view vector: per-pixel view of length 0, or the
    camera exactly at the point)."""

    def __init__(self, dtype, buffers, max_id, has_background, positive, nonfinite_count,
                 maximum=None, zero_view=False):
        self.dtype = np.dtype(dtype)
        self._buffers = types.MappingProxyType(dict(buffers))
        self.max_id, self.has_background = int(max_id), bool(has_background)
        self.positive = types.MappingProxyType(dict(positive))
        self.maximum = None if maximum is None else types.MappingProxyType(dict(maximum))
        self.zero_view = bool(zero_view)
        self.nonfinite_count = int(nonfinite_count)

    def __getitem__(self, name):
        return self._buffers[name]

    def __iter__(self):
        return iter(self._buffers)

    def __len__(self):
        return len(self._buffers)

    def __setattr__(self, name, value):
        if "nonfinite_count" in self.__dict__:
            raise AttributeError("DevicePlanes is immutable")
        object.__setattr__(self, name, value)


class DeviceGBuffer:
    """A G-buffer resident on one OpenCL context, in the planar layout of kernels/phong.cl.

    Made by `Shader.upload` (or `Shader.rasterize`). Attributes: height, width, npix, plane,
    origin (the float64 point subtracted from positions and lights), scale (the power of two
    that then multiplies them: the device frame is (x - origin) * scale, see frame_scale),
    camera_position (in world
    coordinates, or None with per-pixel view), pixel_channels, view_per_pixel,
    ambient_per_pixel, has_ids; source (the host GBuffer, or None); has_background, max_id, nonfinite_count and positive of the planes made
    first. `planes(dtype)` makes the planes of another real type on first use.
    """

    def __init__(self, context, height, width, origin, camera_position, pixel_channels,
                 view_per_pixel, ambient_per_pixel, has_ids, make_planes, planes=None,
                 scale=1.0):
        self.context: cl.Context = context
        #: material ids index a table (else every valid pixel is material 0)
        self.has_ids: bool = bool(has_ids)
        self.height: int = int(height)
        self.width: int = int(width)
        self.npix: int = self.height * self.width
        self.plane: int = _cl.round_up(self.npix, PLANE_PAD)
        self.origin: npt.NDArray[np.float64] = np.array(origin, np.float64)
        self.origin.setflags(write=False)
        #: None until the first planes are made (upload: frame_scale of their extent)
        self.scale: Optional[float] = None if scale is None else float(scale)
        if self.scale is not None and (self.scale <= 0 or np.frexp(self.scale)[0] != 0.5):
            raise ValueError(f"scale: expected a power of two, got {float(scale)!r}")
        self.camera_position: Optional[npt.NDArray[np.float64]] = (
            None if camera_position is None else np.array(camera_position, np.float64))
        self.pixel_channels: tuple[str, ...] = tuple(pixel_channels)
        self.view_per_pixel: bool = bool(view_per_pixel)
        self.ambient_per_pixel: bool = bool(ambient_per_pixel)
        self.source: Optional[GBuffer] = None
        self._make_planes: Callable[..., DevicePlanes] = make_planes
        self._planes: dict[np.dtype[Any], DevicePlanes] = dict(planes or {})
        self._first: Optional[DevicePlanes] = next(iter(self._planes.values()), None)

    def planes(self, dtype: npt.DTypeLike, queue: Optional[cl.CommandQueue] = None,
               wait_for: Optional[Sequence[cl.Event]] = None) -> DevicePlanes:
        """The DevicePlanes of real type `dtype` (float32 or float64), made on first use."""
        dtype = np.dtype(dtype)
        if dtype not in self._planes:
            self._planes[dtype] = self._make_planes(dtype, queue, wait_for)
            if self._first is None:
                self._first = self._planes[dtype]
        return self._planes[dtype]

    def has_planes(self, dtype: npt.DTypeLike) -> bool:
        """Whether the planes of real type `dtype` are made already (planes() is then free)."""
        return np.dtype(dtype) in self._planes

    def _found(self) -> DevicePlanes:
        # the planes made first; None only before any planes are made (upload makes its
        # planes at once), where reading a finding fails as before, on None
        return cast(DevicePlanes, self._first)

    # the checks' findings, of the planes made first
    @property
    def has_background(self) -> bool:
        return self._found().has_background

    @property
    def max_id(self) -> int:
        return self._found().max_id

    @property
    def nonfinite_count(self) -> int:
        return self._found().nonfinite_count

    @property
    def positive(self) -> Mapping[str, bool]:
        return self._found().positive

    @property
    def camera_relative(self) -> npt.NDArray[np.float64]:
        """The camera position in the device frame (zeros with per-pixel view)."""
        if self.camera_position is None:
            return np.zeros(3)
        return self.to_frame(self.camera_position)

    def to_frame(self, points: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """World points (..., 3) in the device frame (points - origin) * scale, float64: exact
        scaling (a power of two) of the float64 difference."""
        # scale is None only until the first planes fix it (upload makes them at once)
        return (np.asarray(points, np.float64) - self.origin) * cast(float, self.scale)

    def __repr__(self) -> str:
        return (f"DeviceGBuffer({self.height}x{self.width}, per-pixel={self.pixel_channels}, "
                f"background={self.has_background})")


def default_origin(gbuf, origin):
    """The float64 origin of the camera-relative frame: `origin`, else the camera position,
    else (per-pixel view) the centre of the valid positions' bounds (0 for device inputs)."""
    if origin is not None:
        o = np.asarray(origin, dtype=np.float64)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise ValueError(f"origin: expected 3 finite coordinates, got {plain(origin)}")
        return o
    if gbuf.camera_position is not None:
        return np.array(gbuf.camera_position, dtype=np.float64)
    if not gbuf.on_device:
        valid = gbuf.valid_mask()
        pts = gbuf.position[valid] if valid.any() else np.zeros((1, 3))
        return 0.5 * (pts.min(axis=0) + pts.max(axis=0)).astype(np.float64)
    return np.zeros(3)


def frame_scale(extent):
    """The power of two that brings a scene of `extent` (the largest |coordinate| of its valid
    positions and camera relative to the origin) near 1 in the device frame: 2^-round(log2 E).

    Phong shading is scale invariant, but float32 is not: a scene 1e-19 across has |L|^2 near
    1e-40, flushed to 0, and one 1e20 across overflows |L|^2. Positions, the camera and the
    lights are therefore multiplied by this power of two: positions on the device, right after
    their rounding to the device type (kernels/gbuffer.cl scale_planes), the camera and the
    lights on the host in float64. A power of two scales exactly (barring under- and
    overflow), so a unit scene shades as before, and a scene of any size from 1e-20 to 1e20
    shades as a unit scene does. The extent is the upload check's largest |position| (no host
    pass over the pixels)."""
    if not (np.isfinite(extent) and extent > 0):
        return 1.0
    return float(2.0 ** -round(np.log2(extent)))


def upload(context, queue, gbuf, dtype, origin=None, wait_for=None, on_host_copy=None):
    """A DeviceGBuffer of `gbuf` with its planes of `dtype` made now (blocking: returns when
    the checks have run). on_host_copy: called once per host array copied to the device."""
    if not isinstance(gbuf, GBuffer):
        raise TypeError(f"gbuffer: expected a GBuffer or DeviceGBuffer, got "
                        f"{type(gbuf).__name__}")
    if gbuf.height * gbuf.width > MAX_PIXELS:
        # kernels index buffers of up to 10 planes with 32-bit ints
        raise ValueError(f"gbuffer: {gbuf.height}x{gbuf.width} is too large (at most "
                         f"2^27 = {MAX_PIXELS} pixels, e.g. 16384x8192)")
    pixel_channels = tuple(c for c, _ in PIXEL_CHANNELS if getattr(gbuf, c) is not None)
    dev = None

    def make(dt, q, waits):
        q = q or queue
        try:
            return _planarize(context, q, gbuf, dev, np.dtype(dt), waits, on_host_copy)
        except BaseException:
            q.finish()  # kernels may still read host arrays used in place (_host_source)
            raise

    o = default_origin(gbuf, origin)
    dev = DeviceGBuffer(context, gbuf.height, gbuf.width, o, gbuf.camera_position,
                        pixel_channels, gbuf.view is not None, gbuf.ambient_light is not None,
                        gbuf.material_id is not None, make, scale=None)
    dev.source = gbuf
    dev.planes(dtype, queue, wait_for)
    return dev


def _planarize(ctx, q, gbuf, dev, dtype, wait_for, on_host_copy):
    """Run kernels/gbuffer.cl: ids, planar channels, checks. One sync, at the end."""
    mf = cl.mem_flags
    plane, npix = dev.plane, dev.npix
    out_t = "double" if dtype == np.float64 else "float"
    device = ctx.devices[0]
    has_fp64 = "cl_khr_fp64" in device.extensions
    # 16 pixels a work-item in explicit vectors where the shading kernels take that shape too
    # (kernels/gbuffer16.cl planarize16: PoCL runs the one-pixel kernel scalar, 7-9 ns a pixel)
    vectors = target_for(device) == "cpu"
    waits = list(wait_for or [])
    kept: list[cl.Buffer] = []  # host arrays read in place: alive until the kernels have run (the end, or make)

    def src_buffer(arr, host_dtype):
        if is_device_array(arr):
            if arr.context != ctx:
                raise ValueError("gbuffer: device arrays belong to another OpenCL context")
            if arr.dtype == np.float64 and not has_fp64:
                raise ValueError(f"gbuffer: float64 device arrays need cl_khr_fp64, which "
                                 f"{device.name.strip()} lacks")
            return arr.data, arr.dtype
        # a finite float64 beyond float32's range becomes inf here, silently: the checks
        # count it with the non-finite pixels, and their error says what it may have been
        with np.errstate(over="ignore"):
            host = np.ascontiguousarray(arr, dtype=host_dtype)
        if on_host_copy is not None:
            on_host_copy()
        return _host_source(ctx, host, kept), host.dtype

    counters = {}

    def new_counters(name):
        c = np.zeros(UPLOAD_COUNTERS.size, np.int32)
        counters[name] = (c, cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=c))
        return counters[name][1]

    plain = spec.gbuffer("float32", "float32")
    ids = cl.Buffer(ctx, mf.READ_WRITE, (plane + PLANE_PAD) * 4)
    id_src = (src_buffer(gbuf.material_id, np.int32)[0] if gbuf.material_id is not None
              else _cl.dummy(ctx))
    events = [_cl.kernel(ctx, plain, "resolve_ids")(
        q, plane, wait_for=waits, src=id_src, has_src=int(gbuf.material_id is not None),
        npix=npix, plane=plane, ids=ids, counters=new_counters("ids"))]
    bad = cl.Buffer(ctx, mf.READ_WRITE, plane)
    # a numpy scalar is a one-element buffer to pyopencl; its stubs name arrays only
    events.append(cl.enqueue_fill_buffer(q, bad, np.uint8(0), 0, plane,  # type: ignore[arg-type]
                                         wait_for=waits))

    def planarize(name, arr, channels, dst, dst_offset=0, scale_pow2=False, count_zero=False):
        origin = (0.0, 0.0, 0.0)
        if is_device_array(arr) or (has_fp64 and np.asarray(arr).dtype == np.float64):
            # read as they are (a float64 host array in place, on a CPU device), the origin
            # subtracted and the rounding to the real type on the device, in the input type:
            # the host pass over a float64 copy cost more than the kernel (960x600: ~10 ms)
            buf, in_dtype = src_buffer(arr, None if is_device_array(arr) else np.float64)
            if name == "position":
                origin = tuple(dev.origin)
        else:
            host = arr
            if name == "position":  # float64 shift on the host, then the real type
                host = np.asarray(arr, np.float64) - dev.origin
            buf, in_dtype = src_buffer(host, dtype)
        in_t = "double" if in_dtype == np.float64 else "float"
        program = spec.gbuffer(_MODE[in_t], _MODE[out_t],
                               "gbuffer16.cl" if vectors else "gbuffer.cl")
        o = [np.dtype(in_dtype).type(x) for x in origin]
        assert channels in (1, 3)   # planarize16's two shapes
        kernel, items = (("planarize16", plane // PLANARIZE16_PIXELS) if vectors
                         else ("planarize", plane))
        events.append(_cl.kernel(ctx, program, kernel)(
            q, items, wait_for=events, src=buf, channels=channels, npix=npix, plane=plane,
            ox=o[0], oy=o[1], oz=o[2], scale_pow2=int(scale_pow2),
            count_zero=int(count_zero), ids=ids, dst=dst,
            dst_offset=dst_offset, bad=bad, counters=new_counters(name)))

    item = dtype.itemsize
    planes = {"ids": ids}
    planes["position"] = cl.Buffer(ctx, mf.READ_WRITE, (3 * plane + PLANE_PAD) * item)
    planarize("position", gbuf.position, 3, planes["position"], count_zero=True)
    planes["normal"] = cl.Buffer(ctx, mf.READ_WRITE, 3 * plane * item)
    planarize("normal", gbuf.normal, 3, planes["normal"], scale_pow2=True)
    if gbuf.view is not None:
        planes["view"] = cl.Buffer(ctx, mf.READ_WRITE, 3 * plane * item)
        planarize("view", gbuf.view, 3, planes["view"], scale_pow2=True, count_zero=True)
    widths = dict(PIXEL_CHANNELS)
    offsets = pixel_plane_offsets(sum(PIXEL_BITS[c] for c in dev.pixel_channels))
    n_mat_planes = sum(widths[c] for c in dev.pixel_channels)
    if n_mat_planes:
        planes["pixel_material"] = cl.Buffer(ctx, mf.READ_WRITE, n_mat_planes * plane * item)
        for c in dev.pixel_channels:
            planarize(c, getattr(gbuf, c), widths[c], planes["pixel_material"],
                      offsets[c] * plane)
    if gbuf.ambient_light is not None:
        planes["ambient_light"] = cl.Buffer(ctx, mf.READ_WRITE, 3 * plane * item)
        planarize("ambient_light", gbuf.ambient_light, 3, planes["ambient_light"])

    cl.wait_for_events(events)
    for host, buf in counters.values():
        cl.enqueue_copy(q, host, buf, is_blocking=True)
    if dev.scale is None:   # the first planes fix the device frame's scale (frame_scale)
        top = counters["position"][0][_COUNTERS["max_id"]]
        extent = float(np.array([max(int(top), 0)], np.int32).view(np.float32)[0])
        if dev.camera_position is not None:
            extent = max(extent, float(np.max(np.abs(dev.camera_position - dev.origin))))
        dev.scale = frame_scale(extent)
    if dev.scale != 1.0:
        n = 3 * plane + PLANE_PAD
        _cl.kernel(ctx, spec.gbuffer(_MODE[out_t], _MODE[out_t]), "scale_planes")(
            q, n, dst=planes["position"], n=n, s=dtype.type(dev.scale)).wait()
    return _checked_planes(ctx, q, gbuf, dev, dtype, planes, counters, bad)


def _checked_planes(ctx, q, gbuf, dev, dtype, planes, counters, bad):
    """Raise on what the checks found, or turn non-finite pixels into background; the
    DevicePlanes with the findings."""
    id_c = counters["ids"][0]
    max_id = int(id_c[_COUNTERS["max_id"]]) if gbuf.material_id is not None else 0
    has_background = bool(id_c[_COUNTERS["any"]])
    channels = {name: c for name, (c, _) in counters.items() if name != "ids"}
    nonfinite = {name: int(c[_COUNTERS["nonfinite"]]) for name, c in channels.items()}
    total_bad = sum(nonfinite.values())
    nonfinite_count = gbuf.nonfinite_count or 0
    if total_bad:
        first = next(n for n, v in nonfinite.items() if v)
        if gbuf.nonfinite_policy != "background":
            beyond = ("" if dtype == np.float64 else
                      ", or finite values beyond float32's range (|x| > 3.4e38), which "
                      "precision='float64' keeps")
            raise ValueError(f"{first}: {nonfinite[first]} non-finite pixel(s) (NaN or "
                             f"Inf{beyond}) on non-background pixels")
        _cl.kernel(ctx, spec.gbuffer(), "apply_bad")(
            q, dev.npix, bad=bad, npix=dev.npix, ids=planes["ids"]).wait()
        has_background = True
        nonfinite_count += total_bad
    positive, maximum = {}, {}
    # a zero view vector somewhere (kernels/phong.cl VIEW_ZERO): a zero per-pixel view, or the
    # camera exactly at a valid pixel (a zero position in the camera-relative frame; with
    # another origin that cannot be seen here, so assumed possible)
    if gbuf.view is not None:
        zero_view = bool(channels["view"][_COUNTERS["negative"]])
    elif np.array_equal(dev.origin, np.asarray(gbuf.camera_position, np.float64)):
        zero_view = bool(channels["position"][_COUNTERS["negative"]])
    else:
        zero_view = True
    for name, c in channels.items():
        if name in ("position", "normal", "view"):
            continue
        if c[_COUNTERS["negative"]]:
            raise ValueError(f"{name}: {int(c[_COUNTERS['negative']])} negative value(s) on "
                             "non-background pixels; must be >= 0")
        positive[name] = bool(c[_COUNTERS["any"]])
        # the float32 bits of the largest value, rounded to nearest: one ulp up bounds it
        top = np.array([max(int(c[_COUNTERS["max_id"]]), 0)], np.int32).view(np.float32)[0]
        maximum[name] = float(top) * (1 + 2.0 ** -23)
    return DevicePlanes(dtype, planes, max_id, has_background, positive, nonfinite_count,
                        maximum, zero_view)


def _host_source(ctx, host, kept):
    """A read-only buffer of the C-contiguous host array `host`, which one upload kernel reads.

    On a CPU device (its memory is the host's) an aligned array is used in place,
    CL_MEM_USE_HOST_PTR: no copy (PoCL reads it where it is). Elsewhere, and for unaligned or
    empty arrays, CL_MEM_COPY_HOST_PTR copies it. Only the upload kernels read these
    buffers, and the upload waits for them; `kept` holds the in-place ones until then (pyopencl
    drops its reference to the array with the Buffer, not when the kernel has run). The
    DeviceGBuffer's own planes are never host memory: they are the kernels' output, in the
    planar layout."""
    mf = cl.mem_flags
    in_place = (host.nbytes > 0 and host.flags.c_contiguous and host.flags.aligned
                and all(d.type & cl.device_type.CPU for d in ctx.devices))
    if not in_place:
        return cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=host)
    buf = cl.Buffer(ctx, mf.READ_ONLY | mf.USE_HOST_PTR, hostbuf=host)
    kept.append(buf)
    return buf
