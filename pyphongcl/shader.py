"""Shader: owns an OpenCL context and queue, the built kernel variants, and device G-buffers.

    shader = Shader()                       # device choice: pyphongcl.device
    dev = shader.upload(gbuf)               # device-resident G-buffer, reused frame after frame
    img = shader.shade(dev, materials, lights, precision="fast")   # (H, W, 3) float32
    event, image = shader.enqueue_shade(dev, materials, lights, queue=q, wait_for=[...])
    img = shader.shade(dev, materials, ranged_lights, culling="auto", tile=16)  # tiled culling
    shader.last_culling_stats                # per-tile light counts of the last culled frame

Ranged point lights and spot lights (pyphongcl.lights) are shaded by a loop of their own;
with culling (pyphongcl.culling) each 16-pixel work-item loops only over its tile's list.

Programs are built once per (context, variant) and memoised for the life of the process (PoCL
also caches the binaries on disk, in POCL_CACHE_DIR). `shade` uploads only what changed per
call: the lights, the material table and two colours, all small.
"""

from __future__ import annotations

import re
import threading
import warnings
from pathlib import Path

import numpy as np
import pyopencl as cl

from . import device as device_mod
from .gbuffer import GBuffer, is_device_array
from . import culling as culling_mod
from .lights import FALLOFFS, RangedLights, collect_lights
from .materials import collect_materials, material_table
from .variants import (PRECISIONS, SRC_CONST, SRC_PIXEL, SRC_TABLE, Variant)
from ._validate import rgb

#: work-items per work-group. PoCL's default (NULL local size) picks 4096 and runs 2x slower;
#: PoCL also recompiles per local size, so it is fixed. Each work-item shades 16 (8) pixels.
LOCAL_SIZE = 64
#: planes are padded to a multiple of this many pixels (a multiple of every LANES)
PAD = 16
#: point lights farther than this from the camera-relative origin are shaded as directional
#: lights: float32 |L|^2 would overflow near 1.8e19; at 2^60 (1.2e18) the direction across a
#: scene of extent E changes by E / 1.2e18 radians, far below float32 resolution for E < 1e10.
FAR_LIGHT = 2.0 ** 60

_KERNEL_DIRS = (Path(__file__).resolve().parent / "kernels",          # installed wheel
                Path(__file__).resolve().parent.parent / "kernels")   # source checkout


#: largest image: 10 per-pixel material planes of 2^27 pixels stay below 2^31 elements
MAX_PIXELS = 2**27 - 64


def kernel_dir():
    for d in _KERNEL_DIRS:
        if (d / "phong.cl").is_file():
            return d
    raise RuntimeError(f"pyphongcl kernels not found in {[str(d) for d in _KERNEL_DIRS]}")


_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$', re.M)


def load_source(name):
    """Kernel source with its local #include "..." files inlined (once each), so the source
    string alone identifies a build: no include path, no stale cache when a header changes."""
    root, seen = kernel_dir(), set()

    def expand(fname):
        if fname in seen:
            return ""
        seen.add(fname)
        text = (root / fname).read_text()
        return _INCLUDE.sub(lambda m: expand(m.group(1)), text)

    return expand(name)


_PROGRAMS = {}
_PROGRAMS_LOCK = threading.Lock()


def build_program(context, name, options):
    """The Program for (context, kernel file, options), built once and memoised."""
    key = (context.int_ptr, name, tuple(options))
    with _PROGRAMS_LOCK:
        entry = _PROGRAMS.get(key)
        if entry is None:
            try:
                prg = cl.Program(context, load_source(name)).build(options=list(options))
            except cl.RuntimeError as exc:
                raise RuntimeError(f"building kernels/{name} with {' '.join(options)} "
                                   f"failed:\n{exc}") from exc
            entry = (context, prg, {})  # keep the context alive as long as its programs
            _PROGRAMS[key] = entry
        return entry


def _kernel(context, name, options, kernel_name):
    _, prg, kernels = build_program(context, name, options)
    k = kernels.get(kernel_name)
    if k is None:
        k = kernels[kernel_name] = cl.Kernel(prg, kernel_name)
    return k


def _real(precision):
    return np.float64 if precision == "float64" else np.float32


def _round_up(n, m):
    return (n + m - 1) // m * m


