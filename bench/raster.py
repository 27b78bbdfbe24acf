"""Rasteriser benchmark: the G-buffer pass (pyphongcl.passes.raster) of a ~100k-triangle mesh.

    python -m bench.raster [--size 1920x1080] [--spheres 5] [--subdivisions 5] [--repeats 9]
                           [--atomics auto|int64|int32] [--one-triangle]

Scene: `--spheres` icospheres (trimesh.creation.icosphere, 20480 triangles each at
subdivisions=5, smooth normals) in a row over a two-triangle ground plane that runs behind the
camera (big triangles crossing the near plane: the tiled kernel). --one-triangle: a single small
triangle in view instead (the fixed cost of a call). Device: PYPHONGCL_DEVICE.

Per path, after one warm-up call (program build, first run, scene upload), the median of
--repeats calls (ms):
  rasterize   shader.rasterize(): the device-resident G-buffer, ready to shade (blocking)
  to_host     its host copy (RasterGBuffer.to_host(): GBuffer + depth + triangle ids)
  arrays      rasterize_arrays() end to end: the raw host arrays (blocking)
and the phases of rasterize() (OpenCL profiling, queue with PROFILING_ENABLE):
  host_prep   camera block, extent, near (the scene's own arrays are uploaded once per scene)
  upload      camera-relative float32 corners (raster_corners, or host + copy without fp64)
  clear       key buffer fill
  setup_small raster_setup: per-triangle setup + rasterising the small triangles
  big         raster_big: the tiled kernel for triangles with > SMALL_AREA pixels in their box
  visibility  setup_small + big (the kernel time of the visibility buffer)
  resolve     raster_resolve_planar + raster_resolve_counts: the planes the shading kernel reads
  readback    the resolve's four counters
and the in-run write bandwidth: an enqueue_fill_buffer of the G-buffer's bytes (float32
planes) after each of --repeats more rasterize calls, and the paired ratios rasterize / write.
With a pyphongcl whose rasterize returns a host GBuffer (before the device-resident pass) the
same harness times that path: rasterize = host GBuffer, upload = Shader.upload of it.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import pyopencl as cl

import pyphongcl as pp
from pyphongcl.meshes import MeshScene
from pyphongcl.scene import Camera

try:
    from pyphongcl.passes.raster import rasterize_arrays
except ImportError:   # a pyphongcl from before passes/raster.py (baseline runs)
    from pyphongcl.raster import rasterize_arrays


def bench_scene(spheres=5, subdivisions=5):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    corner = m.vertices[m.faces]                  # (f, 3, 3), unit sphere: normal = position
    tris, nrms, ids = [], [], []
    for i in range(spheres):
        centre = np.array([(i - (spheres - 1) / 2) * 2.3, 1.0, -0.6 * abs(i - spheres // 2)])
        tris.append(corner + centre)
        nrms.append(corner)
        ids.append(np.full(len(corner), 1 + i % 3, np.int32))
    g = 40.0
    ground = np.array([[(-g, 0, g), (g, 0, g), (g, 0, -g)], [(-g, 0, g), (g, 0, -g), (-g, 0, -g)]])
    tris.append(ground)
    nrms.append(np.tile((0.0, 1.0, 0.0), (2, 3, 1)))
    ids.append(np.zeros(2, np.int32))
    mats = [pp.Material(diffuse=(0.5, 0.5, 0.5)) for _ in range(4)]
    return MeshScene(np.concatenate(tris), np.concatenate(nrms), np.concatenate(ids), mats)


def one_triangle_scene():
    """One small triangle in front of the bench camera."""
    tri = np.array([[[-0.3, 0.5, 0.0], [0.3, 0.5, 0.0], [0.0, 1.0, 0.0]]])
    nrm = np.tile((0.0, 0.0, 1.0), (1, 3, 1))
    return MeshScene(tri, nrm, np.zeros(1, np.int32), [pp.Material(diffuse=(0.5, 0.5, 0.5))])


def gbuffer_bytes(npix):
    """The float32 G-buffer's bytes: position, normal and ids planes with their slack."""
    from pyphongcl.layout import PLANE_PAD

    plane = -(-npix // PLANE_PAD) * PLANE_PAD
    return ((3 * plane + PLANE_PAD) + 3 * plane + (plane + PLANE_PAD)) * 4


def write_paired(shader, queue, nbytes, call, repeats):
    """[(write ms, call ms)]: per repeat, the time of an enqueue_fill_buffer of nbytes (OpenCL
    profiling) right after the wall time of call(); pairs taken close together, since the
    machine's load drifts."""
    buf = cl.Buffer(shader.context, cl.mem_flags.READ_WRITE, nbytes)
    cl.enqueue_fill_buffer(queue, buf, np.float32(0), 0, nbytes).wait()
    pairs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        call()
        wall = (time.perf_counter() - t0) * 1e3
        e = cl.enqueue_fill_buffer(queue, buf, np.float32(0), 0, nbytes)
        e.wait()
        pairs.append(((e.profile.end - e.profile.start) * 1e-6, wall))
    return pairs


def _median_ms(fn, repeats):
    walls = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        walls.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(walls), out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m bench.raster", description=__doc__.split("\n")[0])
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--spheres", type=int, default=5)
    ap.add_argument("--subdivisions", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--atomics", default="auto", choices=("auto", "int64", "int32"))
    ap.add_argument("--one-triangle", action="store_true",
                    help="a single small triangle: the fixed cost of a call")
    args = ap.parse_args(argv)
    w, h = (int(x) for x in args.size.lower().split("x"))

    shader = pp.Shader()
    queue = cl.CommandQueue(shader.context,
                            properties=cl.command_queue_properties.PROFILING_ENABLE)
    scene = one_triangle_scene() if args.one_triangle else bench_scene(args.spheres,
                                                                       args.subdivisions)
    camera = Camera((0.0, 3.0, 7.5), (0.0, 0.6, -0.5), fov_y=45.0, width=w, height=h)
    print(f"device: {shader.device.name.strip()} | {shader.device.platform.version.strip()}")
    print(f"scene: {scene.triangle_count} triangles, {w}x{h}, atomics={args.atomics}")

    def device_call():
        return shader.rasterize(scene, camera, atomics=args.atomics, queue=queue)

    t0 = time.perf_counter()
    dev = device_call()
    first = (time.perf_counter() - t0) * 1e3
    resident = isinstance(dev, pp.DeviceGBuffer)   # else an older pyphongcl's host GBuffer
    host = dev.to_host() if resident else dev
    print(f"first call (build + run): {first:.0f} ms; "
          f"{np.count_nonzero(host.triangle_id >= 0)} pixels covered"
          + (f", {dev.big_triangles} big triangles" if resident else ""))
    del dev, host
    phases = {}

    def timed_device():
        d = device_call()
        for k, v in (getattr(d, "timings", None) or {}).items():
            phases.setdefault(k, []).append(v)
        return d

    rows = []
    wall, last = _median_ms(timed_device, args.repeats)
    rows.append(("rasterize", wall, "device-resident G-buffer" if resident else "host GBuffer"))
    if resident:
        rows.append(("to_host",) + (_median_ms(last.to_host, args.repeats)[0], "its host copy"))
    else:
        rows.append(("upload",) + (_median_ms(lambda g=last: shader.upload(g), args.repeats)[0],
                                   "Shader.upload of it"))
    del last
    rows.append(("arrays", _median_ms(lambda: rasterize_arrays(
        shader, scene, camera, atomics=args.atomics, queue=queue), args.repeats)[0],
        "rasterize_arrays"))
    print(f"median of {args.repeats} (ms):")
    for name, ms, what in rows:
        print(f"  {name:<12}{ms:9.2f}   {what}")
    if phases:
        print("  phases of rasterize():")
        for k in ("host_prep", "upload", "clear", "setup_small", "big", "visibility", "resolve",
                  "readback"):
            print(f"  {k:<12}{statistics.median(phases[k]):9.2f}")
        kern = sum(statistics.median(phases[k]) for k in ("clear", "visibility", "resolve"))
        print(f"  G-buffer kernels (clear + visibility + resolve): {kern:.2f} ms")
    nbytes = gbuffer_bytes(w * h)
    pairs = write_paired(shader, queue, nbytes, device_call, args.repeats)
    write = statistics.median(p[0] for p in pairs)
    ratios = sorted(c / wr for wr, c in pairs)
    print(f"write bandwidth: {nbytes / write * 1e-6:.1f} GB/s (fill of the G-buffer's "
          f"{nbytes / 2 ** 20:.1f} MiB: {write:.2f} ms); rasterize / write, paired: median "
          f"{statistics.median(ratios):.2f} (range {ratios[0]:.2f}-{ratios[-1]:.2f})")


if __name__ == "__main__":
    main()
