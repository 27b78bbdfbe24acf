"""First-frame benchmark: `pyphongcl render` of the demo in a fresh process with a warm kernel
cache, against that process's import time plus its shading time (issue 20's target: total
<= 1.5 x (import + shade)).

    python -m bench.first_frame [--repeats 5] [--cache-dir DIR] [--tree DIR] [--json FILE]
                                [-- RENDER OPTIONS...]

One warm-up render first (it fills the cache when it is cold, and writes the .pyc files an
installed package has), then --repeats rounds, each of four fresh processes run one after the
other, and a fifth, `python -c pass` (the interpreter's own start and exit), so that the
figures of a round share the machine's load:
  total    wall clock of `python -m pyphongcl render -o TMP/demo.png [RENDER OPTIONS]`
           around the whole process, interpreter start and exit included
  import   `import pyphongcl.cli` (what the command imports before it parses its options),
           timed inside a fresh interpreter; and, a fourth process, every import of a render
           (`python -X importtime -m pyphongcl render ...`, top-level modules' cumulative
           times summed: the modules the command imports on the way too, OpenImageIO's
           among them), with the ratio against that as well
  shade    the render's own shade call run again in the same process, warm: the command runs
           in-process with its shade call (pyphongcl.frame.shade_with_options) wrapped, so
           that the call it makes, with its arguments, is repeated right after it (median of
           3): the kernels, the G-buffer upload and planarising, the host packing and the
           readback of a frame whose programs are built and whose inputs are those of the
           last frame (so the Shader's frame memo keeps the packed lights, as in a second
           frame)
That third process also reports where the rest of its render went (in-process, ms): the
argument parser (every subcommand's: each command builds them all), Shader() (device
discovery and context) and within it `cl.get_platforms()` (the OpenCL drivers' load), the
demo G-buffer (the NumPy ray cast), the shadow maps (--shadows), the first shade
call (program loading on top of the warm call), the image write and within it OpenImageIO's
load, the render in all (without the benchmark's repeated calls); and how each program was
made (`binary`: from its saved binary, `source`: the driver given the source; cold: compiled).

Prints the medians and the ranges over the rounds, the ratio total / (import + shade) of the
medians and its range over the rounds, what the target leaves for everything beside the
import and the shading (0.5 x their sum) against what the render spent there, the load
average before and after, and the CPU.
PYTHONDONTWRITEBYTECODE is removed from the children's environment (an installed package
imports from .pyc files).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: issue 20's bound on total / (import + shade)
TARGET = 1.5

_IMPORT = ("import time; t = time.perf_counter(); import pyphongcl.cli; "
           "print(time.perf_counter() - t)")

# the render in-process, the shade call repeated warm and the other steps timed (module
# attributes the command looks up when it runs, so wrapping them changes nothing it does)
_SHADE = r"""
import json, sys, time
T0 = time.perf_counter()
from pyphongcl import _cl, frame
from pyphongcl.cli import main, render
T1 = time.perf_counter()
out = {"import_s": T1 - T0, "steps": {}, "builds": []}
try:
    _cl.add_build_listener(lambda label, cold, how: out["builds"].append([label, cold, how]),
                           how=True)
except TypeError:   # a pyphongcl before saved binaries (bench.first_frame --tree)
    _cl.add_build_listener(lambda label, cold: out["builds"].append([label, cold, "source"]))

def timed(name, fn):
    def call(*a, **k):
        t = time.perf_counter()
        value = fn(*a, **k)
        out["steps"][name] = out["steps"].get(name, 0.0) + time.perf_counter() - t
        return value
    return call

shade = frame.shade_with_options   # the command's shade call
def shade_twice(*a, **k):
    t = time.perf_counter()
    img = shade(*a, **k)
    out["steps"]["first shade"] = time.perf_counter() - t
    warm = []
    for _ in range(3):
        t = time.perf_counter()
        shade(*a, **k)
        warm.append(time.perf_counter() - t)
    out["shade_s"] = sorted(warm)[1]
    out["repeats_s"] = sum(warm)
    return img

