"""What the error bound computed with the frame costs (issue 22: at most 10% over the plain
mode; auto at most 1.3x the cheapest mode where <= 5% of tiles are re-shaded).

    python -m bench.bound_cost [--size 480x300] [--lights 32] [--pairs 60]
                               [--tolerance T ...]

The demo scene (pp.scene.demo_scene, Blinn-Phong, ambient 0.2). Each case is timed against its
plain mode call by call, in pairs whose order alternates (A B, B A, ...), so that both calls
of a pair share the machine's state; printed per case, the median of the per-pair ratios and
their interquartile range, for the shading kernel's time (OpenCL profiling: every launch of
`shade` in the call) and for the whole shade() call (wall clock: the host's packing, the
readback of the image, and with error_bound=True of the bound plane in the same read):
  fast+bound / fast, float32+bound / float32      shade(..., error_bound=True)
  auto / fast   at each --tolerance (default: the default tolerance), with the share of
                tiles it re-shaded (shader.last_precision); a Shader a case, in a row of
                frames (auto enqueues as many re-shading passes at once as its last frame
                ran), and at the last tolerance "reads first": each frame as a first one
                (the host reads the bound before each re-shading pass)
Set OPENBLAS_NUM_THREADS=1 (the scene's NumPy set-up leaves BLAS threads spinning otherwise).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import pyopencl as cl

import pyphongcl as pp
from pyphongcl import _cl


def _quartiles(values):
    v = sorted(values)
    return statistics.median(v), v[len(v) // 4], v[-1 - len(v) // 4]


class _Timer:
    """shade() calls of one Shader on a profiling queue: (wall s, shading-kernel s)."""

    def __init__(self, shader, dev, mats, lights, kw, events):
        self.shader, self.dev, self.mats, self.lights, self.kw = shader, dev, mats, lights, kw
        self.events = events   # (kernel name, event) of every launch, filled by the caller

    def __call__(self, reads_first=False, **case):
        self.events.clear()
        if reads_first:   # as the first auto frame of a Shader (passes/memo.py)
            self.shader._memo.auto_passes = 0
        t0 = time.perf_counter()
        self.shader.shade(self.dev, self.mats, self.lights, **self.kw, **case)
        wall = time.perf_counter() - t0
        kern = sum(e.profile.end - e.profile.start for name, e in self.events
                   if name == "shade") * 1e-9
        return wall, kern


def run(size=(480, 300), lights=32, pairs=60, tolerances=(None,)):
    """[(case, {"kernel": (median, q1, q3), "shade()": ...}, ran)] per case."""
    g, mats, light_sets, _ = pp.scene.demo_scene(size[0], size[1], lights=lights)
    ctx = pp.Shader().context
    queue = cl.CommandQueue(ctx, properties=cl.command_queue_properties.PROFILING_ENABLE)
    dev = pp.Shader(queue).upload(g)
    events = []
    timers = {}   # a Shader a case: auto enqueues as many passes at once as its last frame ran

    def timer(name):
        if name not in timers:
            timers[name] = _Timer(pp.Shader(queue), dev, mats, light_sets,
                                  dict(model="blinn-phong", ambient_light=0.2), events)
        return timers[name]

    record = _cl.Kernel.__call__

    def recording(kernel, *args, **kw):
        event = record(kernel, *args, **kw)
        events.append((kernel.name, event))
        return event

    cases = [("fast+bound / fast", dict(precision="fast", error_bound=True),
              dict(precision="fast")),
             ("float32+bound / float32", dict(precision="float32", error_bound=True),
              dict(precision="float32"))]
    for tol in tolerances:
        label = "default" if tol is None else f"{tol:g}"
        cases.append((f"auto (tolerance {label}) / fast", dict(precision="auto", tolerance=tol),
                      dict(precision="fast")))
    cases.append((f"auto (tolerance {label}, reads first) / fast",
                  dict(precision="auto", tolerance=tol, reads_first=True), dict(precision="fast")))
    _cl.Kernel.__call__ = recording
    try:
        ran = {}
        for name, a, b in cases:   # build and warm (auto: twice, as in a sequence)
            t = timer(name)
            t(**b), t(**a), t(**a)
            ran[name] = t.shader.last_precision if a["precision"] == "auto" else ""
        ratios = {name: ([], []) for name, _, _ in cases}
        for i in range(pairs):
            for name, a, b in cases:
                t = timer(name)
                if i % 2:
                    x, y = t(**a), t(**b)
                else:
                    y, x = t(**b), t(**a)
                ratios[name][0].append(x[1] / y[1])
                ratios[name][1].append(x[0] / y[0])
    finally:
        _cl.Kernel.__call__ = record
    return [(name, {"kernel": _quartiles(k), "shade()": _quartiles(w)}, ran[name])
            for name, (k, w) in ratios.items()]


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m bench.bound_cost",
                                description=__doc__.split("\n")[0])
    p.add_argument("--size", default="480x300", help="WxH (default 480x300)")
    p.add_argument("--lights", type=int, default=32)
    p.add_argument("--pairs", type=int, default=60)
    p.add_argument("--tolerance", type=float, action="append", default=None,
                   help="auto's tolerance (repeatable; default: the default tolerance)")
    args = p.parse_args(argv)
    w, h = (int(x) for x in args.size.lower().split("x"))
    tols = args.tolerance or [None]
    load0 = os.getloadavg()
    rows = run((w, h), args.lights, args.pairs, tols)
    print(f"bound cost: demo scene {w}x{h}, {args.lights} point lights + 1 directional, "
          f"Blinn-Phong; {args.pairs} alternating pairs a case; ratio median [IQR]")
    for name, r, ran in rows:
        cells = "  ".join(f"{what} {m:.3f} [{lo:.3f}-{hi:.3f}]" for what, (m, lo, hi) in r.items())
        print(f"  {name:34s} {cells}" + (f"  ran: {ran}" if ran else ""))
    print(f"load average before {load0[0]:.2f}, after {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
