"""The benchmark's plot: error against throughput (bench.png)."""

from __future__ import annotations

import sys

from . import scenes
from pyphongcl.precision import BY_COST as PRECISIONS   # fast, float32, float64


def _pyplot():
    """matplotlib.pyplot on the Agg backend, or None (after a note) if it is not installed."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("note: matplotlib is not installed; no plot (pip install matplotlib)",
              file=sys.stderr)
        return None
    return plt


def plot(result, path):
    """Error against throughput, one point per mode (model x precision) per scene variant.
    Returns False (after a note) if matplotlib is missing."""
    plt = _pyplot()
    if plt is None:
        return False
    import matplotlib
    from matplotlib.lines import Line2D

    rows = [r for r in result["cases"] if "variants" in r["groups"]] or result["cases"]
    colours = {"fast": "tab:red", "float32": "tab:blue", "float64": "tab:green"}
    markers = dict(zip(scenes.VARIANTS, "osD^vP"))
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


def plot_accuracy(acc, path):
    """Measured error (solid) and the a-priori bound (dashed) over the exponent n, per mode,
    one panel per model (bench.accuracy's shininess sweep). False if matplotlib is missing."""
    plt = _pyplot()
    if plt is None:
        return False
    colours = {"fast": "tab:red", "float32": "tab:blue", "float64": "tab:green"}
    models = sorted({r["model"] for r in acc["shininess"]})
    fig, axes = plt.subplots(1, len(models), figsize=(5.5 * len(models), 4.5), squeeze=False)
    for ax, model in zip(axes[0], models):
        for prec in PRECISIONS:
            rows = [r for r in acc["shininess"] if r["model"] == model and r["precision"] == prec]
            if not rows:
                continue
            n = [r["shininess"] for r in rows]
            ax.plot(n, [max(r["max_abs"], 1e-17) for r in rows], "-o", ms=3,
                    color=colours[prec], label=f"{prec} measured")
            ax.plot(n, [r["bound"] for r in rows], "--", color=colours[prec],
                    label=f"{prec} bound")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.axhline(0.5 / 255, color="grey", lw=0.8, ls=":")
        ax.set_title(f"{model}: max abs error and a-priori bound ({acc['size']}, "
                     f"{acc['lights']} lights)", fontsize=9)
        ax.set_xlabel("shininess n")
        ax.set_ylabel("absolute error (linear units); dotted: half an 8-bit level")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True
