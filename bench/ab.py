"""A/B timing of two kernel trees in one process, alternating, for a loaded machine.

    python -m bench.ab --a HEAD~1 [--b WORKTREE] [--cases n32:phong:fast,n37.5:phong:fast]
                       [--size 1024x1024] [--lights 256] [--rounds 7] [--culled 1024]

--a / --b: a git revision (its kernels/ are extracted with `git show REV:kernels/...` into a
temporary folder) or a folder holding the .cl and .h files; `WORKTREE` (the default for --b)
is the checkout's kernels/. Both trees are built once; then every round times each case on A
and on B, alternating which goes first, each a median of --per kernel runs (OpenCL profiling).
Printed per case: the ranges of A and B in G light-pixel/s (brute force) or ms, the median
of the per-round ratios A_time / B_time (> 1: B is faster) and their range, and the load
average before and after. Rows: `kernel` (the shading kernel's profiled time), `cpu` (process
CPU time per enqueue + wait: all passes, host set-up included; steadier than wall times on a
loaded machine, where time-sharing stretches the wall clock but not the work), `build` (the
culling passes), `frame` (a full shade() to an 8-bit image in host memory). Cases are SCENE:MODEL:PRECISION with SCENE a bench/scenes.py
variant; `--culled K` adds the culled scene of bench/culling.py (1280x720 room, K ranged lights,
Blinn-Phong, 16x16 tiles): its shading kernel and its list build times; `--ispc-npz NPZ` ISPC's
scene (bench.culling --ispc) culled, and with `--ispc-brute` also brute force.
`--a-lanes / --b-lanes N`: the host launches that tree's cpu float32/fast kernels with N pixels
per work-item (an experiment's tree, e.g. `python -m bench.lanes8 DIR` for N = 8); each tree's
LANES is checked against it before anything runs (a mismatch would read past the planes).

The switch between trees is pyphongcl._cl's kernel folder (and its by-name memo, cleared); the
programs stay memoised by source text, so nothing is rebuilt between rounds.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pyopencl as cl

import pyphongcl as pp
from pyphongcl import _cl, variants

from . import scenes

ROOT = Path(__file__).resolve().parent.parent


def kernel_tree(spec):
    """A folder with the kernel sources of `spec` (a folder, WORKTREE, or a git revision)."""
    if spec in (None, "WORKTREE"):
        return ROOT / "kernels"
    if os.path.isdir(spec):
        return Path(spec)
    out = Path(tempfile.mkdtemp(prefix="pyphongcl-ab-"))
    names = subprocess.run(["git", "ls-tree", "--name-only", f"{spec}:kernels"], cwd=ROOT,
                           check=True, capture_output=True, text=True).stdout.split()
    for name in names:
        text = subprocess.run(["git", "show", f"{spec}:kernels/{name}"], cwd=ROOT, check=True,
                              capture_output=True, text=True).stdout
        (out / name).write_text(text)
    return out


_LANES = variants.Variant.lanes


def use_tree(path, float_lanes=None):
    """Shade with the kernels of `path`; float_lanes: the host's pixels per work-item for the
    cpu target's float32/fast builds (an experiment's kernel tree with another LANES)."""
    _cl.set_kernel_dir(path)
    if float_lanes:
        variants.Variant.lanes = property(
            lambda v: float_lanes if (v.target == "cpu" and v.precision != "float64")
            else _LANES.fget(v))
    else:
        variants.Variant.lanes = _LANES


_LANES_PROBE = """
__kernel void lanes_probe(__global int *out) {
    out[0] = LANES;
    out[1] = (int)(sizeof(realv) / sizeof(real));
}
"""


def check_lanes(ctx, path, float_lanes):
    """Refuse a tree whose float kernels hold another pixel count per work-item than the host
    will launch them with (--a-lanes / --b-lanes, else Variant.lanes): a mismatch reads and
    writes past the G-buffer's planes (a segfault on PoCL), it does not fail cleanly."""
    want = float_lanes or variants.Variant(precision="float32").lanes
    text = (Path(path) / "real.h").read_text() + _LANES_PROBE
    got = []
    for prec in ("PRECISION_FLOAT32", "PRECISION_FAST"):
        prg = cl.Program(ctx, text).build(options=[f"-D{prec}"])
        q = cl.CommandQueue(ctx)
        out = np.zeros(2, np.int32)
        buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, out.nbytes)
        prg.lanes_probe(q, (1,), None, buf)
        cl.enqueue_copy(q, out, buf)
        got.append(tuple(int(x) for x in out))
    if any(g != (want, want) for g in got):
        raise SystemExit(f"{path}: its float kernels have LANES {got[0][0]} (realv of "
                         f"{got[0][1]} reals), the host would launch {want} pixels per "
                         f"work-item: pass --a-lanes/--b-lanes {got[0][0]}, or a tree whose "
                         f"real.h makes float LANES {want}")


