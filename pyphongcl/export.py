"""Write the kernels out as self-contained OpenCL C files: exactly variants.all_specs's list.

    python -m pyphongcl.export --out DIR [--only SUBSTRING] [--target cpu|gpu]
    pyphongcl kernels --out DIR [--only SUBSTRING] [--target cpu|gpu]

For offline compilers and for filing driver bugs: each NAME.cl is a kernel source with its
local `#include "..."` files inlined (pyphongcl._cl.load_source, exactly the text the package
builds), and NAME.opts holds its build options on one line, so that

    clang -x cl -cl-std=CL1.2 ... $(cat NAME.opts) NAME.cl

reproduces the build. What is written is `variants.all_specs(target)`: the representative shading
variants (pyphongcl.variants.representative_variants: model x precision x MATERIALS x
LIGHTS), the output encoder, culling, the G-buffer upload, the visibility rasteriser's paths
and the shadow-depth pass; CI's register check and tests/test_export.py iterate the same list.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import _cl
from .variants import LIGHTS, MATERIALS, all_specs, representative_variants

__all__ = ["LIGHTS", "MATERIALS", "entries", "main", "shade_variants", "write"]


def shade_variants(target="cpu"):
    """{name: canonical Variant} of phong.cl for `target` (variants.representative_variants)."""
    return representative_variants(target)


def entries(target="cpu"):
    """[(name, kernel file, build options, precision)] of everything `target` builds
    (variants.all_specs); precision is "float64" for builds that use doubles, else "float32"."""
    return [(name, s.source, s.build_options(), "float64" if s.uses_fp64 else "float32")
            for name, s in all_specs(target)]


def write(out_dir, only=None, target="cpu"):
    """Write NAME.cl and NAME.opts for every entry of `target` (or those whose name contains
    `only`) into out_dir; returns the list of names written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, s in all_specs(target):
        if only and only not in name:
            continue
        opts = s.build_options()
        text = _cl.load_source(s.source) if s.text is None else s.text
        header = (f"/* pyphongcl kernel export: kernels/{s.source}, headers inlined.\n"
                  f" * build options: {' '.join(opts)} */\n")
        (out_dir / f"{name}.cl").write_text(header + text)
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
