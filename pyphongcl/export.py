"""Write the kernels out as self-contained OpenCL C files, one per representative variant.

    python -m pyphongcl.export --out DIR [--only SUBSTRING]

For offline compilers and for filing driver bugs: each NAME.cl is a kernel source with its
local `#include "..."` files inlined (pyphongcl._cl.load_source, exactly the text the package
builds), and NAME.opts holds its build options on one line, so that

    clang -x cl -cl-std=CL1.2 ... $(cat NAME.opts) NAME.cl

reproduces the build. What is written:

- phong.cl (`shade_*`): every canonical variant of model x precision x materials x lights, with
  materials in {constant (one material, integer exponent: repeated squaring), table (material
  table by id, background, energy conserving), pixel (per-pixel ka/kd/ks/n planes, per-pixel
  ambient light and view, energy conserving: polynomial pow), highn (per-pixel exponents
  above variants.HIGH_N_MIN: the specular complement; and the zero-view test)} and lights in {point,
  directional, ranged (linear + inverse-square falloff, brute force), tiled (the same over
  per-tile lists), spot (spot lights with both falloffs, tiled)}. Options from
  pyphongcl/variants.py (`Variant(...).canonical().build_options()`), nothing added.
- cull.cl (`cull_float32`, `cull_float64`), gbuffer.cl (`gbuffer_float_float` and the
  double variants, as pyphongcl/passes/upload.py builds them), raster.cl (`raster_key64`,
  `raster_key32_pass1`, `raster_key32_pass2`, with pyphongcl/passes/raster.py's constants).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import _cl
from .passes.upload import gbuffer_options
from .variants import MODELS, PRECISIONS, SRC_PIXEL, SRC_TABLE, Variant

#: material set-ups: Variant fields
MATERIALS = {
    "constant": dict(shininess_int=32),
    "table": dict(ka_src=SRC_TABLE, kd_src=SRC_TABLE, ks_src=SRC_TABLE, n_src=SRC_TABLE,
                  has_background=True, energy_conserving=True),
    "pixel": dict(ka_src=SRC_PIXEL, kd_src=SRC_PIXEL, ks_src=SRC_PIXEL, n_src=SRC_PIXEL,
                  pixel_planes=15, ambient_per_pixel=True, view_per_pixel=True,
                  energy_conserving=True),
    # per-pixel exponents above HIGH_N_MIN (the specular complement) and zero view vectors
    "highn": dict(n_src=SRC_PIXEL, pixel_planes=8, high_n=True, view_zero=True),
}
#: light set-ups: Variant fields
LIGHTS = {
    "point": dict(has_point=True),
    "directional": dict(has_directional=True),
    "ranged": dict(has_ranged=True, range_linear=True, range_invsq=True),
    "tiled": dict(has_ranged=True, range_linear=True, range_invsq=True, tiled=True),
    "spot": dict(has_ranged=True, range_linear=True, range_invsq=True, has_spot=True,
                 tiled=True),
}


def _raster_options():
    from .passes.raster import SMALL_AREA, TILE
    base = ("-DCOUNT_COVERAGE=0", f"-DSMALL_AREA={SMALL_AREA}", f"-DTILE={TILE}")
    return {"raster_key64": ("-DKEY64=1",) + base,
            "raster_key32_pass1": ("-DKEY64=0",) + base + ("-DPASS=1",),
            "raster_key32_pass2": ("-DKEY64=0",) + base + ("-DPASS=2",)}


def shade_variants(target="cpu"):
    """{name: canonical Variant} of phong.cl for `target`, names `shade_<model>_<precision>_
    <materials>_<lights>` (model blinn-phong written blinn_phong)."""
    out = {}
    for model in MODELS:
        for precision in PRECISIONS:
            for mat, mat_fields in MATERIALS.items():
                for lights, light_fields in LIGHTS.items():
                    name = f"shade_{model.replace('-', '_')}_{precision}_{mat}_{lights}"
                    # the gpu target's tiled frames build their lists in local memory
                    local = target == "gpu" and light_fields.get("tiled", False)
                    out[name] = Variant(precision=precision, model=model, target=target,
                                        tile_local=local, **mat_fields,
                                        **light_fields).canonical()
    return out


def entries(target="cpu"):
    """[(name, kernel file, build options, precision)] of everything `target` builds;
    precision is "float64" for builds that use doubles, else "float32"."""
    rows = [(name, "phong.cl", v.build_options(), v.precision)
            for name, v in shade_variants(target).items()]
    if target == "cpu":   # the gpu target culls inside its tiled shading kernel
        rows += [("cull_float32", "cull.cl", (), "float32"),
                 ("cull_float64", "cull.cl", ("-DPRECISION_FLOAT64",), "float64")]
    for in_t, out_t in (("float", "float"), ("double", "float"), ("float", "double"),
                        ("double", "double")):
        fp64 = "double" in (in_t, out_t)
        rows.append((f"gbuffer_{in_t}_{out_t}", "gbuffer.cl",
                     gbuffer_options(in_t == "double", out_t == "double"),
                     "float64" if fp64 else "float32"))
    rows += [(name, "raster.cl", opts, "float32") for name, opts in _raster_options().items()]
    names = [r[0] for r in rows]
    assert len(set(names)) == len(names), "export names must be unique"
    return rows


def write(out_dir, only=None, target="cpu"):
    """Write NAME.cl and NAME.opts for every entry of `target` (or those whose name contains
    `only`) into out_dir; returns the list of names written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sources, written = {}, []
    for name, fname, opts, _ in entries(target):
        if only and only not in name:
            continue
        if fname not in sources:
            sources[fname] = _cl.load_source(fname)
        header = (f"/* pyphongcl kernel export: kernels/{fname}, headers inlined.\n"
                  f" * build options: {' '.join(opts)} */\n")
        (out_dir / f"{name}.cl").write_text(header + sources[fname])
        (out_dir / f"{name}.opts").write_text(" ".join(opts) + "\n")
        written.append(name)
    return written


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m pyphongcl.export",
                                     description="Write every representative kernel variant "
                                     "as a self-contained NAME.cl with its build options in "
                                     "NAME.opts.")
    parser.add_argument("--out", required=True, help="output directory (created if missing)")
    parser.add_argument("--only", default=None, help="only names containing this substring")
    parser.add_argument("--target", choices=("cpu", "gpu"), default="cpu",
                        help="the kernels' shape (pyphongcl.device; default cpu)")
    args = parser.parse_args(argv)
    names = write(args.out, args.only, args.target)
    print(f"wrote {len(names)} kernels (.cl + .opts) to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
