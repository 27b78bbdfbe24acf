"""An experiment's kernel tree: the cpu target's float32/fast shading kernels with 8 pixels per
work-item (float8: one AVX2 ymm register per value) instead of 16 (float16: two).

    python -m bench.lanes8 OUT [--from KERNELS]
    python -m bench.ab --a WORKTREE --b OUT --b-lanes 8 --cases ...

Copies KERNELS (default: the checkout's kernels/) to OUT and edits the copy: kernels/real.h
makes float LANES 8 (realv float8, intv int8, uintv uint8) for the shading kernels (cull.cl,
REAL_VECTORS, keeps 16: its host sizes are fixed), kernels/common.h loads and stores float8
and takes the one-register AVX forms of ANY (movmsk of one ymm) and of the rsqrt seed (one
vrsqrtps), kernels/shadow.h gathers one ymm. Every other LANES == 8 branch (double8) already
fits float8. Each edit must find its text: a kernel tree that has moved on raises instead of
giving a half-edited tree (a host/kernel lane mismatch reads past the planes). The host side
is bench.ab's --b-lanes 8 (it checks the tree's LANES before timing).
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

EDITS = {
    "real.h": [
        ("#elif defined(PRECISION_FLOAT64)\n#define LANES 8\n#else\n#define LANES 16\n#endif",
         "#elif defined(PRECISION_FLOAT64) || !defined(REAL_VECTORS)\n#define LANES 8\n"
         "#else\n#define LANES 16\n#endif"),
        ("#else\ntypedef float16 realv;",
         "#elif LANES == 8\ntypedef float8 realv;\ntypedef int8 intv;\ntypedef uint8 uintv;\n"
         "#define AS_REALV(x) as_float8(x)\n#define AS_INTV(x) as_int8(x)\n"
         "#define AS_UINTV(x) as_uint8(x)\n#else\ntypedef float16 realv;"),
    ],
    "common.h": [
        ("#else\n#define VLOAD(ptr, g) (((__global const float16 *)(ptr))[g])\n"
         "#define VSTORE(ptr, g, v) (((__global float16 *)(ptr))[g] = (v))",
         "#elif LANES == 8\n#define VLOAD(ptr, g) (((__global const float8 *)(ptr))[g])\n"
         "#define VSTORE(ptr, g, v) (((__global float8 *)(ptr))[g] = (v))\n"
         "#define INT_MASK(m) (m)\n"
         "#else\n#define VLOAD(ptr, g) (((__global const float16 *)(ptr))[g])\n"
         "#define VSTORE(ptr, g, v) (((__global float16 *)(ptr))[g] = (v))"),
        ("#if defined(__AVX__) && LANES == 16\n",
         "#if defined(__AVX__) && LANES == 8 && !defined(PRECISION_FLOAT64)\n"
         "#define ANY(m) (__builtin_ia32_movmskps256(as_float8(m)) != 0)\n"
         "#elif LANES == 8 && !defined(PRECISION_FLOAT64)\n"
         "static inline int any_lane(int8 m) {\n    const int4 b = m.lo | m.hi;\n"
         "    const int2 c = b.lo | b.hi;\n    return (c.x | c.y) < 0;\n}\n"
         "#define ANY(m) any_lane(m)\n"
         "#elif defined(__AVX__) && LANES == 16\n"),
        ("#elif defined(__AVX__) && LANES == 16 && !defined(PRECISION_FLOAT64) && "
         "!defined(PYPHONGCL_PORTABLE)\n#define RSQRT_SEED(x) ((realv)(__builtin_ia32_rsqrtps256("
         "(x).lo), __builtin_ia32_rsqrtps256((x).hi)))",
         "#elif defined(__AVX__) && (LANES == 16 || LANES == 8) && "
         "!defined(PRECISION_FLOAT64) && "
         "!defined(PYPHONGCL_PORTABLE)\n#if LANES == 8\n#define RSQRT_SEED(x) "
         "(__builtin_ia32_rsqrtps256(x))\n#else\n#define RSQRT_SEED(x) ((realv)("
         "__builtin_ia32_rsqrtps256((x).lo), __builtin_ia32_rsqrtps256((x).hi)))\n#endif"),
    ],
    "shadow.h": [
        ("#if defined(__AVX2__) && LANES == 16 && !defined(PRECISION_FLOAT64)\n",
         "#if defined(__AVX2__) && LANES == 8 && !defined(PRECISION_FLOAT64)\n"
         "static inline realv shadow_gather(__global const float *t, intv at) {\n"
         "    return __builtin_ia32_gatherd_ps256((float8)(0.0f), t, at, as_float8((int8)(-1)),"
         " 4);\n"
         "}\n#elif defined(__AVX2__) && LANES == 16 && !defined(PRECISION_FLOAT64)\n"),
    ],
}


def make_tree(out, source=None):
    """Write the float-LANES-8 copy of kernel folder `source` (default kernels/) to `out`."""
    source, out = Path(source or ROOT / "kernels"), Path(out)
    if out.exists():
        shutil.rmtree(out)
    shutil.copytree(source, out)
    for name, edits in EDITS.items():
        path = out / name
        text = path.read_text()
        for old, new in edits:
            if text.count(old) != 1:
                raise RuntimeError(f"{path}: the text to edit is not there once: {old[:60]!r}")
            text = text.replace(old, new)
        path.write_text(text)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m bench.lanes8", description=__doc__.split("\n")[0])
    ap.add_argument("out")
    ap.add_argument("--from", dest="source", help="kernel folder to copy (default kernels/)")
    args = ap.parse_args(argv)
    print(make_tree(args.out, args.source))


if __name__ == "__main__":
    main()
