"""The benchmark's text report: every table of a run's result (bench.harness.run)."""

from __future__ import annotations

from . import accuracy, scenes
from .harness import MODELS, PRECISIONS
from .table import fmt, format_table


def report(result):
    """All the tables, as text."""
    pk, out = result["peak"], []
    m = result["machine"]
    out.append(f"device {m['device']} | {m['platform_version']} | pyopencl {m['pyopencl']}")
    out.append(f"CPU {m['cpu_model']}, {m['cpus_usable']} usable cores; measured peak "
               f"{pk['gflops']:.1f} GFLOP/s (float32 FMA), {pk['gbps']:.1f} GB/s (read)")
    headers = ["size", "lights", "model", "prec", "variant", "cold ms", "extra", "ms/frame",
               "min ms", "wall ms",
               "shade ms", "G lp/s", "ns/lp", "GFLOP/s", "%peak", "%pk AVX", "x numpy",
               "max abs",
               "mean abs", "max rel", "8b max", "8b %diff"]
    rows = []
    for r in result["cases"]:
        lb = "~" if r["flops_lower_bound"] else ""
        rows.append([r["size"], r["lights"], r["model"].replace("blinn-phong", "blinn"),
                     r["precision"], r["variant"],
                     fmt(r["cold_ms"], ".0f") + ("" if r["compiled"] else "*"),
                     fmt(r["first_extra_ms"], ".0f"),
                     fmt(r["ms"], ".2f"), fmt(r["ms_min"], ".2f"), fmt(r["wall_ms"], ".2f"),
                     fmt(r["shade_ms"], ".2f"),
                     fmt(r["glps"], ".3f"), fmt(r["ns_per_lp"], ".3f"),
                     lb + fmt(r["gflops"], ".1f"), lb + fmt(100 * r["peak_fraction"], ".1f"),
                     lb + fmt(None if r.get("peak_fraction_avx") is None   # older runs
                              else 100 * r["peak_fraction_avx"], ".1f"),
                     fmt(r.get("x_numpy"), ".0f"), fmt(r["max_abs"], ".1e"),
                     fmt(r["mean_abs"], ".1e"), fmt(r["max_rel"], ".1e"),
                     r["max_levels8"], fmt(100 * r["frac_diff8"], ".2f")])
    out.append("\nAll cases (ms/frame: kernel only, median; min ms: its fastest repeat; cold: "
               "first call, * = program already built; extra = cold - wall; ~ = flop count a "
               "lower bound; %peak by this device's flop counts, %pk AVX by the light loop's "
               "counts on an AVX CPU, the same on every machine: bench/flops.py AVX_KINDS)")
    out.append(format_table(headers, rows, right=[False] * 1 + [True] + [False] * 3
                            + [True] * 17))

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
                        + [fmt(e["ns_per_lp"].get(c), ".3f") for c in counts]
                        + [fmt(e.get("fit_overhead_ms"), ".2f"),
                           fmt(e.get("fit_ns_per_lp"), ".3f"),
                           fmt(100 * e["fit_max_dev"] if "fit_max_dev" in e else None, ".1f")])
        out.append(format_table(["model", "prec"] + [f"L={c}" for c in counts]
                                + ["overhead ms", "slope ns/lp", "max dev %"], rows,
                                right=[False, False] + [True] * (len(counts) + 3)))
    if sc["pixels"]:
        sizes = []
        for e in sc["pixels"]:
            sizes += [k for k in e["ns_per_lp"] if k not in sizes]
        out.append(f"\nLinear scaling in pixels ({sc['pixels'][0]['lights']} lights, n32): ns "
                   "per light-pixel")
        rows = [[e["model"], e["precision"]] + [fmt(e["ns_per_lp"].get(k), ".3f")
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
