"""The kernel specification: every OpenCL program pyphongcl builds, described as data.

    spec = culling("float64")                  # a ProgramSpec: kernels/cull.cl in doubles
    spec.build_options()                       # ('-DPRECISION_FLOAT64',)
    _cl.kernel(context, spec, "tile_bounds")   # built once per (context, spec)
    for name, spec in variants.all_specs("gpu"): ...   # what export, checks and tests build

A ProgramSpec is a kernels/ source file, its defines as typed (NAME, value) pairs and the
precision mode whose pinned options apply. `ProgramSpec.build_options` is the only place in
pyphongcl where a `-D` or `-cl-` option string is formed (tests/test_spec.py fails if another
module forms one). The shading kernel's variants are `pyphongcl.variants.Variant`, which
turns its fields into a ProgramSpec with `Variant.spec()`; every other program has a
constructor here. `pyphongcl.variants.all_specs(target)` enumerates the representative
programs of a kernel shape: `pyphongcl kernels --out DIR` writes exactly that list, CI's
register check compiles it for GPUs, and tests/test_export.py builds it on the device.
"""

from __future__ import annotations

import dataclasses

#: OpenCL build flags by name (the only `-cl-` strings in pyphongcl).
CL_FLAGS = {
    # PoCL sets flush-to-zero only with it; without it, (R.V)^n underflowing into subnormals
    # makes the light loop ~4x slower. float32 therefore flushes single-precision subnormals
    # (results below 1.2e-38) to zero.
    "denorms_are_zero": "-cl-denorms-are-zero",
    # lets a*b+c contract to one FMA (one rounding instead of two)
    "mad_enable": "-cl-mad-enable",
    # OpenCL otherwise allows 2.5 ulp division and 3 ulp sqrt; float32's error bound assumes
    # correctly rounded ones (added where CL_DEVICE_SINGLE_FP_CONFIG offers it)
    "correct_div_sqrt": "-cl-fp32-correctly-rounded-divide-sqrt",
}

#: The flags each precision mode pins, here and only here. Never -cl-fast-relaxed-math or
#: -cl-unsafe-math-optimizations: the kernels' int<->float magic-number tricks rely on
#: (y + C) - C not being reassociated, and NaN masking on comparisons needs IEEE NaN semantics
#: (-cl-finite-math-only would break it).
PRECISION_FLAGS = {
    "float64": (),
    "float32": ("denorms_are_zero",),
    "fast": ("denorms_are_zero", "mad_enable"),
}
PRECISIONS = tuple(PRECISION_FLAGS)
#: the option strings of each mode (PRECISION_FLAGS as build options)
PRECISION_OPTIONS = {p: tuple(CL_FLAGS[f] for f in flags) for p, flags in PRECISION_FLAGS.items()}
TARGETS = ("cpu", "gpu")

#: the visibility rasteriser's constants (kernels/raster.cl): triangles whose pixel box holds at
#: most SMALL_AREA pixels are rasterised by the work-item that set them up; larger ones are
#: binned into TILE x TILE pixel tiles.
RASTER_SMALL_AREA = 256
RASTER_TILE = 8
#: the shadow-depth rasteriser's (the same kernels' depth-only form)
SHADOW_SMALL_AREA = 256
SHADOW_TILE = 8


@dataclasses.dataclass(frozen=True)
class ProgramSpec:
    """One OpenCL program: `source` (a kernels/ file name, or a label when `text` is given),
    `defines` ((NAME, value) pairs: value None gives -DNAME, an int or str -DNAME=value),
    `precision` (the mode whose PRECISION_FLAGS apply; None: none), `flags` (more CL_FLAGS
    names) and `text` (the source itself, for probes that are not kernels/ files)."""

    source: str
    defines: tuple = ()
    precision: str | None = None
    flags: tuple = ()
    text: str | None = None

    def __post_init__(self):
        if self.precision is not None and self.precision not in PRECISION_FLAGS:
            raise ValueError(f"precision: expected one of {PRECISIONS} or None, got "
                             f"{self.precision!r}")
        for f in self.flags:
            if f not in CL_FLAGS:
                raise ValueError(f"flags: unknown flag {f!r}; known: {tuple(CL_FLAGS)}")
        for d in self.defines:
            if not (isinstance(d, tuple) and len(d) == 2 and isinstance(d[0], str)
                    and d[0].isidentifier() and (d[1] is None or isinstance(d[1], (int, str)))):
                raise ValueError(f"defines: expected (NAME, None | int | str) pairs, got {d!r}")

    def build_options(self):
        """The program's build options: the mode's pinned flags, the extra flags, then the
        defines in order."""
        return _options(self)

    @property
    def uses_fp64(self):
        """Whether the program needs cl_khr_fp64 (it computes or stores doubles)."""
        return self.precision == "float64" or any(
            name in _FP64_DEFINES and value != 0 for name, value in self.defines)