class DeviceImage:
    """A shaded image in device memory: (H, W, 3) interleaved, dtype float32 or float64."""

    def __init__(self, queue, buffer, height, width, dtype, event):
        self.queue, self.buffer, self.height, self.width = queue, buffer, height, width
        self.dtype, self.event = np.dtype(dtype), event

    def get(self, queue=None, wait_for=None):
        """Copy to the host (blocking) as an (H, W, 3) float32 array."""
        q = queue or self.queue
        npix = self.height * self.width
        host = np.empty((npix, 3), dtype=self.dtype)
        waits = [self.event] + list(wait_for or [])
        cl.enqueue_copy(q, host, self.buffer, wait_for=waits, is_blocking=True)
        return host.reshape(self.height, self.width, 3).astype(np.float32, copy=False)


class DeviceGBuffer:
    """A G-buffer resident on a Shader's device, in the planar layout of kernels/phong.cl.

    Made by `Shader.upload`. Holds planes per real type (float32 planes serve "float32" and
    "fast", float64 planes "float64"); a second type is made from the source on first use.
    """

    _PIXEL_MATERIAL = ("ambient", "diffuse", "specular", "shininess")

    def __init__(self, shader, gbuf, origin=None):
        self.shader, self.source = shader, gbuf
        self.height, self.width = gbuf.height, gbuf.width
        self.npix = self.height * self.width
        if self.npix > MAX_PIXELS:
            # kernels index buffers of up to 10 planes with 32-bit ints
            raise ValueError(f"gbuffer: {self.height}x{self.width} is too large (at most "
                             f"2^27 = {MAX_PIXELS} pixels, e.g. 16384x8192)")
        self.plane = _round_up(self.npix, PAD)
        self.view_per_pixel = gbuf.view is not None
        self.ambient_per_pixel = gbuf.ambient_light is not None
        self.pixel_channels = tuple(c for c in self._PIXEL_MATERIAL
                                    if getattr(gbuf, c) is not None)
        if origin is not None:
            self.origin = np.asarray(origin, dtype=np.float64)
            if self.origin.shape != (3,) or not np.all(np.isfinite(self.origin)):
                raise ValueError(f"origin: expected 3 finite coordinates, got {origin!r}")
        elif gbuf.camera_position is not None:
            self.origin = np.array(gbuf.camera_position, dtype=np.float64)
        elif not gbuf.on_device:
            # camera-relative frame unknown: use the centre of the valid positions' bounds
            valid = gbuf.valid_mask()
            pts = gbuf.position[valid] if valid.any() else np.zeros((1, 3))
            self.origin = 0.5 * (pts.min(axis=0) + pts.max(axis=0)).astype(np.float64)
        else:
            self.origin = np.zeros(3)
        self._planes = {}
        self.nonfinite_count = gbuf.nonfinite_count
        self.max_id = 0
        self.has_background = False
        self.positive = {}

    def planes(self, dtype, queue=None, wait_for=None):
        """The device buffers for real type `dtype`, uploading them on first use."""
        dtype = np.dtype(dtype)
        if dtype not in self._planes:
            self._planes[dtype] = self.shader._prepare(self, dtype, queue, wait_for)
        return self._planes[dtype]

    def __repr__(self):
        return (f"DeviceGBuffer({self.height}x{self.width}, per-pixel={self.pixel_channels}, "
                f"background={self.has_background})")


