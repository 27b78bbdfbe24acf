"""Shadow-map benchmark: a ~100k-triangle scene, a few shadowed lights and many unshadowed ones.

    python -m bench.shadows [--size 1280x720] [--map 2048] [--lights 1024] [--repeats 7]
                            [--kinds directional,spot,spot,spot] [--pcf 3] [--precision fast]

Scene: bench.raster's (five 20480-triangle icospheres over a ground plane, 102,402 triangles),
its camera, rasterised once into a device-resident G-buffer (shader.rasterize). Lights:
--lights ranged point lights (linear falloff, range for ~30 per 16x16 tile) over the spheres,
culled by tiles, and --kinds shadowed lights (directional: a low sun; spot: 35 degree cones
over the spheres; point: above them), each with a --map x --map shadow map per face
(shader.shadow_maps: one call, one buffer) and a --pcf x --pcf filter. Blinn-Phong, n = 32.

Per repeat (medians and ranges, ms; wall clock, blocking):
  gbuffer   shader.rasterize(scene, camera): the G-buffer pass (not a shadow cost)
  maps      shader.shadow_maps(scene, lights): every map, built (and waited for)
  shade     shader.shade(...) with the shadowed lights, image back in host memory
  plain     the same lights without maps (the frame without shadows)
  phases    the depth pass's kernels (OpenCL profiling): setup, scan, bin, raster
The shadow cost, built each frame: maps + (shade - plain), its share of the frame
gbuffer + maps + shade; reused (maps made once): shade - plain of the frame gbuffer + shade,
and of the shading frame alone (shade). Target (README "Shadows"): <= 50% both ways.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import pyopencl as cl

import pyphongcl as pp
from bench.raster import bench_scene
from pyphongcl.passes import shadow_depth as shadow_pass
from pyphongcl.scene import Camera

CAMERA = dict(position=(0.0, 3.0, 7.5), look_at=(0.0, 0.6, -0.5), fov_y=45.0)
#: the ranged lights' box (over and around the spheres) and range at 1024 lights
AIR = ((-7.0, 0.2, -5.0), (7.0, 3.0, 4.0))
RANGE_1024 = 1.6


def ranged_lights(count, seed=1):
    rng = np.random.default_rng(seed)
    lo, hi = np.array(AIR[0]), np.array(AIR[1])
    pos = lo + rng.uniform(size=(count, 3)) * (hi - lo)
    r = RANGE_1024 * (1024.0 / count) ** (1.0 / 3.0)
    hue = rng.uniform(0, 1, count)
    colour = 0.5 + 0.5 * np.cos(2 * np.pi * (hue[:, None] + np.array([0, 1 / 3, 2 / 3])))
    intensity = colour / colour.sum(axis=1, keepdims=True) * 0.3
    return pp.PointLights(pos, intensity, range=r, falloff="linear", falloff_start=r / 4)


def shadowed_lights(kinds):
    """The shadowed light sets for `kinds` (directional / spot / point), one light each."""
    sets, spot = [], 0
    spots = [(-4.6, 4.5, 1.5), (0.0, 5.0, 2.0), (4.6, 4.5, 1.5), (-2.3, 4.0, 2.5),
             (2.3, 4.0, 2.5)]
    for kind in kinds:
        if kind == "directional":
            sets.append(pp.DirectionalLights([(0.5, -0.6, -0.45)], [(0.5, 0.48, 0.45)]))
        elif kind == "spot":
            p = np.array(spots[spot % len(spots)])
            target = np.array([p[0] * 0.8, 1.0, -0.5])
            sets.append(pp.SpotLights([p], [target - p], [(0.6, 0.6, 0.55)], inner_angle=25,
                                      outer_angle=35))
            spot += 1
        elif kind == "point":
            sets.append(pp.PointLights([(1.2, 3.5, 1.0)], [(0.5, 0.5, 0.5)]))
        else:
            raise SystemExit(f"--kinds: unknown light kind {kind!r}")
    return sets


def _ms(f, repeats):
    out, walls = None, []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = f()
        walls.append((time.perf_counter() - t0) * 1e3)
    return walls, out


def _fmt(walls):
    return f"{statistics.median(walls):8.1f}  ({min(walls):.1f}-{max(walls):.1f})"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m bench.shadows",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--map", type=int, default=2048, help="texels per map side (default 2048)")
    ap.add_argument("--lights", type=int, default=1024, help="unshadowed ranged lights")
    ap.add_argument("--kinds", default="directional,spot,spot,spot",
                    help="the shadowed lights, comma-separated (directional, spot, point)")
    ap.add_argument("--pcf", type=int, default=3)
    ap.add_argument("--precision", default="fast")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--spheres", type=int, default=5)
    ap.add_argument("--subdivisions", type=int, default=5)
    args = ap.parse_args(argv)
    w, h = (int(x) for x in args.size.lower().split("x"))

    shader = pp.Shader()
    scene = bench_scene(args.spheres, args.subdivisions)
    camera = Camera(width=w, height=h, **CAMERA)
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    sets = shadowed_lights(kinds)
    many = ranged_lights(args.lights)
    mats = [pp.Material(diffuse=(0.6, 0.6, 0.6), specular=(0.3, 0.3, 0.3), shininess=32.0)] * 4
    kw = dict(model="blinn-phong", precision=args.precision, ambient_light=(0.03, 0.03, 0.03))
    print(f"device: {shader.device.name.strip()} | {shader.device.platform.version.strip()} | "
          f"target {shader.target}")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"scene: {scene.triangle_count} triangles, {w}x{h}; {args.lights} ranged lights; "
          f"shadowed: {', '.join(kinds)}, {args.map}^2 per face, pcf {args.pcf}; "
          f"{args.precision}")

    dev = shader.rasterize(scene, camera)                 # warm-up: build, scene upload
    maps = shader.shadow_maps(scene, sets, size=args.map, pcf=args.pcf)
    lit = [s.with_shadow_maps(m) for s, m in zip(sets, maps)]
    shader.shade(dev, mats, lit + [many], **kw)
    shader.shade(dev, mats, sets + [many], **kw)
    stats = shader.last_culling_stats
    if stats is not None:
        print(f"ranged lights per tile: mean {stats.mean_lights_per_tile:.0f}, max "
              f"{stats.max_lights_per_tile}")

    def build():
        made = shader.shadow_maps(scene, sets, size=args.map, pcf=args.pcf)
        made[0][0]._device.events[0].wait()
        return made

    prof_q = cl.CommandQueue(shader.context,
                             properties=cl.command_queue_properties.PROFILING_ENABLE)
    phases = {k: [] for k in ("setup", "scan", "bin", "raster")}
    for _ in range(3):
        shader.shadow_maps(scene, sets, size=args.map, pcf=args.pcf, queue=prof_q)
        prof_q.finish()
        for k in phases:
            e = shadow_pass.last_phases[k]
            phases[k].append((e.profile.end - e.profile.start) * 1e-6)
    t_gbuf, t_maps, t_shade, t_plain = [], [], [], []
    for _ in range(args.repeats):   # interleaved: the machine's load drifts
        t_gbuf += _ms(lambda: shader.rasterize(scene, camera), 1)[0]
        walls, maps = _ms(build, 1)
        t_maps += walls
        lit = [s.with_shadow_maps(m) for s, m in zip(sets, maps)]
        t_shade += _ms(lambda: shader.shade(dev, mats, lit + [many], **kw), 1)[0]
        t_plain += _ms(lambda: shader.shade(dev, mats, sets + [many], **kw), 1)[0]
    med = statistics.median
    print(f"ms, median (range) of {args.repeats}:")
    print(f"  gbuffer   {_fmt(t_gbuf)}")
    print(f"  maps      {_fmt(t_maps)}   kernels: " + ", ".join(
        f"{k} {med(v):.1f}" for k, v in phases.items()))
    print(f"  shade     {_fmt(t_shade)}   (with the shadowed lights)")
    print(f"  plain     {_fmt(t_plain)}   (the same lights without maps)")
    sample = [t_shade[i] - t_plain[i] for i in range(args.repeats)]
    lookup = med(sample)
    built = med(t_maps) + lookup
    frame_built = med(t_gbuf) + med(t_maps) + med(t_shade)
    frame_reused = med(t_gbuf) + med(t_shade)
    print(f"shadow cost, maps built each frame: {built:.1f} ms = "
          f"{100 * built / frame_built:.0f}% of the frame (gbuffer + maps + shade, "
          f"{frame_built:.1f} ms)")
    print(f"shadow cost, maps reused: {lookup:.1f} ms (shade - plain, range "
          f"{min(sample):.1f}..{max(sample):.1f}) = {100 * lookup / frame_reused:.0f}% of "
          f"gbuffer + shade ({frame_reused:.1f} ms), {100 * lookup / med(t_shade):.0f}% of "
          f"shade alone")


if __name__ == "__main__":
    main()
