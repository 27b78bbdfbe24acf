"""Rasteriser benchmark: the G-buffer pass (pyphongcl.raster) of a ~100k-triangle mesh.

    python -m bench.raster [--size 1920x1080] [--spheres 5] [--subdivisions 5] [--repeats 9]
                           [--atomics auto|int64|int32]

Scene: `--spheres` icospheres (trimesh.creation.icosphere, 20480 triangles each at
subdivisions=5, smooth normals) in a row over a two-triangle ground plane that runs behind the
camera (big triangles crossing the near plane: the tiled kernel). Device: PYPHONGCL_DEVICE.

Per pass, after one warm-up call (program build and first run), the median of --repeats calls:
  wall        rasterize_arrays() end to end: host prep, upload, kernels, readback (blocking)
  host_prep   float64 -> float32 camera-relative corners, normals, camera block (NumPy)
  upload      the scene arrays to the device
  clear       key buffer fill
  setup_small raster_setup: per-triangle setup + rasterising the small triangles
  big         raster_big: the tiled kernel for triangles with > SMALL_AREA pixels in their box
  visibility  setup_small + big (the kernel time of the visibility buffer)
  resolve     raster_resolve: per-pixel attributes
  readback    position, normal, depth, ids to the host
The phases are OpenCL profiling times (queue with PROFILING_ENABLE).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import pyopencl as cl

import pyphongcl as pp
from pyphongcl.meshes import MeshScene
from pyphongcl.raster import rasterize_arrays
from pyphongcl.scene import Camera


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


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m bench.raster", description=__doc__.split("\n")[0])
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--spheres", type=int, default=5)
    ap.add_argument("--subdivisions", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--atomics", default="auto", choices=("auto", "int64", "int32"))
    args = ap.parse_args(argv)
    w, h = (int(x) for x in args.size.lower().split("x"))

    shader = pp.Shader()
    queue = cl.CommandQueue(shader.context,
                            properties=cl.command_queue_properties.PROFILING_ENABLE)
    scene = bench_scene(args.spheres, args.subdivisions)
    camera = Camera((0.0, 3.0, 7.5), (0.0, 0.6, -0.5), fov_y=45.0, width=w, height=h)
    print(f"device: {shader.device.name.strip()} | {shader.device.platform.version.strip()}")
    print(f"scene: {scene.triangle_count} triangles, {w}x{h}, atomics={args.atomics}")

    t0 = time.perf_counter()
    out = rasterize_arrays(shader, scene, camera, atomics=args.atomics, queue=queue)
    print(f"first call (build + run): {(time.perf_counter() - t0) * 1e3:.0f} ms; "
          f"{np.count_nonzero(out['triangle_id'] >= 0)} pixels covered, "
          f"{out['big_triangles']} big triangles")
    walls, phases = [], {}
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        out = rasterize_arrays(shader, scene, camera, atomics=args.atomics, queue=queue)
        walls.append((time.perf_counter() - t0) * 1e3)
        for k, v in out["timings"].items():
            phases.setdefault(k, []).append(v)
    print(f"median of {args.repeats} (ms):")
    print(f"  {'wall':<12}{statistics.median(walls):9.2f}")
    for k in ("host_prep", "upload", "clear", "setup_small", "big", "visibility", "resolve",
              "readback"):
        print(f"  {k:<12}{statistics.median(phases[k]):9.2f}")
    vis = statistics.median(phases["visibility"])
    res = statistics.median(phases["resolve"])
    print(f"  G-buffer kernels (clear + visibility + resolve): "
          f"{statistics.median(phases['clear']) + vis + res:.2f} ms")


if __name__ == "__main__":
    main()
