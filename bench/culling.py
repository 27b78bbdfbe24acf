"""Tiled light culling benchmark: thousands of ranged point lights over a structured G-buffer.

    python -m bench.culling [--quick] [--out DIR] [--precision fast] [--tiles 8,16,32]

Scene (ray-cast exactly in NumPy, float64): a room - ground plane, back and side walls - with a
grid of spheres, seen by a pinhole camera; per-pixel albedo (diffuse) and specular colours
from a procedural pattern; Blinn-Phong, n = 32; background (sky above the walls) excluded from
the tile bounds. Lights: K ranged point lights with falloff "linear" (falloff_start = r/4)
uniformly in the room's air volume, their common range chosen so that a 16x16 tile's list
holds about TILE_TARGET lights whatever K is (r ~ K^(-1/3)); the reported per-pixel count
(lights whose range reaches the pixel) is 10-60.

Per scene (1280x720 and 1920x1080; 256, 1024, 4096, 16384 lights) and tile size:
  frame ms       median wall time of Shader.shade on the uploaded (device-resident) G-buffer,
                 image back in host memory: host set-up, light upload, culling passes,
                 shading, read-back
  kernel ms      shading kernel alone (OpenCL profiling events)
  build ms       culling passes alone (tile bounds, coarse and fine lists: profiling events),
                 and its share of the frame
  brute ms       the same frame with culling=False (one repeat above BRUTE_REPEAT_MAX_LIGHTS;
                 it is measured, not extrapolated)
  lights/tile    mean (tiles with valid pixels) and max of the per-tile list lengths
  G eval/s       light-pixel evaluations actually performed (list length x valid pixels per
                 tile, CullingStats.evaluations) per second of shading kernel
Writes DIR/culling.json and DIR/culling.txt (default bench/results; --quick: culling-quick.*).

Side by side with ISPC (`--ispc PEER`, the folder of ISPC's examples/cpu/deferred built for
the machine, with its gen_deferred_input.py; --ispc-binary names a rebuilt deferred_shading):
the peer's own scene (its generator writes the ISPC input and the same G-buffer as an .npz),
shaded by both in one run, in alternating rounds (ISPC, then pyphongcl's two formats in
alternating order, each block after one untimed frame). ISPC prints the mean over its frames per
sample in rdtsc "million cycles" (2^20 ticks), converted with the TSC frequency (--tsc-mhz,
else the kernel's "tsc: Detected" line or /proc/cpuinfo where the TSC frequency is known).
pyphongcl: the peer README's equivalent call (per-pixel diffuse = albedo, specular = albedo *
amount * (p + 2) / 8, shininess = p, ranged point lights with linear falloff, Blinn-Phong,
culling on, 16x16 tiles), a full `shade()` from the uploaded G-buffer to an image in host
memory, timed the same way (mean over the sample's frames): output="srgb8" (an 8-bit image,
as ISPC's frame ends) and output="float". Prints medians and ranges over the samples and
the ratio pyphongcl srgb8 / ISPC (median over median, the range of the per-round ratios, and
fastest sample over fastest sample, the figure least moved by other load on a shared
machine); writes DIR/culling-ispc.json and .txt.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyopencl as cl

import pyphongcl as pp
from pyphongcl.scene import Camera, hit_sphere

SIZES = ((1280, 720), (1920, 1080))
LIGHT_COUNTS = (256, 1024, 4096, 16384)
TILES = (8, 16, 32)
#: mean lights per 16x16 tile the light range is sized for
TILE_TARGET = 32
#: brute force is timed once above this many lights (it takes seconds)
BRUTE_REPEAT_MAX_LIGHTS = 1024
ROOM = dict(x=(-12.0, 12.0), y=(0.0, 6.0), z=(-22.0, 4.0))
AIR = dict(x=(-11.5, 11.5), y=(0.3, 4.0), z=(-21.5, 3.0))
SEED = 1


def room_gbuffer(width, height, spheres=64, seed=SEED):
    """Ray-cast the room: ground y = 0, walls x = +-12 and z = -22 (up to y = 6; sky above),
    a grid of spheres on the ground. Returns a GBuffer with per-pixel diffuse and specular."""
    rng = np.random.default_rng(seed)
    cam = Camera(position=(0.0, 4.5, 6.0), look_at=(0.0, 1.0, -10.0), fov_y=60.0, width=width,
                 height=height)
    o, d = cam.position, cam.ray_directions()
    shape = d.shape[:2]
    t_hit = np.full(shape, np.inf)
    normal = np.zeros(d.shape)
    mat = np.full(shape, -1, np.int32)
    ball = np.zeros(shape, bool)

    def plane(axis, value, n, lo_hi=None):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (value - o[axis]) / d[..., axis]
        p = o + np.where(np.isfinite(t), t, 0)[..., None] * d
        hit = (t > 1e-6) & np.isfinite(t) & (t < t_hit)
        if lo_hi is not None:
            hit &= (p[..., 1] >= ROOM["y"][0]) & (p[..., 1] <= ROOM["y"][1])
        t_hit[hit] = t[hit]
        normal[hit] = n
        mat[hit] = 0
        ball[hit] = False

    plane(1, 0.0, (0, 1, 0))
    plane(0, ROOM["x"][0], (1, 0, 0), True)
    plane(0, ROOM["x"][1], (-1, 0, 0), True)
    plane(2, ROOM["z"][0], (0, 0, 1), True)
    side = int(np.ceil(np.sqrt(spheres)))
    for i in range(spheres):
        gx, gz = i % side, i // side
        r = rng.uniform(0.4, 1.0)
        c = np.array([ROOM["x"][0] + 2 + gx * (20.0 / max(side - 1, 1)) + rng.uniform(-0.4, 0.4),
                      r, -20 + gz * (20.0 / max(side - 1, 1)) + rng.uniform(-0.4, 0.4)])
        hit = hit_sphere(o, d, c, r, t_hit, normal)
        mat[hit] = 0
        ball[hit] = True
    valid = np.isfinite(t_hit)
    pos = o + np.where(valid, t_hit, 0.0)[..., None] * d
    # procedural albedo / specular: checker on the planes, a hue per sphere region
    u = np.floor(pos[..., 0]) + np.floor(pos[..., 2]) + np.floor(pos[..., 1])
    checker = (u % 2)[..., None]
    albedo = np.where(ball[..., None], 0.3 + 0.5 * np.abs(np.sin(pos * 1.7)),
                      0.35 + 0.4 * checker * np.array([0.9, 0.8, 0.6]))
    spec = np.where(ball[..., None], 0.6, 0.15 + 0.2 * (1 - checker)) * np.ones(3)
    return pp.GBuffer(position=pos, normal=normal, camera_position=o, material_id=mat,
                      diffuse=albedo, specular=spec)


def room_lights(count, seed=SEED, range_=None):
    rng = np.random.default_rng(seed + count)
    lo = np.array([AIR[a][0] for a in "xyz"])
    hi = np.array([AIR[a][1] for a in "xyz"])
    pos = lo + rng.uniform(size=(count, 3)) * (hi - lo)
    if range_ is None:
        range_ = light_range(count)
    hue = rng.uniform(0, 1, count)
    colour = 0.5 + 0.5 * np.cos(2 * np.pi * (hue[:, None] + np.array([0, 1 / 3, 2 / 3])))
    intensity = colour / colour.sum(axis=1, keepdims=True) * (3.0 * 8.0 / TILE_TARGET)
    return pp.PointLights(pos, intensity, range=range_, falloff="linear",
                          falloff_start=range_ / 4)


def light_range(count):
    """Range for ~TILE_TARGET lights per 16x16 tile: calibrated once at 1024 lights on the
    1280x720 scene (RANGE_1024), scaled by (1024 / K)^(1/3) (constant count per volume)."""
    return RANGE_1024 * (1024.0 / count) ** (1.0 / 3.0)


#: calibrated with `python -m bench.culling --calibrate` (mean 16x16 list length ~30 at 1024)
RANGE_1024 = 2.85


def lights_per_pixel(gbuf, lights, stride=16):
    """Mean and max number of lights whose range reaches a (subsampled) valid pixel."""
    p = gbuf.position[::stride, ::stride][gbuf.material_id[::stride, ::stride] >= 0]
    n = np.zeros(len(p), np.int64)
    for s in range(0, len(lights), 1024):
        d2 = ((p[:, None, :] - lights.position[None, s:s + 1024]) ** 2).sum(-1)
        n += (d2 <= lights.range[None, s:s + 1024] ** 2).sum(1)
    return float(n.mean()), int(n.max())


def profiled(evt):
    return (evt.profile.end - evt.profile.start) * 1e-9


def time_case(shader, dev, lights, precision, culling, tile, repeats):
    kw = dict(model="blinn-phong", precision=precision, ambient_light=(0.05, 0.05, 0.05),
              culling=culling, tile=tile)
    shader.shade(dev, [pp.Material(shininess=32.0)], lights, **kw)   # build + warm-up
    walls, kernels, builds = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        shader.shade(dev, [pp.Material(shininess=32.0)], lights, **kw)
        walls.append(time.perf_counter() - t0)
        ev, _ = shader.enqueue_shade(dev, [pp.Material(shininess=32.0)], lights, **kw)
        ev.wait()
        kernels.append(profiled(ev))
        if culling:
            builds.append(sum(profiled(e) for e in shader.last_tile_lists.events))
    out = dict(frame_ms=1e3 * statistics.median(walls), kernel_ms=1e3 * statistics.median(kernels))
    if culling:
        st = shader.last_culling_stats
        out.update(build_ms=1e3 * statistics.median(builds),
                   mean_lights_per_tile=st.mean_lights_per_tile,
                   max_lights_per_tile=st.max_lights_per_tile, overflow_tiles=st.overflow_tiles,
                   coarse_overflow_tiles=st.coarse_overflow_tiles, evaluations=st.evaluations)
        out["build_share"] = out["build_ms"] / out["frame_ms"]
        out["g_eval_per_s"] = st.evaluations / (out["kernel_ms"] * 1e-3) / 1e9
    return out


# -- side by side with ISPC's examples/cpu/deferred ----------------------------------------------
def ispc_inputs(peer, size, workdir):
    """(scene_WxH.bin, scene_WxH.npz) made by the peer's generator in `workdir`."""
    w, h = size
    bin_path = Path(workdir) / f"scene_{w}x{h}.bin"
    npz_path = Path(workdir) / f"scene_{w}x{h}.npz"
    if not (bin_path.is_file() and npz_path.is_file()):
        subprocess.run([sys.executable, str(Path(peer) / "gen_deferred_input.py"), "--sizes",
                        f"{w}x{h}", "--bin-dir", str(workdir), "--npz-dir", str(workdir)],
                       check=True, stdout=subprocess.DEVNULL)
    return bin_path, npz_path


