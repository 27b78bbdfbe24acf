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
    # OpenCL's "inhibit all warnings": PoCL's clang otherwise prints "N warnings generated."
    # straight to fd 2 and pyopencl warns about the non-empty log (pyphongcl/_cl.py adds it
    # unless compiler output is asked for)
    "no_warnings": "-w",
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

#: the visibility rasteriser's constants (kernels/raster/visibility.cl): triangles whose pixel
#: box holds at most RASTER_SMALL_AREA pixels are rasterised by the work-item that set them up;
#: larger ones are binned into RASTER_TILE x RASTER_TILE pixel tiles.
RASTER_SMALL_AREA = 256
RASTER_TILE = 8
#: pixels per work-item of the rasteriser's planar resolve (a divisor of layout.PLANE_PAD)
RASTER_RESOLVE_BLOCK = 16


@dataclasses.dataclass(frozen=True)
class ProgramSpec:
    """One OpenCL program: `source` (a kernels/ file name, or a label when `text` is given),
    `defines` ((NAME, value) pairs: value None gives -DNAME, an int or str -DNAME=value),
    `precision` (the mode whose PRECISION_FLAGS apply; None: none), `flags` (more CL_FLAGS
    names), `text` (the source itself, for probes that are not kernels/ files) and `doubles`
    (the source computes in double whatever its defines: it needs cl_khr_fp64)."""

    source: str
    defines: tuple = ()
    precision: str | None = None
    flags: tuple = ()
    text: str | None = None
    doubles: bool = False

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

    def build_options(self, quiet=False, cache_tag=None):
        """The program's build options: the mode's pinned flags, the extra flags, then the
        defines in order. quiet adds CL_FLAGS["no_warnings"]; cache_tag adds
        -DPYPHONGCL_CACHE_TAG=cache_tag (the on-disk cache's tag, pyphongcl/cache.py). Both
        change no code: pyphongcl/_cl.py adds them to every build."""
        opts = _options(self)
        if quiet:
            opts += (CL_FLAGS["no_warnings"],)
        if cache_tag is not None:
            opts += (f"-DPYPHONGCL_CACHE_TAG={cache_tag}",)
        return opts

    @property
    def uses_fp64(self):
        """Whether the program needs cl_khr_fp64 (it computes or stores doubles)."""
        return self.doubles or self.precision == "float64" or any(
            name in _FP64_DEFINES and value != 0 for name, value in self.defines)


#: defines that make a program use doubles (set, or set to a non-zero value)
_FP64_DEFINES = ("PRECISION_FLOAT64", "INPUT_FLOAT64")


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


def gbuffer(input="float32", output="float32", source="gbuffer.cl"):
    """kernels/gbuffer.cl (planarise, ids, scale, checks) reading `input` ("float32" or
    "float64") and writing `output` planes; source "gbuffer16.cl": its planarize16 (the CPU
    devices' planarize, 16 pixels a work-item) for the same types."""
    for what, v in (("input", input), ("output", output)):
        if v not in ("float32", "float64"):
            raise ValueError(f"{what}: expected 'float32' or 'float64', got {v!r}")
    if source not in ("gbuffer.cl", "gbuffer16.cl"):
        raise ValueError(f"source: expected 'gbuffer.cl' or 'gbuffer16.cl', got {source!r}")
    defines = (("INPUT_FLOAT64", None),) if input == "float64" else ()
    return ProgramSpec(source, defines + _real_defines(output))


def raster(key64=True, coverage=False, pass_=None):
    """kernels/raster/visibility.cl: 64-bit keys (one pass) or the 32-bit fallback's pass 1
    or 2; coverage: also count fragments (overdraw)."""
    if key64 and pass_ is not None:
        raise ValueError("pass_: only for the 32-bit path (key64=False)")
    if not key64 and pass_ not in (1, 2):
        raise ValueError(f"pass_: expected 1 or 2 with key64=False, got {pass_!r}")
    defines = (("KEY64", int(bool(key64))), ("COUNT_COVERAGE", int(bool(coverage))),
               ("SMALL_AREA", RASTER_SMALL_AREA), ("TILE", RASTER_TILE),
               ("RESOLVE_BLOCK", RASTER_RESOLVE_BLOCK))
    if pass_ is not None:
        defines += (("PASS", int(pass_)),)
    return ProgramSpec("raster/visibility.cl", defines)


def raster_convert():
    """kernels/raster/convert.cl: the scene's float64 corners to float32 camera-relative ones
    and float32 planes widened to float64 (built only where the device has cl_khr_fp64)."""
    return ProgramSpec("raster/convert.cl", doubles=True)


def shadow_depth(gpu=False):
    """kernels/raster/shadow_depth.cl, the shadow maps' depth-only rasteriser; gpu: its
    raster kernel as one work-item per texel (else one per tile)."""
    return ProgramSpec("raster/shadow_depth.cl", (("SHADOW_GPU", int(bool(gpu))),))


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