#: defines that make a program use doubles (set, or set to a non-zero value)
_FP64_DEFINES = ("PRECISION_FLOAT64", "INPUT_FLOAT64", "HAS_FP64")


def _options(spec):
    opts = [] if spec.precision is None else [CL_FLAGS[f] for f in PRECISION_FLAGS[spec.precision]]
    opts += [CL_FLAGS[f] for f in spec.flags if CL_FLAGS[f] not in opts]
    for name, value in spec.defines:
        opts.append(f"-D{name}" if value is None else f"-D{name}={value}")
    return tuple(opts)


def options(precision=None, **defines):
    """Build options of a program that is not a kernels/ file (bench probes): the mode's
    pinned flags then -DNAME=value per keyword (value None: -DNAME)."""
    return ProgramSpec("<options>", tuple(defines.items()), precision).build_options()


def _real_defines(precision):
    """The precision vocabulary's one define (kernels/real.h): float64 programs only."""
    return (("PRECISION_FLOAT64", None),) if precision == "float64" else ()


# -- the programs other than shading ----------------------------------------------------------
def culling(precision="float32"):
    """kernels/cull.cl (tile bounds and light lists) in `precision`'s real type."""
    return ProgramSpec("cull.cl", _real_defines(precision))


def gbuffer(input="float32", output="float32"):
    """kernels/gbuffer.cl (planarise, ids, scale, checks) reading `input` ("float32" or
    "float64") and writing `output` planes."""
    for what, v in (("input", input), ("output", output)):
        if v not in ("float32", "float64"):
            raise ValueError(f"{what}: expected 'float32' or 'float64', got {v!r}")
    defines = (("INPUT_FLOAT64", None),) if input == "float64" else ()
    return ProgramSpec("gbuffer.cl", defines + _real_defines(output))


def raster(key64=True, coverage=False, fp64=True, pass_=None):
    """kernels/raster.cl's visibility pass: 64-bit keys (one pass) or the 32-bit fallback's
    pass 1 or 2; coverage: also count fragments; fp64: the device has doubles (the double
    kernels raster_widen / raster_corners exist)."""
    if key64 and pass_ is not None:
        raise ValueError("pass_: only for the 32-bit path (key64=False)")
    if not key64 and pass_ not in (1, 2):
        raise ValueError(f"pass_: expected 1 or 2 with key64=False, got {pass_!r}")
    defines = (("KEY64", int(bool(key64))), ("COUNT_COVERAGE", int(bool(coverage))),
               ("SMALL_AREA", RASTER_SMALL_AREA), ("TILE", RASTER_TILE),
               ("HAS_FP64", int(bool(fp64))))
    if pass_ is not None:
        defines += (("PASS", int(pass_)),)
    return ProgramSpec("raster.cl", defines)


def shadow_depth(fp64=True, gpu=False):
    """kernels/raster.cl's shadow-depth pass; gpu: a work-group of one work-item per texel."""
    return ProgramSpec("raster.cl", (
        ("SHADOW_DEPTH", 1), ("KEY64", 0), ("COUNT_COVERAGE", 0),
        ("SMALL_AREA", SHADOW_SMALL_AREA), ("TILE", SHADOW_TILE), ("HAS_FP64", int(bool(fp64))),
        ("SHADOW_GPU", int(bool(gpu)))))


def bound_reduce():
    """kernels/bound.cl: the per-tile and frame maxima of the error-bound plane."""
    return ProgramSpec("bound.cl")


#: the rsqrt probe's kernel, appended to kernels/common.h (precision.rsqrt_kind)
_RSQRT_PROBE = "\n__kernel void kind(__global int *out) { out[0] = RSQRT_KIND; }\n"


def rsqrt_probe(precision, target="cpu"):
    """A one-work-item kernel `kind` that writes kernels/common.h's RSQRT_KIND for `precision`
    and `target` (which reciprocal square root the light loop uses on the device)."""
    from . import _cl

    defines = (("PRECISION_" + precision.upper(), None),)
    if target == "gpu":
        defines += (("TARGET_GPU", None),)
    if target not in TARGETS:
        raise ValueError(f"target: expected one of {TARGETS}, got {target!r}")
    return ProgramSpec("common.h", defines, precision,
                       text=_cl.load_source("common.h") + _RSQRT_PROBE)