def ispc_scene(npz_path):
    """(GBuffer, PointLights, lights per 16x16 tile as ISPC counts them) of the peer's .npz,
    as its README maps them: camera at the view-space origin, per-pixel diffuse = albedo,
    specular = albedo * amount * (p + 2) / 8, shininess = p, linear falloff from
    attenuation_begin to attenuation_end."""
    z = np.load(npz_path)
    albedo = z["albedo"].astype(np.float64)
    p = z["specular_power"].astype(np.float64)
    spec = albedo * (z["specular_amount"].astype(np.float64) * (p + 2.0) / 8.0)[..., None]
    valid = z["valid_mask"]
    gbuf = pp.GBuffer(position=z["position_view"], normal=z["normal_view"],
                      camera_position=(0.0, 0.0, 0.0),
                      material_id=np.where(valid, 0, -1).astype(np.int32), diffuse=albedo,
                      specular=spec, shininess=np.where(valid, p, 1.0))
    lights = pp.PointLights(z["light_position_view"].astype(np.float64),
                            z["light_color"].astype(np.float64),
                            range=z["light_attenuation_end"].astype(np.float64),
                            falloff="linear",
                            falloff_start=z["light_attenuation_begin"].astype(np.float64))
    return gbuf, lights, z["ispc_tile_light_count"]