frame.shade_with_options = shade_twice
import pyopencl as cl
cl.get_platforms = timed("platforms", cl.get_platforms)   # device.py calls cl.get_platforms()
try:   # the write's first step (not in a pyphongcl before pyphongcl.io.images: --tree)
    from pyphongcl.io import images
    images._oiio = timed("OpenImageIO load", images._oiio)
except (ImportError, AttributeError):
    pass
frame.demo_gbuffer = timed("demo G-buffer", frame.demo_gbuffer)
frame.write = timed("write", frame.write)
frame.attach_shadows = timed("shadow maps", frame.attach_shadows)
render._shader = timed("Shader()", render._shader)
import pyphongcl.cli as cli   # main() calls the module's build_parser()
cli.build_parser = timed("argument parser", cli.build_parser)
status = main(["render"] + sys.argv[1:])
# the render alone: the repeated shade calls are the benchmark's, not the command's
out["render_s"] = time.perf_counter() - T1 - out["repeats_s"]
print("FIRST_FRAME " + json.dumps(out))
sys.exit(status)
"""


def _env(cache_dir, tree):
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPATH"] = os.pathsep.join([str(tree)] + [p for p in [env.get("PYTHONPATH")]
                                                       if p])
    if cache_dir:
        env["PYPHONGCL_CACHE_DIR"] = str(cache_dir)
    return env


def _run(args, env, stderr=False):
    t = time.perf_counter()
    run = subprocess.run([sys.executable, *args], env=env, cwd=env["PYTHONPATH"].split(
        os.pathsep)[0], capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t
    if run.returncode != 0:
        raise RuntimeError(f"{' '.join(args[:3])} ... failed ({run.returncode}):\n"
                           f"{run.stderr}")
    return wall, (run.stderr if stderr else run.stdout)


def _all_imports(text):
    """Seconds of every top-level import in `python -X importtime` output (each module's
    cumulative time once: the nested ones are inside their importer's)."""
    total = 0
    for line in text.splitlines():
        if line.startswith("import time:") and line.count("|") == 2:
            _, cumulative, name = line.split("|")
            if name.startswith(" ") and not name.startswith("  ") and cumulative.strip().isdigit():
                total += int(cumulative)
    return total / 1e6


def cpu_name():
    """'model name (family F model M)' from /proc/cpuinfo (None where it is not there)."""
    fields = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if ":" in line:
                k, v = (s.strip() for s in line.split(":", 1))
                if not k:
                    break
                fields.setdefault(k, v)
    except OSError:
        return None
    return (f"{fields.get('model name', '?')} (family {fields.get('cpu family', '?')} "
            f"model {fields.get('model', '?')}), {os.cpu_count()} CPUs")


def measure(render_args, repeats=5, cache_dir=None, out_dir=None, tree=ROOT):
    """The rounds (module docstring): a dict of lists per figure, and the children's details.
    tree: the pyphongcl checkout the children run (another one for an A/B)."""
    env = _env(cache_dir, tree)
    out_dir = Path(out_dir or tempfile.mkdtemp(prefix="first-frame-"))
    target = ["-o", str(out_dir / "demo.png")] + list(render_args)
    _run(["-m", "pyphongcl", "render"] + target, env)          # warm-up
    rounds = {"total": [], "import": [], "shade": [], "ratio": [], "all imports": [],
              "ratio (all imports)": [], "interpreter": []}
    details = []
    for _ in range(repeats):
        total, _ = _run(["-m", "pyphongcl", "render"] + target, env)
        rounds["interpreter"].append(_run(["-c", "pass"], env)[0])
        _, text = _run(["-c", _IMPORT], env)
        imported = float(text.strip().splitlines()[-1])
        _, text = _run(["-c", _SHADE] + target, env)
        line = next(s for s in text.splitlines() if s.startswith("FIRST_FRAME "))
        detail = json.loads(line[len("FIRST_FRAME "):])
        details.append(detail)
        for name, value in (("total", total), ("import", imported),
                            ("shade", detail["shade_s"])):
            rounds[name].append(value)
        rounds["ratio"].append(total / (imported + detail["shade_s"]))
        _, text = _run(["-X", "importtime", "-m", "pyphongcl", "render"] + target, env,
                       stderr=True)
        everything = _all_imports(text)
        rounds["all imports"].append(everything)
        rounds["ratio (all imports)"].append(total / (everything + detail["shade_s"]))
    return rounds, details


def _span(values, scale=1000.0, fmt="{:.0f}"):
    return (f"{fmt.format(statistics.median(values) * scale)} "
            f"({fmt.format(min(values) * scale)}-{fmt.format(max(values) * scale)})")


def report(rounds, details, load_before, load_after):
    med = {k: statistics.median(v) for k, v in rounds.items()}
    slack = 1000 * (TARGET - 1)   # ms per second of import + shade the target leaves
    lines = [f"CPU: {cpu_name()}",
             f"load average (1 min) before {load_before:.2f}, after {load_after:.2f}",
             f"rounds: {len(rounds['total'])}; median (min-max), ms",
             f"  total   {_span(rounds['total'])}",
             f"  import  {_span(rounds['import'])}",
             f"  shade   {_span(rounds['shade'])}",
             f"  ratio   total / (import + shade) of the medians: "
             f"{med['total'] / (med['import'] + med['shade']):.2f}; per round "
             f"{_span(rounds['ratio'], 1.0, '{:.2f}')} (target <= {TARGET:g})",
             f"  all imports of a render (python -X importtime: the lazy ones too) "
             f"{_span(rounds['all imports'])}; ratio total / (all imports + shade) per round "
             f"{_span(rounds['ratio (all imports)'], 1.0, '{:.2f}')}",
             f"  at {TARGET:g}x the render may spend {TARGET - 1:g} x (import + shade) = "
             f"{slack * (med['import'] + med['shade']):.0f} ms beside its import and shading "
             f"({slack * (med['all imports'] + med['shade']):.0f} against all imports); it spent "
             f"{1000 * (med['total'] - med['import'] - med['shade']):.0f} "
             f"there ({1000 * (med['total'] - med['all imports'] - med['shade']):.0f} beside all "
             f"imports), of which "
             f"the interpreter's start and exit (python -c pass) {_span(rounds['interpreter'])}",
             "  in the render's process (median ms; platforms: cl.get_platforms() inside "
             "Shader(); OpenImageIO load: inside the write):"]
    steps = sorted({k for d in details for k in d["steps"]})
    for name in steps:
        ms = statistics.median(d["steps"].get(name, 0.0) for d in details) * 1000
        lines.append(f"    {name:16s} {ms:.0f}")
    lines.append(f"    {'render (all)':16s} "
                 f"{statistics.median(d['render_s'] for d in details) * 1000:.0f}")
    made = {}
    for label, cold, how in details[-1]["builds"]:
        made.setdefault((how, bool(cold)), []).append(label)
    lines.append("  programs (last round): " + "; ".join(
        f"{how}{' (compiled)' if cold else ''}: {', '.join(labels)}"
        for (how, cold), labels in sorted(made.items())))
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m bench.first_frame",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=5, help="rounds (default 5)")
    p.add_argument("--cache-dir", default=None,
                   help="PYPHONGCL_CACHE_DIR for every child (default: the environment's)")
    p.add_argument("--tree", default=str(ROOT),
                   help="the pyphongcl checkout to run (default: this one; another for an A/B)")
    p.add_argument("--json", default=None, help="also write the figures to this file")
    p.add_argument("render", nargs=argparse.REMAINDER,
                   help="after --: options given to `pyphongcl render` (default: none, the "
                        "demo as `pyphongcl render -o demo.png` makes it)")
    args = p.parse_args(argv)
    render_args = [a for a in args.render if a != "--"]
    before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="first-frame-") as tmp:
        rounds, details = measure(render_args, args.repeats, args.cache_dir, tmp,
                                  Path(args.tree).resolve())
    after = os.getloadavg()[0]
    print(report(rounds, details, before, after))
    if args.json:
        Path(args.json).write_text(json.dumps({"rounds": rounds, "details": details,
                                               "cpu": cpu_name(), "load": [before, after],
                                               "render_args": render_args}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