class Shader:
    """Deferred Phong/Blinn-Phong shading on one OpenCL device.

    device: None (PYPHONGCL_DEVICE, else first GPU, else first CPU; see pyphongcl.device), a
    selection string in PYPHONGCL_DEVICE syntax, or a pyopencl Device, Context or
    CommandQueue. Not thread-safe: use one Shader per thread.
    """

    def __init__(self, device=None, light_block=256, tile_capacity=None):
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
        if int(light_block) != light_block or light_block < 0:
            raise ValueError(f"light_block: expected an integer >= 0, got {light_block!r}")
        #: lights summed per block before adding to the total (kernels/phong.cl); 0 = one sum
        self.light_block = int(light_block)
        self.upload_count = 0  # G-buffer plane uploads (tests assert frames do not re-upload)
        if tile_capacity is not None and (int(tile_capacity) != tile_capacity
                                          or tile_capacity < 1):
            raise ValueError(f"tile_capacity: expected an integer >= 1, got {tile_capacity!r}")
        #: ranged lights a tile's list holds (pyphongcl.culling); past it, brute force
        self.tile_capacity = (culling_mod.DEFAULT_CAPACITY if tile_capacity is None
                              else int(tile_capacity))
        #: pyphongcl.culling.TileLists of the last culled frame (None: not culled)
        self.last_tile_lists = None
        mf = cl.mem_flags
        self._dummy = cl.Buffer(self.context, mf.READ_WRITE, 64)

    def __repr__(self):
        return f"Shader({self.device.name.strip()!r} on {self.device.platform.name.strip()!r})"

    @property
    def has_fp64(self):
        return "cl_khr_fp64" in self.device.extensions

    # -- G-buffer pass ------------------------------------------------------------------------
    def rasterize(self, scene, camera, near=None, atomics="auto", queue=None, wait_for=None):
        """Rasterise a MeshScene (pp.load_scene) for a pp.Camera into a GBuffer whose material
        ids index scene.materials (-1 = background), with `.depth` and `.triangle_id` arrays
        attached. near: the near-plane distance (default: 1e-6 of the scene's far extent);
        atomics: "auto", "int64" or "int32" (see pyphongcl/raster.py). Blocking."""
        from .raster import rasterize

        return rasterize(self, scene, camera, near=near, atomics=atomics, queue=queue,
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
            if gbuffer.shader is not self:
                raise ValueError("gbuffer: uploaded by another Shader; upload it to this one")
            return gbuffer
        if not isinstance(gbuffer, GBuffer):
            raise TypeError(f"gbuffer: expected a GBuffer or DeviceGBuffer, got "
                            f"{type(gbuffer).__name__}")
        self._check_precision(precision)
        dev = DeviceGBuffer(self, gbuffer, origin)
        dev.planes(_real(precision), queue, wait_for)
        return dev

    def _prepare(self, dev, dtype, queue, wait_for):
        """Run kernels/gbuffer.cl: ids, planar channels, checks. One sync, at the end."""
        q = queue or self.queue
        gbuf, ctx, mf = dev.source, self.context, cl.mem_flags
        plane, npix = dev.plane, dev.npix
        out_t = "double" if dtype == np.float64 else "float"
        waits = list(wait_for or [])
        gsize = (_round_up(plane, LOCAL_SIZE),)
        lsize = (LOCAL_SIZE,)

        def src_buffer(arr, host_dtype):
            if is_device_array(arr):
                if arr.context != ctx:
                    raise ValueError("gbuffer: device arrays belong to another OpenCL context")
                if arr.dtype == np.float64 and not self.has_fp64:
                    raise ValueError(f"gbuffer: float64 device arrays need cl_khr_fp64, which "
                                     f"{self.device.name.strip()} lacks")
                return arr.data, arr.dtype
            host = np.ascontiguousarray(arr, dtype=host_dtype)
            self.upload_count += 1
            return cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=host), host.dtype

        counters = []

        def new_counters():
            c = np.zeros(4, np.int32)
            buf = cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=c)
            counters.append((c, buf))
            return buf

        # the planes carry PAD elements of slack: kernels/cull.cl reads whole vectors from
        # any valid pixel on
        ids = cl.Buffer(ctx, mf.READ_WRITE, (plane + PAD) * 4)
        if gbuf.material_id is not None:
            id_src, _ = src_buffer(gbuf.material_id, np.int32)
        else:
            id_src = self._dummy
        id_counters = new_counters()
        k = _kernel(ctx, "gbuffer.cl", ("-DIN_T=float", "-DOUT_T=float"), "resolve_ids")
        evt = k(q, gsize, lsize, id_src, np.int32(gbuf.material_id is not None),
                np.int32(npix), np.int32(plane), ids, id_counters, wait_for=waits)
        events = [evt]
        bad = cl.Buffer(ctx, mf.READ_WRITE, plane)
        evt = cl.enqueue_fill_buffer(q, bad, np.uint8(0), 0, plane, wait_for=waits)
        events.append(evt)

        channel_counters = {}

        def planarize(name, arr, channels, dst, dst_offset=0, origin=(0.0, 0.0, 0.0),
                      scale_pow2=False):
            if is_device_array(arr):
                buf, in_dtype = src_buffer(arr, None)
            else:
                host = arr
                if name == "position":  # float64 shift on the host, then the real type
                    host = np.asarray(arr, np.float64) - dev.origin
                buf, in_dtype = src_buffer(host, dtype)
                origin = (0.0, 0.0, 0.0)
            in_t = "double" if in_dtype == np.float64 else "float"
            opts = (f"-DIN_T={in_t}", f"-DOUT_T={out_t}")
            if "double" in (in_t, out_t):
                opts += ("-DUSE_FP64",)
            k = _kernel(ctx, "gbuffer.cl", opts, "planarize")
            cnt = new_counters()
            channel_counters[name] = len(counters) - 1
            o = [np.dtype(in_dtype).type(x) for x in origin]
            e = k(q, gsize, lsize, buf, np.int32(channels), np.int32(npix), np.int32(plane),
                  o[0], o[1], o[2], np.int32(scale_pow2), ids, dst, np.int32(dst_offset),
                  bad, cnt, wait_for=events)
            events.append(e)

        item = dtype.itemsize
        planes = {"ids": ids}
        planes["position"] = cl.Buffer(ctx, mf.READ_WRITE, (3 * plane + PAD) * item)
        planarize("position", gbuf.position, 3, planes["position"], origin=tuple(dev.origin))
        planes["normal"] = cl.Buffer(ctx, mf.READ_WRITE, 3 * plane * item)
        planarize("normal", gbuf.normal, 3, planes["normal"], scale_pow2=True)
        if gbuf.view is not None:
            planes["view"] = cl.Buffer(ctx, mf.READ_WRITE, 3 * plane * item)
            planarize("view", gbuf.view, 3, planes["view"], scale_pow2=True)
        n_mat_planes = sum(1 if c == "shininess" else 3 for c in dev.pixel_channels)
        if n_mat_planes:
            planes["pixel_material"] = cl.Buffer(ctx, mf.READ_WRITE, n_mat_planes * plane * item)
            offset = 0
            for c in dev.pixel_channels:
                ch = 1 if c == "shininess" else 3
                planarize(c, getattr(gbuf, c), ch, planes["pixel_material"], offset * plane)
                offset += ch
        if gbuf.ambient_light is not None:
            planes["ambient_light"] = cl.Buffer(ctx, mf.READ_WRITE, 3 * plane * item)
            planarize("ambient_light", gbuf.ambient_light, 3, planes["ambient_light"])

        cl.wait_for_events(events)
        for host, buf in counters:
            cl.enqueue_copy(q, host, buf, is_blocking=True)
        self._check_counters(dev, gbuf, counters, channel_counters, ids, bad, q)
        return planes

    def _check_counters(self, dev, gbuf, counters, channel_counters, ids, bad, queue):
        id_c = counters[0][0]
        dev.max_id = int(id_c[3]) if gbuf.material_id is not None else 0
        dev.has_background = bool(id_c[2])
        nonfinite = {name: int(counters[i][0][0]) for name, i in channel_counters.items()}
        total_bad = sum(nonfinite.values())
        if total_bad:
            first = next(n for n, v in nonfinite.items() if v)
            if gbuf.nonfinite_policy != "background":
                raise ValueError(f"{first}: {nonfinite[first]} non-finite pixel(s) (NaN or "
                                 f"Inf) on non-background pixels")
            k = _kernel(self.context, "gbuffer.cl", ("-DIN_T=float", "-DOUT_T=float"),
                        "apply_bad")
            k(queue, (_round_up(dev.npix, LOCAL_SIZE),), (LOCAL_SIZE,), bad,
              np.int32(dev.npix), ids).wait()
            dev.has_background = True
            if dev.nonfinite_count is None:
                dev.nonfinite_count = 0
            dev.nonfinite_count += total_bad
        elif dev.nonfinite_count is None:
            dev.nonfinite_count = 0
        for name, i in channel_counters.items():
            if name in ("position", "normal", "view"):
                continue
            if counters[i][0][1]:
                raise ValueError(f"{name}: {int(counters[i][0][1])} negative value(s) on "
                                 "non-background pixels; must be >= 0")
            dev.positive[name] = bool(counters[i][0][2])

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
        table, (pp, pi), (dl, di), rl = self._scene_arrays(dev, materials, lights, model)
        return self._variant(dev, table, pi, di, model, precision, energy_conserving, rl,
                             self._use_culling(culling, rl))

    @property
    def last_culling_stats(self):
        """pyphongcl.culling.CullingStats of the last culled frame (reads the per-tile counts
        back, blocking), or None if the last frame was not culled."""
        return None if self.last_tile_lists is None else self.last_tile_lists.stats()

    def light_counts(self, gbuffer, lights, tile=16, precision="float32"):
        """(tiles_y, tiles_x) int array: ranged lights (point with range, spot) whose reach can
        touch each tile's valid pixels; 0 for background-only tiles. Runs the culling passes
        on the device only (no shading)."""
        self._check_precision(precision)
        dev = self.upload(gbuffer, precision=precision)
        planes = dev.planes(_real(precision))
        _, (pp, pi), (dl, di), rl = self._scene_arrays(dev, None, lights, "phong",
                                                       need_table=False)
        lists = culling_mod.build_tile_lists(self, dev, planes, rl, _real(precision),
                                             culling_mod.tile_shape(tile), self.tile_capacity,
                                             self.queue, None, len(pp) + len(dl))
        return lists.stats().counts

    @staticmethod
    def _use_culling(culling, rl):
        if culling not in (True, False, "auto"):
            raise ValueError(f"culling: expected 'auto', True or False, got {culling!r}")
        if len(rl) == 0 or culling is False:
            return False
        return culling is True or len(rl) >= culling_mod.AUTO_MIN_LIGHTS

    def _scene_arrays(self, dev, materials, lights, model, need_table=True):
        (pp, pi), (dl, di), rl = collect_lights(lights, ranged=True)
        if not need_table:
            return None, (pp, pi), (dl, di), rl.select(rl.intensity.max(axis=1, initial=0) > 0)
        mats = collect_materials(materials)
        needs_table = len(dev.pixel_channels) < 4
        if dev.source.material_id is not None and needs_table:
            if dev.max_id >= max(len(mats), 1):
                raise ValueError(f"material_id: ids go up to {dev.max_id} but "
                                 f"{len(mats)} material(s) were given")
        table = material_table(mats[: dev.max_id + 1] if mats else mats, model)
        # a light with zero intensity adds nothing: leave it out of the loop
        rl = rl.select(rl.intensity.max(axis=1, initial=0.0) > 0)
        keep = pi.max(axis=1, initial=0.0) > 0
        pp, pi = pp[keep], pi[keep]
        keep = di.max(axis=1, initial=0.0) > 0
        dl, di = dl[keep], di[keep]
        # far point lights become directional (FAR_LIGHT), in the camera-relative frame
        rel = pp - dev.origin
        dist = np.linalg.norm(rel, axis=1)
        far = dist > FAR_LIGHT
        if np.any(far):
            dl = np.concatenate([dl, rel[far] / dist[far, None]])
            di = np.concatenate([di, pi[far]])
            pp, pi = pp[~far], pi[~far]
        return table, (pp, pi), (dl, di), rl

    def _variant(self, dev, table, point_int, dir_int, model, precision, energy_conserving,
                 ranged=None, tiled=False):
        if ranged is None:
            ranged = RangedLights.empty()
        def source(channel, rows):
            if channel in dev.pixel_channels:
                return SRC_PIXEL
            vals = table[rows]
            return SRC_CONST if np.all(vals == vals[:, :1]) else SRC_TABLE

        def present(channel, rows):
            if channel in dev.pixel_channels:
                return dev.positive.get(channel, True)
            return bool(np.any(table[rows] > 0))

        n_src = source("shininess", slice(9, 10))
        shininess_int = None
        if n_src == SRC_CONST and float(table[9, 0]).is_integer():
            shininess_int = int(table[9, 0])
        return Variant(
            precision=precision, model=model,
            has_point=len(point_int) > 0, has_directional=len(dir_int) > 0,
            has_diffuse=present("diffuse", slice(3, 6)),
            has_specular=present("specular", slice(6, 9)),
            ka_src=source("ambient", slice(0, 3)), kd_src=source("diffuse", slice(3, 6)),
            ks_src=source("specular", slice(6, 9)), n_src=n_src,
            shininess_int=shininess_int, ambient_per_pixel=dev.ambient_per_pixel,
            has_background=dev.has_background, view_per_pixel=dev.view_per_pixel,
            energy_conserving=bool(energy_conserving),
            light_block=self.light_block, has_ranged=len(ranged) > 0,
            range_linear=bool(np.any(ranged.kind == FALLOFFS.index("linear"))),
            range_invsq=bool(np.any(ranged.kind == FALLOFFS.index("inverse-square"))),
            has_spot=bool(np.any(ranged.is_spot)), tiled=bool(tiled),
            pixel_planes=sum(bit for bit, c in zip((1, 2, 4, 8), DeviceGBuffer._PIXEL_MATERIAL)
                             if c in dev.pixel_channels)).canonical()

    def enqueue_shade(self, gbuffer, materials=None, lights=None, ambient_light=(0.0, 0.0, 0.0),
                      model="phong", precision="float32", background=(0.0, 0.0, 0.0),
                      energy_conserving=False, queue=None, wait_for=None, out=None,
                      culling="auto", tile=16):
        """Enqueue shading; returns (event, DeviceImage). Nothing here waits for the kernel.

        out: a DeviceImage from an earlier call of the same size and precision, whose buffer
        is reused (no allocation per frame); the caller orders its reads by the events.
        culling: "auto" (tiled culling from culling.AUTO_MIN_LIGHTS ranged lights on), True
        (always, when there are ranged lights), False (brute force over every light); tile:
        the tile size, an int or (width, height) in pixels (pyphongcl.culling)."""
        if model not in ("phong", "blinn-phong"):
            raise ValueError(f"model: expected 'phong' or 'blinn-phong', got {model!r}")
        self._check_precision(precision)
        if not isinstance(energy_conserving, (bool, np.bool_)):
            raise TypeError("energy_conserving: expected True or False")
        ia = rgb("ambient_light", ambient_light)
        bg = rgb("background", background)
        dev = self.upload(gbuffer, precision=precision, queue=queue, wait_for=wait_for)
        real = _real(precision)
        planes = dev.planes(real, queue, wait_for)
        tile = culling_mod.tile_shape(tile)
        table, (pp, pi), (dl, di), rl = self._scene_arrays(dev, materials, lights, model)
        tiled = self._use_culling(culling, rl)
        variant = self._variant(dev, table, pi, di, model, precision, energy_conserving, rl,
                                tiled)

        ctx, mf, q = self.context, cl.mem_flags, queue or self.queue

        def const_buffer(arr):
            arr = np.ascontiguousarray(arr, dtype=real)
            if arr.size == 0:
                return self._dummy
            return cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=arr)

        point = np.concatenate([(pp - dev.origin).T, pi.T]) if len(pp) else np.zeros((6, 0))
        direc = np.concatenate([dl.T, di.T]) if len(dl) else np.zeros((6, 0))
        cam = dev.source.camera_position
        camera = np.zeros(3) if cam is None else np.asarray(cam, np.float64) - dev.origin
        nbytes = dev.plane * 3 * np.dtype(real).itemsize
        if out is None:
            out = cl.Buffer(ctx, mf.READ_WRITE, nbytes)
        elif not isinstance(out, DeviceImage):
            raise TypeError(f"out: expected a DeviceImage, got {type(out).__name__}")
        elif (out.buffer.size != nbytes or out.dtype != real or out.buffer.context != ctx
              or (out.height, out.width) != (dev.height, dev.width)):
            raise ValueError(f"out: a {out.height}x{out.width} {np.dtype(out.dtype).name} "
                             f"image cannot hold this {dev.height}x{dev.width} "
                             f"{np.dtype(real).name} result")
        else:
            out = out.buffer
        ranged = self._ranged_planes(rl, dev.origin) if len(rl) else np.zeros((0, 0))
        with np.errstate(over="ignore"):
            # inf is meant where it occurs: r^2 of an unbounded spot, 1/r^4 of a tiny range
            ranged_buf = const_buffer(ranged)
        waits = list(wait_for or [])
        self.last_tile_lists = None
        tile_args = (self._dummy, self._dummy, np.int32(0), np.int32(0), np.int32(0))
        if tiled:
            lists = culling_mod.build_tile_lists(self, dev, planes, rl, real, tile,
                                                 self.tile_capacity, q, waits,
                                                 len(pp) + len(dl))
            self.last_tile_lists = lists
            waits = lists.events[-1:]
            tile_args = (lists.counts, lists.lists, np.int32(lists.capacity),
                         np.int32(lists.tiles_x), np.int32(tile[1]))
        kernel = _kernel(ctx, "phong.cl", variant.build_options(), "shade")
        n_groups = dev.plane // variant.lanes
        args = (np.int32(n_groups), np.int32(dev.plane), planes["position"], planes["normal"],
                planes.get("view", self._dummy), planes["ids"],
                planes.get("pixel_material", self._dummy), const_buffer(table),
                np.int32(table.shape[1]), planes.get("ambient_light", self._dummy),
                const_buffer(point), np.int32(point.shape[1]),
                const_buffer(direc), np.int32(direc.shape[1]),
                const_buffer(np.concatenate([ia, bg, camera])), out,
                ranged_buf, np.int32(ranged.shape[1]),
                tile_args[0], tile_args[1], tile_args[2], np.int32(dev.width),
                np.int32(dev.npix), np.int32(tile[0]), tile_args[4], tile_args[3])
        kernel.set_args(*args)
        event = cl.enqueue_nd_range_kernel(q, kernel, (_round_up(n_groups, LOCAL_SIZE),),
                                           (LOCAL_SIZE,), wait_for=waits)
        return event, DeviceImage(q, out, dev.height, dev.width, real, event)

    @staticmethod
    def _ranged_planes(rl, origin):
        """The RANGED_PLANES (18) x K float64 planes of kernels/phong.cl's ranged loop."""
        k = len(rl)
        lin = rl.kind == FALLOFFS.index("linear")
        inv = rl.kind == FALLOFFS.index("inverse-square")
        r = rl.range
        span = np.where(lin, r - rl.falloff_start, 1.0)
        with np.errstate(over="ignore"):
            r2 = r * r                                     # inf for an unbounded spot
        out = np.zeros((18, k))
        out[0:3] = (rl.position - origin).T
        out[3:6] = rl.intensity.T
        out[6] = r2
        out[7] = np.where(lin, 1.0 / span, 0.0)            # linear: a = 1 / (r - s)
        out[8] = np.where(lin, r / span, 1.0)              #         b = r / (r - s)
        out[9] = np.where(inv, 1.0 / np.where(inv, r2 * r2, 1.0), 0.0)   # 1 / r^4
        out[10] = inv
        dmin2 = np.where(inv, rl.min_distance ** 2, 1.0)
        out[11] = np.where(inv, 1.0 / dmin2, 1.0)
        out[12] = np.where(inv, dmin2, 0.0)
        out[13:16] = rl.direction.T
        out[16] = rl.cos_outer
        out[17] = rl.spot_scale
        return out

    def shade(self, gbuffer, materials=None, lights=None, ambient_light=(0.0, 0.0, 0.0),
              model="phong", precision="float32", background=(0.0, 0.0, 0.0),
              energy_conserving=False, queue=None, wait_for=None, culling="auto", tile=16):
        """Shade and return the (H, W, 3) float32 image (blocking; see enqueue_shade).

        Inputs are finite (validated), so an inf in the image means a sum of intensities
        beyond the float32 range (~3.4e38): reported as a RuntimeWarning, never silent.
        """
        _, image = self.enqueue_shade(gbuffer, materials, lights, ambient_light, model,
                                      precision, background, energy_conserving, queue,
                                      wait_for, culling=culling, tile=tile)
        with np.errstate(over="ignore"):
            img = image.get()
        # one max() pass (no NaN can occur; an overflow is +inf): counted only if present
        overflow = 0 if np.isfinite(img.max(initial=0.0)) else np.count_nonzero(~np.isfinite(img))
        if overflow:
            warnings.warn(f"{overflow} image value(s) overflowed float32 (> 3.4e38): the "
                          "light intensities sum beyond the float32 range; scale them down",
                          RuntimeWarning, stacklevel=2)
        return img
