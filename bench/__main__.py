"""pyphongcl benchmark: speed and accuracy of every precision mode, model and kernel variant.

    python -m bench [--quick] [--out DIR] ...        (source checkout, from the repository root)
    pyphongcl bench -- [--quick] ...                 (installed: runs pyphongcl.bench)

Writes DIR/bench.json (everything), DIR/bench.txt (the printed tables) and DIR/bench.png (error
against throughput); --quick writes bench-quick.* instead. See bench/README.md for the columns.

Cases (one per size x lights x model x precision x scene variant):
  sweep     the first --sizes entry, scene n32, every --lights count (counts above
            F64_MAX_LIGHTS only for fast and float32): time should be linear in the lights
  variants  the first size, --base-lights lights, every scene variant (bench/scenes.py): what
            each kernel specialisation saves against the general kernel ("table")
  sizes     every --sizes entry, --base-lights lights, scene n32: time linear in the pixels

Each case: a cold first call (program build if this variant was not built yet in this run, plus
the first run), one warm-up, then up to --repeats timed `enqueue_shade` + `event.wait()` on the
already uploaded G-buffer (the kernel's own time from OpenCL profiling events, and the wall
time around the call), then timed full `shade()` calls (host set-up + kernel + readback), whose
image is compared with the float64 NumPy reference on a strided subset of the pixels.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyopencl as cl

import pyphongcl as pp
from pyphongcl.variants import SRC_PIXEL

from . import flops as flops_mod
from . import accuracy, numpy_baseline, peak, scenes

MODELS = ("phong", "blinn-phong")
PRECISIONS = ("fast", "float32", "float64")
#: light counts above this are not run in float64 (too slow to be worth the time)
F64_MAX_LIGHTS = 1024
#: after the first 3 timed repeats, stop repeating once a case has used this many seconds
CASE_BUDGET_S = 4.0
#: the float64 reference evaluates at most this many light-pixels per case (subsampled pixels)
REF_BUDGET = 4_000_000
#: NumPy baseline: lights it is timed with (then scaled linearly)
NUMPY_LIGHTS = 8

DEFAULTS = dict(sizes="1024x1024,512x512,1920x1080", lights="1,8,64,256,1024,4096",
                base_lights=256, repeats=5)
QUICK = dict(sizes="512x512,256x256,640x360", lights="1,16,128", base_lights=64, repeats=5)


# ---------------------------------------------------------------------------------------------
# command line
def _csv(text):
    return [x.strip() for x in text.split(",") if x.strip()]


def build_parser():
    p = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true",
                   help="small sizes and light counts (under a minute on 2 CPU cores)")
    p.add_argument("--out", default=os.path.join("bench", "results"),
                   help="output directory (default: bench/results, relative to the current "
                        "directory)")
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
# plan
def plan(s):
    """The cases in run order, deduplicated: [((size, variant, lights, model, precision),
    [groups]), ...]. The sweep and size groups always use scene n32."""
    cases = {}

    def add(size, variant, lights, group):
        for model in s["models"]:
            for prec in s["precisions"]:
                if prec == "float64" and lights > F64_MAX_LIGHTS:
                    continue
                cases.setdefault((size, variant, lights, model, prec), set()).add(group)

    main = s["sizes"][0]
    for n in s["lights"]:
        add(main, "n32", n, "sweep")
    for v in s["variants"]:
        add(main, v, s["base_lights"], "variants")
    for size in s["sizes"]:
        add(size, "n32", s["base_lights"], "sizes")
    # run size by size, scene by scene (one upload each), light counts ascending
    order = {v: i for i, v in enumerate(scenes.VARIANTS)}
    keys = sorted(cases, key=lambda k: (s["sizes"].index(k[0]), order[k[1]], k[2],
                                        MODELS.index(k[3]), PRECISIONS.index(k[4])))
    return [(k, sorted(cases[k])) for k in keys]


# ---------------------------------------------------------------------------------------------
# measurement
def _kernel_seconds(event):
    """The kernel's own run time from profiling (None if the queue does not profile)."""
    try:
        return (event.profile.end - event.profile.start) * 1e-9
    except Exception:  # noqa: BLE001 - pyopencl raises RuntimeError/LogicError variants
        return None