def seconds(evt):
    return (evt.profile.end - evt.profile.start) * 1e-9


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m bench.ab", description=__doc__.split("\n")[0])
    ap.add_argument("--a", required=True)
    ap.add_argument("--b", default="WORKTREE")
    ap.add_argument("--cases", default="n32:phong:fast,n32:phong:float32")
    ap.add_argument("--size", default="1024x1024")
    ap.add_argument("--lights", type=int, default=256)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--per", type=int, default=3,
                    help="runs per case per round (their median is the round's figure)")
    ap.add_argument("--min", action="store_true",
                    help="the round's figure is the minimum of its runs, not the median")
    ap.add_argument("--culled", type=int, default=0, metavar="K")
    ap.add_argument("--culled-precision", default="fast")
    ap.add_argument("--ispc-npz", metavar="NPZ",
                    help="add ISPC's deferred scene (the peer generator's .npz, as bench.culling "
                         "--ispc loads it): Blinn-Phong, culled, 16x16 tiles, precision "
                         "--culled-precision; shading kernel, list build and full frame "
                         "(output='srgb8')")
    ap.add_argument("--ispc-brute", action="store_true",
                    help="with --ispc-npz: also its brute-force frame (culling=False over the "
                         "1024 ranged lights, one kernel run per round and tree)")
    ap.add_argument("--a-lanes", type=int, help="host lanes for A's float kernels (experiments)")
    ap.add_argument("--b-lanes", type=int, help="host lanes for B's float kernels (experiments)")
    args = ap.parse_args(argv)
    agg = min if args.min else statistics.median
    trees = {"A": kernel_tree(args.a), "B": kernel_tree(args.b)}
    lanes = {"A": args.a_lanes, "B": args.b_lanes}
    first = pp.Shader()
    ctx = first.context
    if first.target == "cpu":   # (--a-lanes / --b-lanes change the cpu target's lanes only)
        for t in "AB":
            check_lanes(ctx, trees[t], lanes[t])
    q = cl.CommandQueue(ctx, properties=cl.command_queue_properties.PROFILING_ENABLE)
    shader = pp.Shader(q)
    w, h = scenes.parse_size(args.size)
    lights = scenes.lights(args.lights)
    devs, runs = {}, []
    for spec in [c for c in args.cases.split(",") if c]:
        name, model, prec = spec.split(":")
        if name not in devs:
            sc = scenes.make_scene(name, w, h)
            devs[name] = (sc, shader.upload(sc.gbuffer))
        sc, dev = devs[name]
        kw = dict(ambient_light=scenes.AMBIENT_LIGHT, model=model, precision=prec,
                  background=scenes.BACKGROUND, culling=False)

        def brute(sc=sc, dev=dev, kw=kw):
            evts, cpus = [], []
            for _ in range(args.per):
                c0 = time.process_time()
                e, _img = shader.enqueue_shade(dev, sc.materials, lights, **kw)
                e.wait()
                cpus.append(time.process_time() - c0)
                evts.append(seconds(e))
            return {"kernel": agg(evts), "cpu": agg(cpus)}
        runs.append((spec, brute, w * h * args.lights))
    def tiled_runs(dev, mats, lights, kw, frame=False):
        """args.per culled frames: shading kernel, list build and process CPU time; with
        `frame`, also a full shade() to an 8-bit image after each."""
        ks, bs, fs, cs = [], [], [], []
        for _ in range(args.per):
            c0 = time.process_time()
            e, _img = shader.enqueue_shade(dev, mats, lights, **kw)
            e.wait()
            cs.append(time.process_time() - c0)
            ks.append(seconds(e))
            bs.append(sum(seconds(x) for x in shader.last_tile_lists.events if x is not e))
            if frame:
                t0 = time.perf_counter()
                shader.shade(dev, mats, lights, output="srgb8", **kw)
                fs.append(time.perf_counter() - t0)
        out = {"kernel": agg(ks), "build": agg(bs)}
        if frame:
            out["frame"] = agg(fs)
        out["cpu"] = agg(cs)
        return out

    if args.culled:
        from . import culling as bc
        cdev = shader.upload(bc.room_gbuffer(1280, 720))
        clights = bc.room_lights(args.culled)
        mats = [pp.Material(shininess=32.0)]
        ckw = dict(model="blinn-phong", precision=args.culled_precision,
                   ambient_light=(0.05, 0.05, 0.05), culling=True, tile=16)

        def culled():
            return tiled_runs(cdev, mats, clights, ckw)
        runs.append((f"culled{args.culled}:blinn:{args.culled_precision}", culled, 0))
    if args.ispc_npz:
        from . import culling as bc
        igbuf, ilights, _ = bc.ispc_scene(args.ispc_npz)
        idev = shader.upload(igbuf, precision=args.culled_precision)
        ikw = dict(model="blinn-phong", precision=args.culled_precision, culling=True, tile=16)

        def ispc():
            return tiled_runs(idev, None, ilights, ikw, frame=True)
        runs.append((f"ispc:blinn:{args.culled_precision}", ispc, 0))
        if args.ispc_brute:
            bkw = dict(ikw, culling=False)

            def ispc_brute():
                e, _ = shader.enqueue_shade(idev, None, ilights, **bkw)
                e.wait()
                return {"kernel": seconds(e)}
            runs.append((f"ispc-brute:blinn:{args.culled_precision}", ispc_brute, 0))
    for tree in ("A", "B"):   # build + warm up
        use_tree(trees[tree], lanes[tree])
        for _, fn, _ in runs:
            fn()
            fn()
    load0 = os.getloadavg()
    res = {(spec, t): [] for spec, _, _ in runs for t in "AB"}
    for r in range(args.rounds):
        order = "AB" if r % 2 == 0 else "BA"
        for spec, fn, _ in runs:
            for t in order:
                use_tree(trees[t], lanes[t])
                res[(spec, t)].append(fn())
    load1 = os.getloadavg()
    print(f"A = {args.a} ({trees['A']}), B = {args.b}; {args.rounds} rounds x {args.per} runs; "
          f"load average before {load0[0]:.2f} after {load1[0]:.2f}")
    for spec, _, lp in runs:
        a, b = res[(spec, "A")], res[(spec, "B")]
        for key in a[0]:
            ta = [x[key] for x in a]
            tb = [x[key] for x in b]
            ratios = [x / y if y else float("nan") for x, y in zip(ta, tb)]
            if lp and key in ("kernel", "cpu"):
                fa = f"A {lp / max(ta) / 1e9:.2f}-{lp / min(ta) / 1e9:.2f} G/s"
                fb = f"B {lp / max(tb) / 1e9:.2f}-{lp / min(tb) / 1e9:.2f} G/s"
            else:
                fa = f"A {1e3 * min(ta):.2f}-{1e3 * max(ta):.2f} ms"
                fb = f"B {1e3 * min(tb):.2f}-{1e3 * max(tb):.2f} ms"
            print(f"{spec:28s} {key:6s} {fa:22s} {fb:22s} A/B median "
                  f"{statistics.median(ratios):.3f} ({min(ratios):.3f}-{max(ratios):.3f}), "
                  f"of minima {min(ta) / min(tb):.3f}")


if __name__ == "__main__":
    main()
