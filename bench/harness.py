"""The benchmark's cases: planning, timing, errors against the reference, the machine, the run.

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
image is compared with the float64 NumPy reference on a strided subset of the pixels
(accuracy.errors). run() also measures the peak probes and the accuracy sweeps (bench.accuracy)
and returns everything that goes to bench.json.
"""

from __future__ import annotations

import datetime
import hashlib
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import pyopencl as cl

import pyphongcl as pp
from pyphongcl._cl import load_source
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
                errors=accuracy.errors(img[::stride, ::stride], ref))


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
                   peak_fraction=fl / t["kernel_s"] / 1e9 / pk["gflops"],
                   peak_fraction_avx=lp * flops_mod.per_light(
                       model, prec, variant.shininess_int, flops_mod.AVX_KINDS[prec])[0]
                   / t["kernel_s"] / 1e9 / pk["gflops"], ref_stride=stride)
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
        rec.update(accuracy.errors(image, refs[key]))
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
