"""pyphongcl benchmark: speed and accuracy of every precision mode, model and kernel variant.

    python -m bench [--quick] [--out DIR] ...        (source checkout, from the repository root)
    pyphongcl bench [--quick] [--out DIR] ...        (installed too: runs pyphongcl.bench)

DIR defaults to bench/results for `python -m bench` (the checkout's results folder) and to
pyphongcl-bench-results for `pyphongcl bench`, both relative to the current directory.
Writes DIR/bench.json (everything), DIR/bench.txt (the printed tables) and DIR/bench.png (error
against throughput); --quick writes bench-quick.* instead. See bench/README.md for the columns.

The command line and the output files; the cases and their timing are in bench/harness.py, the
tables in bench/report.py, the plot in bench/plot.py.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyopencl as cl

from . import harness, scenes
from .harness import MODELS, PRECISIONS
from .plot import plot
from .report import report

DEFAULTS = dict(sizes="1024x1024,512x512,1920x1080", lights="1,8,64,256,1024,4096",
                base_lights=256, repeats=5)
QUICK = dict(sizes="512x512,256x256,640x360", lights="1,16,128", base_lights=64, repeats=5)


# ---------------------------------------------------------------------------------------------
# command line
def _csv(text):
    return [x.strip() for x in text.split(",") if x.strip()]


#: the default output directory of each way to run the benchmark (relative to the current
#: directory): the checkout's results folder, or one named after the package where
#: `pyphongcl bench` runs from anywhere
DEFAULT_OUT = {"python -m bench": os.path.join("bench", "results"),
               "pyphongcl bench": "pyphongcl-bench-results"}


def build_parser(prog="python -m bench"):
    out = DEFAULT_OUT.get(prog, DEFAULT_OUT["python -m bench"])
    p = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true",
                   help="small sizes and light counts (under a minute on 2 CPU cores)")
    p.add_argument("--out", default=out, metavar="DIR",
                   help=f"output directory, created if missing (default: {out}, relative to "
                        "the current directory)")
    p.add_argument("--precisions", default=",".join(PRECISIONS),
                   help="comma list of precision modes (default: %(default)s)")
    p.add_argument("--models", default=",".join(MODELS),
                   help="comma list of models (default: %(default)s)")
    p.add_argument("--variants", default=",".join(scenes.VARIANTS),
                   help="comma list of scene variants (default: %(default)s)")
    p.add_argument("--lights", default=None,
                   help=f"comma list of light counts of the sweep (default: {DEFAULTS['lights']};"
                        f" quick: {QUICK['lights']})")
    p.add_argument("--sizes", default=None,
                   help=f"comma list of WIDTHxHEIGHT; the first is the sweep's (default: "
                        f"{DEFAULTS['sizes']}; quick: {QUICK['sizes']})")
    p.add_argument("--base-lights", type=int, default=None,
                   help=f"lights of the variant and size cases (default: "
                        f"{DEFAULTS['base_lights']}; quick: {QUICK['base_lights']})")
    p.add_argument("--repeats", type=int, default=None,
                   help=f"timed repeats per case, median reported (default: "
                        f"{DEFAULTS['repeats']}; quick: {QUICK['repeats']})")
    p.add_argument("--device", default=None,
                   help="OpenCL device, PYPHONGCL_DEVICE syntax (default: pyphongcl's choice)")
    p.add_argument("--warm-cache", action="store_true",
                   help="keep PoCL's on-disk kernel cache (default: a fresh temporary one, so "
                        "that cold times include the compiler)")
    p.add_argument("--no-numpy", action="store_true", help="skip the NumPy float32 baseline")
    p.add_argument("--no-plot", action="store_true", help="do not write the PNG plot")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _settings(args):
    """Resolved settings (quick defaults filled in), validated."""
    d = QUICK if args.quick else DEFAULTS
    s = dict(quick=args.quick,
             sizes=[scenes.parse_size(x) for x in _csv(args.sizes or d["sizes"])],
             lights=sorted({int(x) for x in _csv(args.lights or d["lights"])}),
             base_lights=args.base_lights if args.base_lights is not None else d["base_lights"],
             repeats=args.repeats if args.repeats is not None else d["repeats"],
             precisions=_csv(args.precisions), models=_csv(args.models),
             variants=_csv(args.variants))
    for name, allowed in (("precisions", PRECISIONS), ("models", MODELS),
                          ("variants", scenes.VARIANTS)):
        bad = [x for x in s[name] if x not in allowed]
        if bad or not s[name]:
            raise ValueError(f"--{name}: expected a comma list of {', '.join(allowed)}")
    if not s["sizes"] or not s["lights"] or min(s["lights"]) < 1 or s["base_lights"] < 1:
        raise ValueError("--sizes/--lights/--base-lights: need at least one size and light "
                         "counts >= 1")
    if s["repeats"] < 1:
        raise ValueError("--repeats must be >= 1")
    return s


# ---------------------------------------------------------------------------------------------
# the run and its output files
def main(argv=None, prog="python -m bench"):
    """Run the benchmark; returns the exit code (0 ok, 1 failure, 2 bad command line).
    `prog`: how it was called ("pyphongcl bench" from the pyphongcl command), for the usage
    line and the default output directory."""
    parser = build_parser(prog)
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--"]:  # `pyphongcl bench -- --quick` passes the separator through
        argv = argv[1:]
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2)
        return int(exc.code or 0)
    try:
        s = _settings(args)
    except ValueError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2

    cache_dir, old_cache = None, os.environ.get("POCL_CACHE_DIR")
    if not args.warm_cache:
        # PoCL reads it when the platform is first initialised: effective if nothing in this
        # process has used OpenCL yet (always so for `python -m bench` / `pyphongcl bench`)
        cache_dir = tempfile.mkdtemp(prefix="pyphongcl-bench-pocl-")
        os.environ["POCL_CACHE_DIR"] = cache_dir
    try:
        result = harness.run(s, device=args.device, numpy_on=not args.no_numpy,
                             progress=not args.no_progress)
        result["settings"]["pocl_cache"] = "warm (user's)" if args.warm_cache else "fresh"
        out_dir = Path(args.out)
        out_dir.mkdir(parents=True, exist_ok=True)
        stem = "bench-quick" if s["quick"] else "bench"
        text = report(result)
        print(text)
        (out_dir / f"{stem}.txt").write_text(text + "\n")
        with open(out_dir / f"{stem}.json", "w") as f:
            json.dump(result, f, indent=1, default=_json_default)
        written = [out_dir / f"{stem}.json", out_dir / f"{stem}.txt"]
        if not args.no_plot and plot(result, out_dir / f"{stem}.png"):
            written.append(out_dir / f"{stem}.png")
        print("wrote " + ", ".join(str(p) for p in written))
        return 0
    except (ValueError, TypeError, RuntimeError, OSError, cl.Error) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    finally:
        if cache_dir is not None:
            if old_cache is None:
                os.environ.pop("POCL_CACHE_DIR", None)
            else:
                os.environ["POCL_CACHE_DIR"] = old_cache
            shutil.rmtree(cache_dir, ignore_errors=True)


def _json_default(obj):
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (set, tuple)):
        return list(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


if __name__ == "__main__":
    sys.exit(main())