def tsc_mhz():
    """(MHz, where it came from): the TSC frequency rdtsc counts at."""
    try:
        log = subprocess.run(["dmesg"], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        log = ""
    m = (re.findall(r"tsc: Refined TSC clocksource calibration: ([0-9.]+) MHz", log)
         or re.findall(r"tsc: Detected ([0-9.]+) MHz", log))
    if m:
        return float(m[-1]), "kernel log"
    info = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").is_file() else ""
    flags = re.search(r"^flags\s*:(.*)$", info, re.M)
    mhz = re.search(r"^cpu MHz\s*:\s*([0-9.]+)", info, re.M)
    if flags and mhz and {"constant_tsc", "tsc_known_freq"} <= set(flags.group(1).split()):
        return float(mhz.group(1)), "/proc/cpuinfo (tsc_known_freq)"
    raise SystemExit("bench.culling --ispc: the TSC frequency is not known here; pass "
                     "--tsc-mhz (ISPC times its frames in rdtsc ticks)")


def read_ppm(path):
    """An 8-bit binary PPM (P6) as an (H, W, 3) uint8 array."""
    data = Path(path).read_bytes()
    m = re.match(rb"P6\s+(\d+)\s+(\d+)\s+255\s", data)
    w, h = int(m.group(1)), int(m.group(2))
    return np.frombuffer(data, np.uint8, w * h * 3, m.end()).reshape(h, w, 3)


def ispc_run(binary, bin_path, samples, frames, mhz, image=False):
    """Frame times in ms, one per sample (each the mean over `frames` frames), of one run of
    ISPC's deferred_shading (its serial C++ reference skipped); with `image`, also the frame
    it wrote."""
    with tempfile.TemporaryDirectory() as cwd:   # it writes .ppm images where it runs
        r = subprocess.run([str(binary), str(bin_path), str(samples), "0", str(frames)],
                           cwd=cwd, capture_output=True, text=True)
        frame = (read_ppm(Path(cwd) / "deferred-ispc-static.ppm")
                 if image and r.returncode == 0 else None)
    if r.returncode == -signal.SIGILL or r.returncode == 128 + signal.SIGILL:
        raise SystemExit(f"bench.culling --ispc: {binary} stopped on an illegal instruction: "
                         "it was compiled for an instruction set this CPU lacks (the peer's "
                         "build targets AVX-512); rebuild ISPC's examples/cpu/deferred for "
                         "this CPU and pass it as --ispc-binary")
    if r.returncode != 0:
        raise SystemExit(f"bench.culling --ispc: {binary} failed ({r.returncode}):\n"
                         f"{r.stdout[-2000:]}{r.stderr[-2000:]}")
    mcyc = [float(v) for v in re.findall(r"ISPC \+ TASKS run:.*?\[([0-9.]+)\]", r.stdout)]
    if len(mcyc) != samples:
        raise SystemExit(f"bench.culling --ispc: expected {samples} timings from {binary}, "
                         f"got:\n{r.stdout[-2000:]}")
    ms = [m * 1048576 / (mhz * 1e3) for m in mcyc]
    return (ms, frame) if image else ms


def pyphongcl_run(shader, dev, lights, output, precision, samples, frames):
    """Frame times in ms, one per sample (each the mean over `frames` full shade() calls)."""
    kw = dict(model="blinn-phong", precision=precision, culling=True, tile=16, output=output)
    img = shader.shade(dev, None, lights, **kw)   # untimed: the first frame after the switch
    out = []
    for _ in range(samples):
        t0 = time.perf_counter()
        for _ in range(frames):
            img = shader.shade(dev, None, lights, **kw)
        out.append(1e3 * (time.perf_counter() - t0) / frames)
    assert img.dtype == (np.uint8 if output == "srgb8" else np.float32)
    return out


def spread(values):
    return f"{statistics.median(values):6.2f} ({min(values):.2f}-{max(values):.2f})"


def ispc_main(args, shader):
    peer = Path(args.ispc).resolve()   # ISPC runs in a folder of its own (it writes images)
    binary = (Path(args.ispc_binary) if args.ispc_binary else peer / "deferred_shading").resolve()
    if not binary.is_file():
        raise SystemExit(f"bench.culling --ispc: no ISPC binary at {binary}")
    mhz, mhz_from = (args.tsc_mhz, "--tsc-mhz") if args.tsc_mhz else tsc_mhz()
    size = (1280, 720)
    workdir = Path(args.ispc_inputs or tempfile.mkdtemp(prefix="ispc-inputs-"))
    workdir.mkdir(parents=True, exist_ok=True)
    bin_path, npz_path = ispc_inputs(peer, size, workdir)
    gbuf, lights, ispc_counts = ispc_scene(npz_path)
    dev = shader.upload(gbuf, precision=args.precision)
    device = f"{shader.device.name.strip()} | {shader.device.platform.version.strip()}"
    lines = [f"bench.culling --ispc on {device}: ISPC {binary} (TSC {mhz:.1f} MHz from "
             f"{mhz_from}) against pyphongcl, precision {args.precision}, ISPC's scene "
             f"{size[0]}x{size[1]}, {len(lights)} lights; {args.rounds} rounds of "
             f"{args.samples} samples x {args.frames} frames each; ms per frame, median "
             f"(range) over samples; load before: {os.getloadavg()[0]:.2f}"]
    print(lines[0], flush=True)
    # warm-up: builds, pools, ISPC's page cache
    for output in ("srgb8", "float"):
        pyphongcl_run(shader, dev, lights, output, args.precision, 1, 3)
    _, ispc_img = ispc_run(binary, bin_path, 1, 3, mhz, image=True)
    img8 = shader.shade(dev, None, lights, model="blinn-phong", precision=args.precision,
                        culling=True, tile=16, output="srgb8")
    stats = shader.last_culling_stats
    # the same scene: ISPC's frame (gamma 1/2.2, its own specular weighting) beside ours
    diff = np.abs(ispc_img.astype(int) - img8.astype(int))
    lines.append(f"lights per 16x16 tile: pyphongcl mean {stats.mean_lights_per_tile:.1f} max "
                 f"{stats.max_lights_per_tile}; ISPC mean {ispc_counts.mean():.1f} max "
                 f"{ispc_counts.max()}; srgb8 image {img8.nbytes / 1e6:.2f} MB, float "
                 f"{img8.size * 4 / 1e6:.2f} MB; |pyphongcl - ISPC| mean {diff.mean():.2f}, "
                 f"median {np.median(diff):.0f}, 99th percentile "
                 f"{np.percentile(diff, 99):.0f} levels")
    print(lines[-1], flush=True)
    runs = {"ispc": [], "srgb8": [], "float": []}
    ratios = []
    for r in range(args.rounds):
        rnd = {"ispc": ispc_run(binary, bin_path, args.samples, args.frames, mhz)}
        for output in (("srgb8", "float") if r % 2 == 0 else ("float", "srgb8")):
            rnd[output] = pyphongcl_run(shader, dev, lights, output, args.precision,
                                        args.samples, args.frames)
        for k, v in rnd.items():
            runs[k] += v
        ratios.append(statistics.median(rnd["srgb8"]) / statistics.median(rnd["ispc"]))
        line = (f"round {r + 1}: ISPC {spread(rnd['ispc'])}  pyphongcl srgb8 "
                f"{spread(rnd['srgb8'])}  float {spread(rnd['float'])}  ratio {ratios[-1]:.2f}")
        print(line, flush=True)
        lines.append(line)
    ratio = statistics.median(runs["srgb8"]) / statistics.median(runs["ispc"])
    # on a shared machine the fastest sample of each is the nearest to an unloaded one
    best = min(runs["srgb8"]) / min(runs["ispc"])
    summary = [f"ISPC frame            {spread(runs['ispc'])} ms",
               f"pyphongcl srgb8 frame {spread(runs['srgb8'])} ms (8-bit image in host memory)",
               f"pyphongcl float frame {spread(runs['float'])} ms (float32 image)",
               f"ratio pyphongcl srgb8 / ISPC: {ratio:.2f} (rounds {min(ratios):.2f}-"
               f"{max(ratios):.2f}); float / ISPC: "
               f"{statistics.median(runs['float']) / statistics.median(runs['ispc']):.2f}; "
               f"fastest sample over fastest sample: srgb8 / ISPC {best:.2f}, float / ISPC "
               f"{min(runs['float']) / min(runs['ispc']):.2f}; load after: "
               f"{os.getloadavg()[0]:.2f}"]
    for line in summary:
        print(line)
    lines += summary
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "culling-ispc.json").write_text(json.dumps(dict(
        device=device, ispc_binary=str(binary), tsc_mhz=mhz, precision=args.precision,
        rounds=args.rounds, samples=args.samples, frames=args.frames, ms=runs,
        round_ratios=ratios, ratio=ratio, best_ratio=best), indent=1))
    (out / "culling-ispc.txt").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / 'culling-ispc.json'} and {out / 'culling-ispc.txt'}")


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m bench.culling", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="1280x720 only, 256/1024/4096 lights")
    ap.add_argument("--out", default=os.path.join("bench", "results"))
    ap.add_argument("--precision", default="fast")
    ap.add_argument("--tiles", default=",".join(map(str, TILES)))
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--no-brute", action="store_true", help="skip the brute-force timings")
    ap.add_argument("--heatmap", metavar="PNG",
                    help="write the 16x16 lights-per-tile heat map of the 1280x720, 1024-light "
                         "scene (and the shaded frame beside it as *-frame.png)")
    ap.add_argument("--calibrate", action="store_true",
                    help="print the 16x16 mean list length at 1024 lights for a few ranges")
    ap.add_argument("--ispc", metavar="PEER",
                    help="side by side with ISPC's deferred example: the folder holding it "
                         "and its gen_deferred_input.py (e.g. ../shared/peers/ispc-deferred)")
    ap.add_argument("--ispc-binary", metavar="PATH",
                    help="ISPC's deferred_shading to run (default PEER/deferred_shading)")
    ap.add_argument("--ispc-inputs", metavar="DIR",
                    help="where the generated ISPC input is kept (default: a temporary folder)")
    ap.add_argument("--tsc-mhz", type=float, help="TSC frequency for ISPC's cycle counts")
    ap.add_argument("--rounds", type=int, default=5, help="--ispc: alternating rounds")
    ap.add_argument("--samples", type=int, default=3, help="--ispc: samples per round")
    ap.add_argument("--frames", type=int, default=20, help="--ispc: frames per sample")
    args = ap.parse_args(argv)
    tiles = [int(t) for t in args.tiles.split(",") if t]
    ctx = pp.Shader().context
    q = cl.CommandQueue(ctx, properties=cl.command_queue_properties.PROFILING_ENABLE)
    shader = pp.Shader(q)
    if args.ispc:
        ispc_main(args, shader)
        return
    if args.heatmap:
        gbuf = room_gbuffer(1280, 720)
        dev = shader.upload(gbuf)
        lights = room_lights(1024)
        counts = shader.light_counts(dev, lights, tile=16)
        pp.io.write_image(args.heatmap, pp.culling.heatmap(counts, 16, 720, 1280))
        img = shader.shade(dev, [pp.Material(shininess=32.0)], lights, model="blinn-phong",
                           precision=args.precision, ambient_light=(0.05, 0.05, 0.05))
        frame = str(Path(args.heatmap).with_suffix("")) + "-frame.png"
        pp.io.write_image(frame, img)
        print(f"wrote {args.heatmap} (max {counts.max()} lights per tile) and {frame}")
        return
    if args.calibrate:
        dev = shader.upload(room_gbuffer(1280, 720))
        for r in (2.0, 2.3, 2.6, 3.0, 3.5):
            c = shader.light_counts(dev, room_lights(1024, range_=r), tile=16)
            print(f"range {r}: mean {c[c > 0].mean():.1f} max {c.max()}")
        return
    sizes = SIZES[:1] if args.quick else SIZES
    counts = LIGHT_COUNTS[:3] if args.quick else LIGHT_COUNTS
    device = f"{shader.device.name.strip()} | {shader.device.platform.version.strip()}"
    lines = [f"bench.culling on {device}, precision {args.precision}, Blinn-Phong n=32, "
             f"per-pixel albedo+specular, linear falloff; median of {args.repeats}"]
    header = (f"{'size':>9} {'lights':>6} {'tile':>4} {'px/lt':>9} {'frame ms':>9} "
              f"{'kernel':>7} {'build':>6} {'share':>6} {'brute ms':>9} {'ratio':>6} "
              f"{'mean/t':>6} {'max/t':>5} {'ovf':>4} {'Geval/s':>7}")
    print(lines[0])
    print(header)
    lines.append(header)
    results = []
    for w, h in sizes:
        gbuf = room_gbuffer(w, h)
        dev = shader.upload(gbuf, precision=args.precision)
        for k in counts:
            lights = room_lights(k)
            lpp_mean, lpp_max = lights_per_pixel(gbuf, lights)
            brute = None
            if not args.no_brute:
                reps = args.repeats if k <= BRUTE_REPEAT_MAX_LIGHTS else 1
                brute = time_case(shader, dev, lights, args.precision, False, 16, reps)
            for tile in tiles:
                r = time_case(shader, dev, lights, args.precision, True, tile, args.repeats)
                r.update(size=f"{w}x{h}", lights=k, tile=tile, lights_per_pixel_mean=lpp_mean,
                         lights_per_pixel_max=lpp_max,
                         brute_frame_ms=None if brute is None else brute["frame_ms"],
                         brute_kernel_ms=None if brute is None else brute["kernel_ms"])
                r["speedup"] = None if brute is None else brute["frame_ms"] / r["frame_ms"]
                results.append(r)
                bms = "-" if brute is None else f"{brute['frame_ms']:.1f}"
                ratio = "-" if brute is None else f"{r['speedup']:.1f}"
                line = (f"{w}x{h:<4} {k:>6} {tile:>4} {lpp_mean:>5.1f}/{lpp_max:<3} "
                        f"{r['frame_ms']:>9.2f} {r['kernel_ms']:>7.2f} {r['build_ms']:>6.2f} "
                        f"{100 * r['build_share']:>5.1f}% {bms:>9} {ratio:>6} "
                        f"{r['mean_lights_per_tile']:>6.1f} {r['max_lights_per_tile']:>5} "
                        f"{r['overflow_tiles']:>4} {r['g_eval_per_s']:>7.2f}")
                print(line, flush=True)
                lines.append(line)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = "culling-quick" if args.quick else "culling"
    (out / f"{stem}.json").write_text(json.dumps(dict(device=device, precision=args.precision,
                                                      results=results), indent=1))
    (out / f"{stem}.txt").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / (stem + '.json')} and {out / (stem + '.txt')}")


if __name__ == "__main__":
    main()