def time_case(shader, dev, scene, lights, model, precision, repeats):
    """Timings (seconds) and the last full-shade image of one case."""
    kw = dict(ambient_light=scenes.AMBIENT_LIGHT, model=model, precision=precision,
              background=scenes.BACKGROUND)
    start = t0 = time.perf_counter()
    event, _ = shader.enqueue_shade(dev, scene.materials, lights, **kw)
    event.wait()
    cold = time.perf_counter() - t0
    event, _ = shader.enqueue_shade(dev, scene.materials, lights, **kw)  # warm-up
    event.wait()
    kernel, wall = [], []
    for i in range(repeats):
        t0 = time.perf_counter()
        event, _ = shader.enqueue_shade(dev, scene.materials, lights, **kw)
        event.wait()
        wall.append(time.perf_counter() - t0)
        kernel.append(_kernel_seconds(event))
        if i >= 2 and time.perf_counter() - start > CASE_BUDGET_S:
            break
    if any(k is None for k in kernel):
        kernel = wall
    full, image = [], None
    for i in range(min(3, repeats)):
        t0 = time.perf_counter()
        image = shader.shade(dev, scene.materials, lights, **kw)
        full.append(time.perf_counter() - t0)
        if time.perf_counter() - start > CASE_BUDGET_S:
            break
    return dict(cold_s=cold, kernel_s=statistics.median(kernel), kernel_min_s=min(kernel),
                wall_s=statistics.median(wall), shade_s=statistics.median(full),
                repeats=len(kernel)), image


