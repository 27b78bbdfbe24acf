"""Accuracy sweeps of the benchmark: each precision mode's error against the float64 reference
over the shininess range, and the error of scenes far from the world origin with and without
the camera-relative origin shift.

    python -m bench.accuracy [--quick]        print both tables (also part of `python -m bench`)
    python -m bench.accuracy --trade [--write docs/_generated]   the speed/accuracy trade per
                                              mode on three scenes (bench/trade.py)

Shininess sweep: the benchmark's demo G-buffer (spheres on a plane, ray-cast), one material,
SWEEP_LIGHTS point lights, n over SHININESS (integer n compile to repeated squaring, the others
to the polynomial pow), both models, every mode. Errors as errors() below (absolute, relative
where ref > 1e-3, and 8-bit levels) on every pixel.

Exponent sweep: highlight_scene (mirror-exact and near-mirror random geometry, one light),
n from 100 to 1e6, the classic base and the complement (HIGH_N) path each forced in turn;
the basis of variants.HIGH_N_MIN and of precision.py's figures.

Every row also carries the a-priori bound (pyphongcl/precision.py) of the path the library
takes, beside the measured error.

Origin sweep: the same scene and lights translated by OFFSETS, shaded with the default
origin (the camera position, subtracted in float64 on the host) and with origin=(0, 0, 0)
(world coordinates rounded to float32 on the device), each compared with the reference of the
untranslated scene.
"""

from __future__ import annotations

import argparse
import contextlib
import sys

import numpy as np

import pyphongcl as pp

from . import scenes
from .table import fmt, format_table

SHININESS = (1.0, 2.5, 10.0, 32.0, 37.5, 128.0, 1000.0, 10000.0, 1e5, 1e6)
EXPONENTS = (100.0, 1000.0, 2048.0, 1e4, 1e5, 1e6)
OFFSETS = (0.0, 1e4, 1e6, 1e8)
SWEEP_LIGHTS = 16


