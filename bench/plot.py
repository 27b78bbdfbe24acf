"""The benchmark's plot: error against throughput (bench.png)."""

from __future__ import annotations

import sys

from . import scenes
from .harness import PRECISIONS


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