def ref_stride(pixels, lights, budget=REF_BUDGET):
    """Row and column stride of the reference's pixel subset: about budget/lights pixels."""
    want = max(budget // max(lights, 1), 64)
    return max(1, int(np.ceil(np.sqrt(pixels / want))))


def errors(image, ref):
    """Error of `image` against the float64 reference `ref` (same pixels).

    max_abs, mean_abs  |image - ref| over every channel of every compared pixel
    max_rel            max |image - ref| / ref where ref > 1e-3
    max_levels8        max |to_rgb8(image) - to_rgb8(ref)| (8-bit linear levels, after clamping)
    frac_diff8         fraction of compared pixels whose 8-bit colour differs in any channel
    """
    img = np.asarray(image, np.float64)
    diff = np.abs(img - ref)
    big = ref > 1e-3
    d8 = np.abs(pp.to_rgb8(img).astype(np.int16) - pp.to_rgb8(ref).astype(np.int16))
    return dict(max_abs=float(diff.max()), mean_abs=float(diff.mean()),
                max_rel=float((diff[big] / ref[big]).max()) if big.any() else 0.0,
                max_levels8=int(d8.max()), frac_diff8=float(np.mean(d8.max(axis=-1) > 0)),
                ref_pixels=int(ref.shape[0] * ref.shape[1]))


def numpy_baseline_case(scene, model, n_lights):
    """Seconds per light-pixel of the NumPy float32 baseline (median of 3 runs on the full
    image with n_lights lights), and its error against the reference on a pixel subset."""
    g = scene.gbuffer
    L = scenes.lights(n_lights)
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        img = numpy_baseline.shade(g.position, g.normal, g.camera_position, scene.materials[0],
                                   L.position, L.intensity, model=model,
                                   ambient_light=scenes.AMBIENT_LIGHT)
        times.append(time.perf_counter() - t0)
    stride = ref_stride(scene.pixels, n_lights)
    ref = pp.reference.shade(scene.subsample(stride), scene.materials, L, model=model,
                             ambient_light=scenes.AMBIENT_LIGHT, background=scenes.BACKGROUND)
    t = statistics.median(times)
    return dict(model=model, size=f"{scene.width}x{scene.height}", lights=n_lights,
                seconds=t, ns_per_lp=t / (scene.pixels * n_lights) * 1e9,
                errors=errors(img[::stride, ::stride], ref))


def bytes_per_frame(scene, variant, precision):
    """Bytes a frame must move: planar position 3 + normal 3 + output 3 reals per pixel, + 4
    per pixel for material ids, + one real for a per-pixel shininess plane."""
    item = 8 if precision == "float64" else 4
    per_pixel = 9 * item
    if variant.needs_id:
        per_pixel += 4
    if variant.n_src == SRC_PIXEL:
        per_pixel += item
    return scene.pixels * per_pixel


# ---------------------------------------------------------------------------------------------
# machine
def machine_info(shader):
    dev = shader.device
    cpu = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    llc = None  # the largest cache level sysfs reports (a VM may report the host's)
    for d in sorted(Path("/sys/devices/system/cpu/cpu0/cache").glob("index*")):
        try:
            text = (d / "size").read_text().strip()
            size = int(text[:-1]) * {"K": 2**10, "M": 2**20}[text[-1]]
        except (OSError, ValueError, KeyError, IndexError):
            continue
        llc = max(llc or 0, size)
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return dict(
        device=dev.name.strip(), device_version=dev.version.strip(),
        driver_version=dev.driver_version.strip(), platform=dev.platform.name.strip(),
        platform_version=dev.platform.version.strip(),
        compute_units=dev.max_compute_units, fp64=shader.has_fp64,
        pyopencl=cl.VERSION_TEXT, numpy=np.__version__, pyphongcl=pp.__version__,
        python=platform.python_version(), os=platform.platform(), cpu_model=cpu or
        platform.processor(), cpu_count=os.cpu_count(), cpus_usable=usable, llc_bytes=llc,
        env={k: v for k, v in os.environ.items()
             if k.startswith(("POCL_", "PYPHONGCL_", "OMP_"))},
        date=datetime.datetime.now().isoformat(timespec="seconds"))


# ---------------------------------------------------------------------------------------------
# the run
def run(s, device=None, numpy_on=True, progress=True, log=print):
    """Run every case of settings `s`; returns the result dict that goes to the JSON file."""
    t_start = time.perf_counter()
    queue = cl.CommandQueue(
        cl.Context([pp.choose_device(device)]),
        properties=cl.command_queue_properties.PROFILING_ENABLE)
    shader = pp.Shader(queue)
    info = machine_info(shader)
    if "float64" in s["precisions"] and not shader.has_fp64:
        log(f"note: {info['device']} has no fp64; float64 cases skipped")
        s = dict(s, precisions=[p for p in s["precisions"] if p != "float64"])
    log(f"device: {info['device']} ({info['platform_version']}); CPU: {info['cpu_model']}, "
        f"{info['cpus_usable']} usable cores")
    pk = peak.measure_peak(shader, quick=s["quick"])
    kinds = {p: flops_mod.rsqrt_kind(shader.context, p) for p in ("fast", "float32", "float64")
             if p != "float64" or shader.has_fp64}
    log(f"measured peak: {pk['gflops']:.1f} GFLOP/s float32 FMA, {pk['gbps']:.1f} GB/s read")

    cases = plan(s)
    # Phase 1 times every case and keeps the compared pixels of its image; the NumPy work
    # (reference, baseline) comes after, so that its BLAS threads never compete with a kernel.
    records, pending, built = [], [], set()
    current, dev, scene = None, None, None
    bar = _progress(len(cases), "timing", progress)
    for (size, vname, n_lights, model, prec), groups in cases:
        w, h = size
        bar.set_description(f"{w}x{h} {vname} {n_lights}L {model} {prec}")
        if current != (size, vname):
            dev = scene = None
            scene = scenes.make_scene(vname, w, h)
            dev = shader.upload(scene.gbuffer)
            if "float64" in s["precisions"]:
                dev.planes(np.float64)  # both plane types now, not inside a timed call
            current = (size, vname)
        L = scenes.lights(n_lights)
        variant = shader.variant(dev, scene.materials, L, model=model, precision=prec)
        options = variant.build_options()
        compiled = options not in built
        built.add(options)

        t, image = time_case(shader, dev, scene, L, model, prec, s["repeats"])

        stride = ref_stride(scene.pixels, n_lights)
        pending.append(np.ascontiguousarray(image[::stride, ::stride]))
        lp = scene.pixels * n_lights
        fl, lower = flops_mod.frame_flops(scene.pixels, n_lights, model, prec,
                                          variant.shininess_int,
                                          getattr(variant, "light_block", 0),
                                          kinds.get(prec))
        rec = dict(size=f"{w}x{h}", width=w, height=h, pixels=scene.pixels, lights=n_lights,
                   model=model, precision=prec, variant=vname,
                   variant_description=scene.description, groups=groups,
                   build_options=list(options), lanes=variant.lanes, compiled=compiled,
                   cold_ms=t["cold_s"] * 1e3, first_extra_ms=(t["cold_s"] - t["wall_s"]) * 1e3,
                   ms=t["kernel_s"] * 1e3, ms_min=t["kernel_min_s"] * 1e3,
                   wall_ms=t["wall_s"] * 1e3, shade_ms=t["shade_s"] * 1e3,
                   repeats=t["repeats"],
                   glps=lp / t["kernel_s"] / 1e9, ns_per_lp=t["kernel_s"] / lp * 1e9,
                   flops_per_light=flops_mod.per_light(model, prec, variant.shininess_int,
                                                       kinds.get(prec))[0],
                   flops_per_pixel=flops_mod.PER_PIXEL, flops_lower_bound=lower,
                   gflops=fl / t["kernel_s"] / 1e9,
                   peak_fraction=fl / t["kernel_s"] / 1e9 / pk["gflops"], ref_stride=stride)
        if n_lights == 1:
            nbytes = bytes_per_frame(scene, variant, prec)
            rec.update(bytes_per_frame=nbytes, gbps=nbytes / t["kernel_s"] / 1e9,
                       bandwidth_fraction=nbytes / t["kernel_s"] / 1e9 / pk["gbps"])
        records.append(rec)
        bar.update(1)
    bar.close()
    dev = scene = None

    # Phase 2: errors against the float64 reference, one reference per scene, lights, model
    refs, current, scene = {}, None, None
    bar = _progress(len(records), "reference", progress)
    for rec, image in zip(records, pending):
        if current != (rec["size"], rec["variant"]):
            scene = scenes.make_scene(rec["variant"], rec["width"], rec["height"])
            current = (rec["size"], rec["variant"])
        key = (rec["size"], rec["variant"], rec["lights"], rec["model"])
        if key not in refs:
            bar.set_description(f"reference {rec['size']} {rec['variant']} "
                                f"{rec['lights']}L {rec['model']}")
            refs[key] = pp.reference.shade(
                scene.subsample(rec["ref_stride"]), scene.materials,
                scenes.lights(rec["lights"]), model=rec["model"],
                ambient_light=scenes.AMBIENT_LIGHT, background=scenes.BACKGROUND)
        rec.update(errors(image, refs[key]))
        bar.update(1)
    bar.close()
    del pending, refs

    # Phase 3: the NumPy float32 baseline, per size and model, and each case's ratio to it
    numpy_rows = {}
    if numpy_on:
        for rec in records:
            key = (rec["size"], rec["model"])
            if key not in numpy_rows:
                if progress:
                    print(f"NumPy baseline: {rec['size']} {rec['model']}", file=sys.stderr)
                numpy_rows[key] = numpy_baseline_case(
                    scenes.make_scene("n32", rec["width"], rec["height"]), rec["model"],
                    min(NUMPY_LIGHTS, max(s["lights"])))
            np_s = numpy_rows[key]["ns_per_lp"] * 1e-9 * rec["pixels"] * rec["lights"]
            rec["numpy_ms_scaled"] = np_s * 1e3
            rec["x_numpy"] = np_s / (rec["ms"] * 1e-3)

    return dict(settings={k: ([f"{w}x{h}" for w, h in v] if k == "sizes" else v)
                          for k, v in s.items()},
                machine=info, peak=pk, constants=dict(
                    F64_MAX_LIGHTS=F64_MAX_LIGHTS, CASE_BUDGET_S=CASE_BUDGET_S,
                    REF_BUDGET=REF_BUDGET, NUMPY_LIGHTS=NUMPY_LIGHTS,
                    ambient_light=scenes.AMBIENT_LIGHT, background=scenes.BACKGROUND),
                flop_counts=dict(per_pixel=flops_mod.PER_PIXEL, per_block=flops_mod.BLOCK_FLOPS,
                                 per_light=flops_mod.table(kinds),
                                 rsqrt_kind=kinds),
                kernel_source_sha256=_kernel_hash(),
                numpy_baseline=list(numpy_rows.values()), cases=records,
                scaling=scaling(records, s),
                accuracy=accuracy.run(shader, s["precisions"], s["models"], quick=s["quick"]),
                elapsed_s=time.perf_counter() - t_start)


class _NoBar:
    def set_description(self, text):
        pass

    def update(self, n):
        pass

    def close(self):
        pass


def _progress(total, desc, enabled):
    """A tqdm progress bar on stderr (a silent stand-in without tqdm or when disabled)."""
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    if not enabled:
        return _NoBar()
    return tqdm(total=total, desc=desc, file=sys.stderr, unit="case", dynamic_ncols=True)


def _kernel_hash():
    """sha256 of the shading kernel source as built (includes inlined): which kernel ran."""
    import hashlib

    from pyphongcl.shader import load_source

    try:
        return hashlib.sha256(load_source("phong.cl").encode()).hexdigest()
    except (OSError, RuntimeError):
        return None


def scaling(records, s):
    """Linear-scaling checks.

    lights: per (model, precision), scene n32 at the first size: ns per light-pixel at each
        light count, and a fit ms = overhead_ms + ns_per_lp * pixels * lights minimising the
        relative misfits; fit_max_dev is the largest |fit - measured| / measured.
    pixels: per (model, precision), scene n32 at base_lights: ns per light-pixel at each size.
    """
    main = "{}x{}".format(*s["sizes"][0])
    out = {"lights": [], "pixels": []}
    for model in s["models"]:
        for prec in s["precisions"]:
            rows = sorted((r for r in records if "sweep" in r["groups"] and r["model"] == model
                           and r["precision"] == prec and r["size"] == main),
                          key=lambda r: r["lights"])
            if rows:
                entry = dict(model=model, precision=prec, size=main,
                             ns_per_lp={r["lights"]: r["ns_per_lp"] for r in rows})
                if len(rows) >= 2:
                    x = np.array([r["pixels"] * r["lights"] for r in rows], float)
                    y = np.array([r["ms"] for r in rows])
                    slope, icpt = np.polyfit(x, y, 1, w=1.0 / y)  # relative residuals
                    entry.update(fit_overhead_ms=float(icpt), fit_ns_per_lp=float(slope * 1e6),
                                 fit_max_dev=float(np.max(np.abs(slope * x + icpt - y) / y)))
                out["lights"].append(entry)
            rows = sorted((r for r in records if "sizes" in r["groups"] and r["model"] == model
                           and r["precision"] == prec), key=lambda r: r["pixels"])
            if rows:
                out["pixels"].append(dict(model=model, precision=prec,
                                          lights=rows[0]["lights"],
                                          ns_per_lp={r["size"]: r["ns_per_lp"] for r in rows}))
    return out


# ---------------------------------------------------------------------------------------------
# reporting
def _fmt(value, spec):
    if value is None:
        return "-"
    if isinstance(value, str):
        return value
    return format(value, spec)


def format_table(headers, rows, right=None):
    """Plain-text table with aligned columns (text left-aligned, numbers right-aligned)."""
    cols = list(zip(headers, *rows)) if rows else [(h,) for h in headers]
    widths = [max(len(str(c)) for c in col) for col in cols]
    right = right if right is not None else [i > 0 for i in range(len(headers))]
    lines = []
    for row in [headers, ["-" * w for w in widths]] + list(rows):
        cells = [str(c).rjust(w) if r else str(c).ljust(w)
                 for c, w, r in zip(row, widths, right)]
        lines.append("  ".join(cells).rstrip())
    return "\n".join(lines)


def report(result):
    """All the tables, as text."""
    pk, out = result["peak"], []
    m = result["machine"]
    out.append(f"device {m['device']} | {m['platform_version']} | pyopencl {m['pyopencl']}")
    out.append(f"CPU {m['cpu_model']}, {m['cpus_usable']} usable cores; measured peak "
               f"{pk['gflops']:.1f} GFLOP/s (float32 FMA), {pk['gbps']:.1f} GB/s (read)")
    headers = ["size", "lights", "model", "prec", "variant", "cold ms", "extra", "ms/frame",
               "min ms", "wall ms",
               "shade ms", "G lp/s", "ns/lp", "GFLOP/s", "%peak", "x numpy", "max abs",
               "mean abs", "max rel", "8b max", "8b %diff"]
    rows = []
    for r in result["cases"]:
        lb = "~" if r["flops_lower_bound"] else ""
        rows.append([r["size"], r["lights"], r["model"].replace("blinn-phong", "blinn"),
                     r["precision"], r["variant"],
                     _fmt(r["cold_ms"], ".0f") + ("" if r["compiled"] else "*"),
                     _fmt(r["first_extra_ms"], ".0f"),
                     _fmt(r["ms"], ".2f"), _fmt(r["ms_min"], ".2f"), _fmt(r["wall_ms"], ".2f"),
                     _fmt(r["shade_ms"], ".2f"),
                     _fmt(r["glps"], ".3f"), _fmt(r["ns_per_lp"], ".3f"),
                     lb + _fmt(r["gflops"], ".1f"), lb + _fmt(100 * r["peak_fraction"], ".1f"),
                     _fmt(r.get("x_numpy"), ".0f"), _fmt(r["max_abs"], ".1e"),
                     _fmt(r["mean_abs"], ".1e"), _fmt(r["max_rel"], ".1e"),
                     r["max_levels8"], _fmt(100 * r["frac_diff8"], ".2f")])
    out.append("\nAll cases (ms/frame: kernel only, median; min ms: its fastest repeat; cold: "
               "first call, * = program already built; extra = cold - wall; ~ = flop count a "
               "lower bound)")
    out.append(format_table(headers, rows, right=[False] * 1 + [True] + [False] * 3
                            + [True] * 16))

    # specialisation savings against the general kernel
    var_rows = [r for r in result["cases"] if "variants" in r["groups"]]
    variants = [v for v in scenes.VARIANTS if any(r["variant"] == v for r in var_rows)]
    if var_rows:
        out.append(f"\nKernel variants at {var_rows[0]['size']}, {var_rows[0]['lights']} "
                   "lights: ms/frame (speed-up against the general kernel 'table')")
        rows = []
        for model in MODELS:
            for prec in PRECISIONS:
                got = {r["variant"]: r for r in var_rows
                       if r["model"] == model and r["precision"] == prec}
                if not got:
                    continue
                general = got.get("table")
                cells = []
                for v in variants:
                    r = got.get(v)
                    if r is None:
                        cells.append("-")
                    elif general is None:
                        cells.append(f"{r['ms']:.2f}")
                    else:
                        cells.append(f"{r['ms']:.2f} ({general['ms'] / r['ms']:.2f}x)")
                rows.append([model, prec] + cells)
        out.append(format_table(["model", "prec"] + variants, rows,
                                right=[False, False] + [True] * len(variants)))

    sc = result["scaling"]
    if sc["lights"]:
        counts = sorted({int(k) for e in sc["lights"] for k in e["ns_per_lp"]})
        out.append(f"\nLinear scaling in lights ({sc['lights'][0]['size']}, n32): ns per "
                   "light-pixel; fit ms = overhead + slope * pixels * lights (relative least "
                   "squares)")
        rows = []
        for e in sc["lights"]:
            rows.append([e["model"], e["precision"]]
                        + [_fmt(e["ns_per_lp"].get(c), ".3f") for c in counts]
                        + [_fmt(e.get("fit_overhead_ms"), ".2f"),
                           _fmt(e.get("fit_ns_per_lp"), ".3f"),
                           _fmt(100 * e["fit_max_dev"] if "fit_max_dev" in e else None, ".1f")])
        out.append(format_table(["model", "prec"] + [f"L={c}" for c in counts]
                                + ["overhead ms", "slope ns/lp", "max dev %"], rows,
                                right=[False, False] + [True] * (len(counts) + 3)))
    if sc["pixels"]:
        sizes = []
        for e in sc["pixels"]:
            sizes += [k for k in e["ns_per_lp"] if k not in sizes]
        out.append(f"\nLinear scaling in pixels ({sc['pixels'][0]['lights']} lights, n32): ns "
                   "per light-pixel")
        rows = [[e["model"], e["precision"]] + [_fmt(e["ns_per_lp"].get(k), ".3f")
                                                for k in sizes] for e in sc["pixels"]]
        out.append(format_table(["model", "prec"] + sizes, rows,
                                right=[False, False] + [True] * len(sizes)))

    one = [r for r in result["cases"] if "gbps" in r]
    if one:
        out.append(f"\nOne light: bytes moved per frame / time, against the measured "
                   f"{pk['gbps']:.1f} GB/s read bandwidth (the probe streams "
                   f"{pk['bw_bytes'] / 1e6:.0f} MB; over 100% = the frame stayed in cache)")
        rows = [[r["size"], r["model"], r["precision"], r["variant"],
                 f"{r['bytes_per_frame'] / 1e6:.1f}", f"{r['ms']:.2f}", f"{r['gbps']:.1f}",
                 f"{100 * r['bandwidth_fraction']:.0f}"] for r in one]
        out.append(format_table(["size", "model", "prec", "variant", "MB/frame", "ms",
                                 "GB/s", "% of bw"], rows,
                                right=[False] * 4 + [True] * 4))

    if result["numpy_baseline"]:
        out.append("\nNumPy float32 baseline (timed on the full image with the lights below, "
                   "scaled linearly to each case's light count in the x numpy column)")
        rows = [[b["size"], b["model"], b["lights"], f"{b['seconds'] * 1e3:.1f}",
                 f"{b['ns_per_lp']:.2f}", f"{b['errors']['max_abs']:.1e}",
                 b["errors"]["max_levels8"]] for b in result["numpy_baseline"]]
        out.append(format_table(["size", "model", "lights", "ms", "ns/lp", "max abs", "8b max"],
                                rows, right=[False, False] + [True] * 5))
    if result.get("accuracy"):
        out.append("\n" + accuracy.report(result["accuracy"]))
    out.append(f"\nelapsed {result['elapsed_s']:.1f} s")
    return "\n".join(out)


def plot(result, path):
    """Error against throughput, one point per mode (model x precision) per scene variant.
    Returns False (after a note) if matplotlib is missing."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("note: matplotlib is not installed; no plot (pip install matplotlib)",
              file=sys.stderr)
        return False
    from matplotlib.lines import Line2D

    rows = [r for r in result["cases"] if "variants" in r["groups"]] or result["cases"]
    colours = {"fast": "tab:red", "float32": "tab:blue", "float64": "tab:green"}
    markers = dict(zip(scenes.VARIANTS, "osD^v"))
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for r in rows:
        c = colours[r["precision"]]
        ax.scatter(r["glps"], max(r["max_abs"], 1e-10), s=55, marker=markers[r["variant"]],
                   facecolors=c if r["model"] == "phong" else "none", edgecolors=c)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.tick_params(axis="x", which="minor", labelsize=7)
    ax.set_xlabel("throughput, G light-pixel evaluations / s (kernel only)")
    ax.set_ylabel("max abs error against the float64 reference")
    first = rows[0] if rows else {}
    ax.set_title(f"pyphongcl on {result['machine']['device']}\n{first.get('size', '')}, "
                 f"{first.get('lights', '')} point lights", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    used = [v for v in scenes.VARIANTS if any(r["variant"] == v for r in rows)]
    handles = ([Line2D([], [], ls="", marker="o", color=colours[p], label=p)
                for p in PRECISIONS if any(r["precision"] == p for r in rows)]
               + [Line2D([], [], ls="", marker=markers[v], color="grey", label=v) for v in used]
               + [Line2D([], [], ls="", marker="o", color="k", label="phong (filled)"),
                  Line2D([], [], ls="", marker="o", color="k", markerfacecolor="none",
                         label="blinn-phong (open)")])
    ax.legend(handles=handles, fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def main(argv=None):
    """Run the benchmark; returns the exit code (0 ok, 1 failure, 2 bad command line)."""
    parser = build_parser()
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
        print(f"bench: error: {exc}", file=sys.stderr)
        return 2

    cache_dir, old_cache = None, os.environ.get("POCL_CACHE_DIR")
    if not args.warm_cache:
        # PoCL reads it when the platform is first initialised: effective if nothing in this
        # process has used OpenCL yet (always so for `python -m bench` / `pyphongcl bench`)
        cache_dir = tempfile.mkdtemp(prefix="pyphongcl-bench-pocl-")
        os.environ["POCL_CACHE_DIR"] = cache_dir
    try:
        result = run(s, device=args.device, numpy_on=not args.no_numpy,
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
        print(f"bench: error: {exc}", file=sys.stderr)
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