def errors(image, ref):
    """Error of `image` against the float64 reference `ref` (same pixels); the error fields of
    every benchmark record (bench.harness, the sweeps below).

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


def _scene(size):
    g = scenes.demo_gbuffer(*size)
    ids = np.where(g.material_id >= 0, 0, -1).astype(np.int32)
    return dict(position=g.position, normal=g.normal, camera_position=g.camera_position,
                material_id=ids)


def shininess_sweep(shader, precisions, models, size=(256, 256), lights=SWEEP_LIGHTS,
                    shininess=SHININESS):
    """Rows {precision, model, shininess, errors...} over `shininess`."""
    arrays = _scene(size)
    gbuf = pp.GBuffer(**arrays)
    L = scenes.lights(lights)
    dev = shader.upload(gbuf)
    rows = []
    for n in shininess:
        mats = [pp.Material(shininess=n, **scenes.ONE_MATERIAL)]
        for model in models:
            ref = pp.reference.shade(gbuf, mats, L, model=model,
                                     ambient_light=scenes.AMBIENT_LIGHT,
                                     background=scenes.BACKGROUND)
            for prec in precisions:
                img = shader.shade(dev, mats, L, model=model, precision=prec,
                                   ambient_light=scenes.AMBIENT_LIGHT,
                                   background=scenes.BACKGROUND)
                bound = shader.last_error_bound
                v = shader.variant(dev, mats, L, model=model, precision=prec)
                pw = ("complement" if v.high_n else
                      "squaring" if v.shininess_int is not None else "polynomial")
                rows.append(dict(precision=prec, model=model, shininess=n, pow=pw,
                                 bound=bound, **errors(img, ref)))
    return rows


@contextlib.contextmanager
def high_n_threshold(value):
    """Every mode's variants.HIGH_N_MIN set to `value` for a while (0: always the complement
    path, inf: never), to measure both paths on one scene."""
    saved = dict(pp.variants.HIGH_N_MIN)
    pp.variants.HIGH_N_MIN.update({k: value for k in saved})
    try:
        yield
    finally:
        pp.variants.HIGH_N_MIN.update(saved)


def highlight_scene(n, model, mirror_exact, count=4096, seed=0):
    """Random unit normals and per-pixel views lit by one directional light of intensity 1,
    white specular only: the view exactly in the mirror direction (Phong V = R, Blinn-Phong
    H = N) or at random angles up to 3/sqrt(n) from it, where base^n is still visible.
    Returns (GBuffer, lights, material); errors are then in units of the specular peak."""
    rng = np.random.default_rng(seed)
    L = np.array([0.3, -0.2, 0.93])
    L /= np.linalg.norm(L)
    N = rng.normal(size=(count, 3))
    N[:, 2] = np.abs(N[:, 2]) + 0.5
    N /= np.linalg.norm(N, axis=1)[:, None]
    theta = np.zeros(count) if mirror_exact else rng.uniform(0, 3, count) / np.sqrt(n)
    if model == "phong":
        mirror = 2 * (N @ L)[:, None] * N - L
        axis = np.cross(mirror, rng.normal(size=(count, 3)))
        axis /= np.linalg.norm(axis, axis=1)[:, None]
        V = mirror * np.cos(theta)[:, None] + axis * np.sin(theta)[:, None]
    else:
        axis = np.cross(N, rng.normal(size=(count, 3)))
        axis /= np.linalg.norm(axis, axis=1)[:, None]
        H = N * np.cos(theta / 2)[:, None] + axis * np.sin(theta / 2)[:, None]
        V = 2 * (H @ L)[:, None] * H - L
    keep = (N @ L > 0.1) & (np.einsum("ij,ij->i", N, V) > 0.05)
    g = pp.GBuffer(position=np.zeros((1, int(keep.sum()), 3)), normal=N[keep][None],
                   view=V[keep][None])
    mat = pp.Material(ambient=(0, 0, 0), diffuse=(0, 0, 0), specular=(1, 1, 1), shininess=n)
    return g, pp.DirectionalLights([-L], [(1, 1, 1)]), mat


def exponent_sweep(shader, precisions, models, exponents=EXPONENTS):
    """Rows {precision, model, shininess, geometry, classic, complement, bound}: the largest
    error (units of the specular peak) of both specular paths on highlight_scene, and the
    a-priori bound of the path the library chooses (variants.HIGH_N_MIN)."""
    rows = []
    for model in models:
        for geometry in ("mirror", "near"):
            for n in exponents:
                g, sun, mat = highlight_scene(n, model, geometry == "mirror")
                ref = pp.reference.shade(g, mat, sun, model=model)
                for prec in precisions:
                    err = {}
                    for path, thr in (("classic", np.inf), ("complement", 0.0)):
                        with high_n_threshold(thr):
                            img = shader.shade(g, mat, sun, model=model, precision=prec)
                        err[path] = float(np.abs(np.asarray(img, np.float64) - ref).max())
                    shader.shade(g, mat, sun, model=model, precision=prec)
                    rows.append(dict(precision=prec, model=model, shininess=n,
                                     geometry=geometry, bound=shader.last_error_bound, **err))
    return rows


def origin_sweep(shader, precisions, size=(256, 256), lights=SWEEP_LIGHTS, offsets=OFFSETS,
                 model="blinn-phong", shininess=32.0):
    """Rows {precision, offset, origin, errors...}: the scene moved by `offset` along
    (1, 1, 1) / sqrt(3), shaded camera-relative ("camera") and in world coordinates ("world")."""
    arrays = _scene(size)
    mats = [pp.Material(shininess=shininess, **scenes.ONE_MATERIAL)]
    L = scenes.lights(lights)
    ref = pp.reference.shade(pp.GBuffer(**arrays), mats, L, model=model,
                             ambient_light=scenes.AMBIENT_LIGHT, background=scenes.BACKGROUND)
    rows = []
    for offset in offsets:
        shift = np.full(3, offset / np.sqrt(3.0))
        moved = dict(arrays, position=arrays["position"] + shift,
                     camera_position=arrays["camera_position"] + shift)
        gbuf = pp.GBuffer(**moved)
        lights_moved = pp.PointLights(L.position + shift, L.intensity)
        for label, origin in (("camera", None), ("world", (0.0, 0.0, 0.0))):
            dev = shader.upload(gbuf, origin=origin)
            for prec in precisions:
                img = shader.shade(dev, mats, lights_moved, model=model, precision=prec,
                                   ambient_light=scenes.AMBIENT_LIGHT,
                                   background=scenes.BACKGROUND)
                rows.append(dict(precision=prec, offset=offset, origin=label,
                                 **errors(img, ref)))
    return rows


def run(shader, precisions, models, quick=False, exponents=True):
    size = (128, 128) if quick else (256, 256)
    return dict(size=f"{size[0]}x{size[1]}", lights=SWEEP_LIGHTS,
                shininess=shininess_sweep(shader, precisions, models, size),
                origin=origin_sweep(shader, precisions, size),
                exponents=exponent_sweep(shader, precisions, models) if exponents else [])


def report(acc):
    """Two text tables of run()'s result."""
    rows = [[r["precision"], r["model"], fmt(r["shininess"], "g"), r["pow"],
             fmt(r["max_abs"], ".2e"), fmt(r.get("bound"), ".2e"), fmt(r["mean_abs"], ".2e"),
             fmt(r["max_rel"], ".2e"), r["max_levels8"]] for r in acc["shininess"]]
    out = [f"Error against the float64 reference over shininess ({acc['size']}, "
           f"{acc['lights']} point lights, one material); bound: the a-priori bound "
           "(pyphongcl/precision.py) that precision='auto' uses",
           format_table(["mode", "model", "n", "pow", "max abs", "bound", "mean abs",
                         "max rel", "max 8-bit"], rows, right=[i >= 4 for i in range(9)])]
    if acc.get("exponents"):
        rows = [[r["precision"], r["model"], r["geometry"], fmt(r["shininess"], "g"),
                 fmt(r["classic"], ".2e"), fmt(r["complement"], ".2e"), fmt(r["bound"], ".2e")]
                for r in acc["exponents"]]
        out += ["", "High exponents: largest error (units of the specular peak) of the classic "
                "base and of the complement (HIGH_N) on mirror-exact and near-mirror random "
                f"geometry; the library takes the complement above n = "
                f"{pp.variants.HIGH_N_MIN['float32']:g}; bound: of the path it takes",
                format_table(["mode", "model", "geometry", "n", "classic", "complement",
                              "bound"], rows, right=[i >= 3 for i in range(7)])]
    rows = [[r["precision"], fmt(r["offset"], "g"), r["origin"], fmt(r["max_abs"], ".2e"),
             fmt(r["max_rel"], ".2e"), r["max_levels8"]] for r in acc["origin"]]
    out += ["", "Scene translated far from the world origin (Blinn-Phong n=32): error against "
            "the untranslated reference; camera = default origin (camera-relative), world = "
            "origin=(0, 0, 0)",
            format_table(["mode", "offset", "origin", "max abs", "max rel", "max 8-bit"], rows,
                         right=[i >= 3 for i in range(6)])]
    return "\n".join(out)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m bench.accuracy", description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="128x128 instead of 256x256")
    p.add_argument("--device", default=None, help="PYPHONGCL_DEVICE syntax")
    p.add_argument("--plot", default=None, metavar="PNG",
                   help="also plot measured error and the a-priori bound over n per mode")
    p.add_argument("--trade", action="store_true",
                   help="the speed/accuracy trade per mode on three scenes (bench/trade.py)")
    p.add_argument("--write", default=None, metavar="DIR",
                   help="with --trade: write precision_table.md and precision_trade.png there")
    p.add_argument("--machine", default="this machine",
                   help="with --write: the machine named in the generated table")
    args = p.parse_args(argv)
    shader = pp.Shader(args.device)
    if args.trade:
        from . import trade

        rows = trade.run(shader)
        print(trade.table(rows))
        if args.write:
            trade.write(rows, args.write, "python -m bench.accuracy --trade --write "
                        + args.write, args.machine)
        return 0
    precisions = [m for m in pp.PRECISIONS if m != "float64" or shader.has_fp64]
    acc = run(shader, precisions, ("phong", "blinn-phong"), quick=args.quick)
    print(report(acc))
    if args.plot:
        from .plot import plot_accuracy
        plot_accuracy(acc, args.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
