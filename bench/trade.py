"""The speed/accuracy trade per precision mode, on three scenes (issue 22): time per frame,
measured max error against the float64 reference, the a-priori bound (pyphongcl/precision.py)
and the bound computed with the frame (error_bound=True; pyphongcl/passes/bound.py), and what
precision="auto" ran at the default tolerance.

    python -m bench.accuracy --trade [--write docs/_generated]   # table (and its .md, .png)

Scenes (480x300, 32 lights):
  demo       pp.scene.demo_scene(480, 300, lights=32), Blinn-Phong, ambient 0.2
  high-n     the demo G-buffer and lights, Phong, every material's shininess 1e4 (the HIGH_N
             complement path)
  back-lit   the demo G-buffer, Blinn-Phong, the lights behind the spheres as the camera sees
             them (L near -V at the silhouettes: the half vector's condition kappa is large)
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

import pyphongcl as pp

from .table import format_table

WIDTH, HEIGHT, LIGHTS = 480, 300, 32
REPEATS = 9


def scenes():
    """{name: (gbuffer, materials, lights, shade keywords)}."""
    g, mats, lights, cam = pp.scene.demo_scene(WIDTH, HEIGHT, lights=LIGHTS)
    high = [pp.Material(m.ambient, m.diffuse, m.specular, shininess=1e4) for m in mats]
    # lights beyond the scene's centre on the camera's line of sight, spread a little
    centre = np.asarray(cam.look_at, np.float64)
    away = centre - np.asarray(cam.position, np.float64)
    rng = np.random.default_rng(7)
    pos = centre + 1.5 * away + rng.normal(0.0, 0.15 * np.linalg.norm(away), (LIGHTS, 3))
    back = pp.PointLights(pos, np.full((LIGHTS, 3), 2.0 / LIGHTS))
    return {
        "demo": (g, mats, lights, dict(model="blinn-phong", ambient_light=0.2)),
        "high-n": (g, high, lights, dict(model="phong", ambient_light=0.2)),
        "back-lit": (g, mats, back, dict(model="blinn-phong", ambient_light=0.2)),
    }


def _best_ms(fn):
    fn()   # build and warm
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def run(shader):
    """[dict(scene, mode, ms, ms_bound, measured, apriori, frame, ran)] per scene and mode."""
    modes = [m for m in pp.PRECISIONS if m != "float64" or shader.has_fp64]
    rows = []
    for name, (g, mats, lights, kw) in scenes().items():
        dev = shader.upload(g)
        ref = pp.reference.shade(g, mats, lights, **kw)
        for mode in modes + ["auto"]:
            shade = lambda **k: shader.shade(dev, mats, lights, precision=mode, **kw, **k)  # noqa: E731
            ms = _best_ms(shade)
            img = shade()
            ran, apriori = shader.last_precision, shader.last_error_bound
            if mode == "auto":
                apriori = None
                ms_bound, frame = ms, shader.last_error_bound
            else:
                ms_bound = _best_ms(lambda: shade(error_bound=True))
                frame = float(shade(error_bound=True)[1].max())
            measured = float(np.abs(np.asarray(img, np.float64) - ref).max())
            rows.append(dict(scene=name, mode=mode, ms=ms, ms_bound=ms_bound, measured=measured,
                             apriori=apriori, frame=frame, ran=ran))
    return rows


def _g(x):
    return "-" if x is None else f"{x:.2g}"


def table(rows, markdown=False):
    """The rows as a text table (markdown=True: a Markdown pipe table)."""
    head = ["scene", "mode", "ms/frame", "ms with bound", "measured max err", "a-priori bound",
            "frame bound", "frame / measured", "ran"]
    body = [[r["scene"], r["mode"], f"{r['ms']:.1f}", f"{r['ms_bound']:.1f}",
             _g(r["measured"]), _g(r["apriori"]), _g(r["frame"]),
             f"{r['frame'] / r['measured']:.0f}x" if r["measured"] > 0 else "-", r["ran"]]
            for r in rows]
    if not markdown:
        return format_table(head, body, right=[2 <= i <= 7 for i in range(len(head))])
    lines = ["| " + " | ".join(head) + " |",
             "|" + "|".join("---:" if 2 <= i <= 7 else "---" for i in range(len(head))) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)


def plot(rows, path):
    """Per scene, the measured error, a-priori bound and frame bound of each mode (log)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["scene"] for r in rows))
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.6), sharey=True)
    for ax, name in zip(np.atleast_1d(axes), names):
        sub = [r for r in rows if r["scene"] == name]
        x = np.arange(len(sub))
        for i, (key, label) in enumerate((("measured", "measured max error"),
                                          ("apriori", "a-priori bound"),
                                          ("frame", "frame bound"))):
            vals = [r[key] if r[key] else np.nan for r in sub]
            ax.bar(x + (i - 1) * 0.27, vals, 0.27, label=label)
        ax.set_xticks(x, [f"{r['mode']}\n{r['ms']:.0f} ms" for r in sub])
        ax.set_yscale("log")
        ax.set_title(name)
        ax.axhline(pp.precision.DEFAULT_TOLERANCE, color="k", lw=0.8, ls="--")
    np.atleast_1d(axes)[0].set_ylabel("absolute error (linear units)")
    np.atleast_1d(axes)[0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(rows, folder, command, machine):
    """docs/precision.md's generated table (precision_table.md) and plot (precision_trade.png)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    text = (f"Generated by `{command}` on {machine}. Dashed line in the plot: the default "
            f"tolerance ({pp.precision.DEFAULT_TOLERANCE:.2g}, half an 8-bit level). \"ran\": "
            "`shader.last_precision` (auto at the default tolerance).\n\n" + table(rows, True)
            + "\n")
    (folder / "precision_table.md").write_text(text)
    plot(rows, folder / "precision_trade.png")
