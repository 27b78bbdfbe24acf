"""Frames per second of a demo sequence on Dask, at 1 and 2 workers and several PoCL thread
counts per worker.

    python -m bench.sequence [--frames 64] [--width 960 --height 600] [--lights 16]
                             [--configs 0x2,1x1,1x2,2x1,2x2] [--rounds 3]

Each configuration WxT is W worker processes (an embedded LocalCluster, one Dask thread each)
whose PoCL uses T threads (POCL_MAX_PTHREAD_COUNT / POCL_CPU_MAX_CU_COUNT, set per worker);
0xT renders in this process without Dask (its PoCL gets T threads: set before this process
starts OpenCL, so only one 0xT entry is possible).

The configurations are run in turn, --rounds times (interleaved, so a load change on a shared
machine hits them all alike). Per configuration and round: start the cluster, warm it up with
a short sequence (2 frames per worker: every worker builds its Shader and kernels), then time
the --frames sequence: frames/s = frames / wall time from submitting the first frame to the
last one written. Reported: the median over rounds (and min-max), the cluster start + warm-up
time, the mean task time per frame (inside the worker: G-buffer, shading, PNG write) and the
OpenCL compute units the workers' PoCL reported (= its thread count). Frames are the demo orbit
(pyphongcl render-sequence's default), PNG, in a temporary directory. The load average is
printed before and after: other processes on the machine distort the figures.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time


def _configs(text):
    out = []
    for item in text.split(","):
        try:
            w, t = (int(x) for x in item.lower().split("x"))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected WORKERSxTHREADS items, got {item!r}")
        if w < 0 or t < 1:
            raise argparse.ArgumentTypeError(f"{item}: workers >= 0, threads >= 1")
        out.append((w, t))
    if sum(w == 0 for w, _ in out) > 1 or len({t for w, t in out if w == 0}) > 1:
        raise argparse.ArgumentTypeError("at most one in-process (0xT) configuration")
    return out


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m bench.sequence", description=__doc__.split(
        "\n\n")[0])
    p.add_argument("--frames", type=int, default=64)
    p.add_argument("--width", type=int, default=960)
    p.add_argument("--height", type=int, default=600)
    p.add_argument("--lights", type=int, default=16)
    p.add_argument("--configs", type=_configs, default=_configs("0x2,1x1,1x2,2x1,2x2"),
                   help="WORKERSxPOCL_THREADS, comma-separated (default 0x2,1x1,1x2,2x1,2x2)")
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds (median)")
    args = p.parse_args(argv)

    serial = [t for w, t in args.configs if w == 0]
    if serial:  # before anything in this process starts OpenCL
        from pyphongcl.sequence import pocl_env

        os.environ.update(pocl_env(serial[0]))
    import distributed

    from pyphongcl import sequence as sq

    cores = sq.default_workers()
    load = os.getloadavg()
    print(f"# {args.frames} frames {args.width}x{args.height}, demo orbit, {args.lights} "
          f"lights, PNG; {cores} cores ({platform.processor() or platform.machine()}), "
          f"Python {platform.python_version()}, dask.distributed {distributed.__version__}")
    print("# PoCL threads per worker via " + " / ".join(sq.POCL_THREAD_VARS) +
          f"; {args.rounds} interleaved round(s); load average before: "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    runs = {c: [] for c in args.configs}
    with tempfile.TemporaryDirectory() as tmp:
        for rnd in range(args.rounds):
            for workers, threads in args.configs:
                out = os.path.join(tmp, f"{workers}x{threads}")
                job = sq.sequence_job(out=out, frames=args.frames, width=args.width,
                                      height=args.height, lights=args.lights)
                warmup = sq.sequence_job(out=out + "-warmup", frames=2 * max(workers, 1),
                                         width=args.width, height=args.height,
                                         lights=args.lights)
                t0 = time.perf_counter()
                cluster = client = None
                kw = {"workers": 0}
                try:
                    if workers:
                        cluster = sq.start_cluster(workers, threads)
                        client = distributed.Client(cluster)
                        client.wait_for_workers(workers)
                        kw = {"client": client}
                    sq.run_job(warmup, progress=False, **kw)
                    start = time.perf_counter() - t0
                    res = sq.run_job(job, progress=False, **kw)
                finally:
                    if client is not None:
                        client.close()
                        cluster.close()
                if not res.ok:
                    print(res.summary(), file=sys.stderr)
                    return 1
                task = sum(m["seconds"] for m in res.frames.values()) / len(res.frames)
                units = {m["compute_units"] for m in res.frames.values()}
                runs[(workers, threads)].append((res.fps, start, task, units))
                print(f"#   round {rnd + 1}: {workers}x{threads} {res.fps:.2f} frames/s",
                      file=sys.stderr, flush=True)
    print(f"{'workers':>7} {'pocl thr':>8} {'frames/s':>9} {'min-max':>11} {'start s':>8} "
          f"{'task ms':>8} {'CUs':>4}")
    best = None
    for (workers, threads), rs in runs.items():
        fps = statistics.median(r[0] for r in rs)
        lo, hi = min(r[0] for r in rs), max(r[0] for r in rs)
        start = statistics.median(r[1] for r in rs)
        task = statistics.median(r[2] for r in rs)
        units = ",".join(map(str, sorted(set().union(*(r[3] for r in rs)))))
        print(f"{workers if workers else 'local':>7} {threads:>8} {fps:>9.2f} "
              f"{f'{lo:.2f}-{hi:.2f}':>11} {start:>8.2f} {task * 1e3:>8.1f} {units:>4}")
        if workers and (best is None or fps > best[2]):
            best = (workers, threads, fps)
    load = os.getloadavg()
    print(f"# load average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    if best:
        print(f"# best Dask configuration: {best[0]} worker(s) x {best[1]} PoCL thread(s), "
              f"{best[2]:.2f} frames/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
