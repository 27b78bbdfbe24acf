"""A/B of two whole checkouts (host Python and kernels) in one run, alternating: one worker
process per checkout, each set up once (scenes uploaded, kernels built and warmed), then every
round asks A and B in turn (the order alternating) for one timing of every case. For changes
bench.ab cannot swap in one process (the host code or the kernels' arguments changed).

    python -m bench.ab_checkouts --a OLD_CHECKOUT --b NEW_CHECKOUT [--rounds 7] [--per 3]
        [--cases n32:phong:fast,...] [--ispc-npz NPZ [--ispc-brute]]

Each checkout runs with its own directory first on PYTHONPATH (its pyphongcl, kernels and
bench), through this file's copy of the worker, which uses only the public API both sides
have (Shader.upload, Shader.enqueue_shade). Cases as bench.ab: SCENE:MODEL:PRECISION brute
force (1024x1024, 256 lights), ISPC's scene culled (fast) and, with --ispc-brute, brute force.
Printed per case: kernel time (OpenCL profiling, the minimum of --per runs) and process CPU
time, the ranges of A and B, the median of the per-round ratios A/B (> 1: B is faster), their
range and the ratio of the minima; and the load average before and after.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time


def worker(args):
    import pyopencl as cl
    import pyphongcl as pp
    from bench import scenes

    ctx = pp.Shader().context
    q = cl.CommandQueue(ctx, properties=cl.command_queue_properties.PROFILING_ENABLE)
    shader = pp.Shader(q)
    w, h = 1024, 1024
    lights = scenes.lights(256)
    runs = []
    devs = {}

    def sec(e):
        return (e.profile.end - e.profile.start) * 1e-9

    for spec in [c for c in args.cases.split(",") if c]:
        name, model, prec = spec.split(":")
        if name not in devs:
            sc = scenes.make_scene(name, w, h)
            devs[name] = (sc, shader.upload(sc.gbuffer))
        sc, dev = devs[name]
        kw = dict(ambient_light=scenes.AMBIENT_LIGHT, model=model, precision=prec,
                  background=scenes.BACKGROUND, culling=False)

        def brute(sc=sc, dev=dev, kw=kw):
            ts, cs = [], []
            for _ in range(args.per):
                c0 = time.process_time()
                e, _i = shader.enqueue_shade(dev, sc.materials, lights, **kw)
                e.wait()
                cs.append(time.process_time() - c0)
                ts.append(sec(e))
            return min(ts), min(cs)
        runs.append((spec, brute))
    if args.ispc_npz:
        from bench import culling as bc
        igbuf, ilights, _ = bc.ispc_scene(args.ispc_npz)
        idev = shader.upload(igbuf, precision="fast")
        for prec in args.ispc_precisions.split(","):
            ikw = dict(model="blinn-phong", precision=prec, culling=True, tile=16)

            def ispc(ikw=ikw):
                ts, cs = [], []
                for _ in range(args.per):
                    c0 = time.process_time()
                    e, _i = shader.enqueue_shade(idev, None, ilights, **ikw)
                    e.wait()
                    cs.append(time.process_time() - c0)
                    ts.append(sec(e))
                return min(ts), min(cs)
            runs.append((f"ispc-culled:{prec}", ispc))
        if args.ispc_brute:
            bkw = dict(model="blinn-phong", precision="fast", culling=False)

            def ispc_brute():
                c0 = time.process_time()
                e, _i = shader.enqueue_shade(idev, None, ilights, **bkw)
                e.wait()
                return sec(e), time.process_time() - c0
            runs.append(("ispc-brute:fast", ispc_brute))
    for _, fn in runs:
        fn()
        fn()
    print(json.dumps({"ready": [s for s, _ in runs]}), flush=True)
    for line in sys.stdin:
        if line.strip() != "go":
            break
        print(json.dumps({s: fn() for s, fn in runs}), flush=True)


def start(path, argv):
    env = dict(os.environ, PYTHONPATH=path)
    p = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--worker"] + argv,
                         cwd=path, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True)
    return p


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--worker", action="store_true")
    ap.add_argument("--a")
    ap.add_argument("--b")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--per", type=int, default=3)
    ap.add_argument("--cases", default="n32:phong:fast,n32:phong:float32,n32:blinn-phong:float64")
    ap.add_argument("--ispc-npz")
    ap.add_argument("--ispc-precisions", default="fast")
    ap.add_argument("--ispc-brute", action="store_true")
    args = ap.parse_args()
    if args.worker:
        return worker(args)
    passed = sys.argv[1:]
    wargs = []
    skip = False
    for i, a in enumerate(passed):
        if skip:
            skip = False
            continue
        if a in ("--a", "--b", "--rounds"):
            skip = True
            continue
        wargs.append(a)
    procs = {}
    for t, path in (("A", args.a), ("B", args.b)):   # set up one after the other
        procs[t] = start(path, wargs)
        ready = json.loads(procs[t].stdout.readline())
        print(t, path, ready, flush=True)
    load0 = os.getloadavg()
    res = {"A": [], "B": []}
    for r in range(args.rounds):
        for t in ("AB" if r % 2 == 0 else "BA"):
            procs[t].stdin.write("go\n")
            procs[t].stdin.flush()
            res[t].append(json.loads(procs[t].stdout.readline()))
    load1 = os.getloadavg()
    for p in procs.values():
        p.stdin.close()
        p.wait()
    print(f"A = {args.a}, B = {args.b}; {args.rounds} rounds x {args.per} runs; load "
          f"{load0[0]:.2f} -> {load1[0]:.2f}")
    for spec in res["A"][0]:
        for j, what in enumerate(("kernel", "cpu")):
            a = [x[spec][j] for x in res["A"]]
            b = [x[spec][j] for x in res["B"]]
            ratios = sorted(x / y for x, y in zip(a, b))
            print(f"{spec:26s} {what:6s} A {min(a)*1e3:8.2f}..{max(a)*1e3:8.2f} ms  B "
                  f"{min(b)*1e3:8.2f}..{max(b)*1e3:8.2f} ms  A/B median "
                  f"{statistics.median(ratios):.3f} [{ratios[0]:.3f}, {ratios[-1]:.3f}]; "
                  f"min A / min B {min(a) / min(b):.3f}")


if __name__ == "__main__":
    main()
