"""Scene features -> a canonical kernel variant -> OpenCL build options. The one place for both.

A `Variant` is a small frozen set of feature flags. `Variant.canonical()` drops what cannot
matter (e.g. the exponent source when nothing is specular), so that equivalent scenes share one
compiled program; `build_options()` turns it into `-D` defines plus the precision mode's pinned
options from PRECISION_OPTIONS. Nothing else in pyphongcl adds build options.
"""

from __future__ import annotations

import dataclasses
import functools

from .layout import SRC_CONST, SRC_PIXEL, SRC_TABLE  # where a material channel comes from

#: Build options per precision mode, pinned here and only here.
#: -cl-denorms-are-zero: PoCL sets flush-to-zero only with it; without it, (R.V)^n underflowing
#:   into subnormals makes the light loop ~4x slower. float32 therefore flushes single-precision
#:   subnormals (results below 1.2e-38) to zero; documented in the README.
#: -cl-mad-enable (fast): lets a*b+c contract to one FMA (one rounding instead of two).
#: Never -cl-fast-relaxed-math / -cl-unsafe-math-optimizations: the kernels' int<->float
#:   magic-number tricks rely on (y + C) - C not being reassociated, and NaN masking on
#:   comparisons needs IEEE NaN semantics (-cl-finite-math-only would break it).
PRECISION_OPTIONS = {
    "float64": (),
    "float32": ("-cl-denorms-are-zero",),
    "fast": ("-cl-denorms-are-zero", "-cl-mad-enable"),
}
PRECISIONS = tuple(PRECISION_OPTIONS)
MODELS = ("phong", "blinn-phong")
#: image formats the shading kernel stores (kernels/output.h): -D define of each ("float": none)
OUTPUT_DEFINES = {"float": None, "half": "-DOUTPUT_HALF", "srgb8": "-DOUTPUT_SRGB8",
                  "linear8": "-DOUTPUT_LINEAR8"}
OUTPUTS = tuple(OUTPUT_DEFINES)
#: -cl-fp32-correctly-rounded-divide-sqrt: added to float32 builds where the device offers it
#:   (CL_DEVICE_SINGLE_FP_CONFIG): OpenCL otherwise allows 2.5 ulp division and 3 ulp sqrt,
#:   and float32's error bound assumes correctly rounded ones (README "Precision modes").
CORRECT_DIV_SQRT_OPTION = "-cl-fp32-correctly-rounded-divide-sqrt"
#: kernel shapes (pyphongcl/device.py target_for): -D define and pixels per work-item
TARGET_DEFINES = {"cpu": None, "gpu": "-DTARGET_GPU"}

#: largest exponent compiled as repeated squaring (13 bits, kernels/phong.cl spec_pow)
MAX_INT_SHININESS = 4096
#: exponents above which a variant computes the specular complement 1 - R.V (1 - N.H) without
#: cancellation (HIGH_N, kernels/phong.cl spec_complement). The classic base's error grows as
#: n * eps: measured (python -m bench.accuracy, exponent sweep, near-mirror random geometry)
#: 2.6e-6 * n in float32 Blinn-Phong and 4.9e-6 * n in fast (the portable rsqrt), i.e. a
#: quarter of an 8-bit level near n = 200 .. 380; 5e-15 * n in float64. Below the threshold
#: the classic base keeps integer exponents on repeated squaring (cheaper than any pow).
HIGH_N_MIN = {"float64": 1000.0, "float32": 256.0, "fast": 256.0}


@dataclasses.dataclass(frozen=True)
class Variant:
    precision: str = "float32"
    model: str = "phong"
    target: str = "cpu"                 # "cpu": LANES pixels per work-item; "gpu": one
    #: the device rounds float32 division and sqrt correctly when asked (float32 mode only)
    correct_div_sqrt: bool = False
    has_point: bool = False
    has_directional: bool = False
    has_diffuse: bool = True
    has_specular: bool = True
    ka_src: int = SRC_CONST
    kd_src: int = SRC_CONST
    ks_src: int = SRC_CONST
    n_src: int = SRC_CONST
    shininess_int: int | None = None    # compile-time integer exponent (repeated squaring)
    ambient_per_pixel: bool = False
    has_background: bool = False
    view_per_pixel: bool = False
    energy_conserving: bool = False
    light_block: int = 256              # blocked summation over lights; 0 = one long sum
    has_ranged: bool = False            # ranged point / spot lights (their own loop)
    range_linear: bool = False          # some ranged light has falloff "linear"
    range_invsq: bool = False           # some ranged light has falloff "inverse-square"
    has_spot: bool = False              # some ranged light is a spot light
    tiled: bool = False                 # ranged loop over per-tile light lists (culling)
    #: gpu target, tiled: one work-group per tile builds its list in local memory
    tile_local: bool = False
    #: which channels the G-buffer packs as per-pixel planes (bits: 1 ka, 2 kd, 4 ks, 8 n):
    #: the planes' layout, independent of which channels this variant reads
    pixel_planes: int = 0
    #: the specular complement without cancellation (exponents above HIGH_N_MIN)
    high_n: bool = False
    #: some valid pixel may have a zero view vector (no specular there; upload's check)
    view_zero: bool = False
    #: shadowed lights (pyphongcl/shadows.py): their own loop with shadow-map visibility
    #: (kernels/shadow.h); without them the kernel is the one it was before shadows
    has_shadows: bool = False
    #: the image format the kernel stores (OUTPUTS): "float" (real), "half", "srgb8", "linear8"
    output: str = "float"

    def canonical(self):
        """The equivalent variant with every flag that cannot change the result normalised
        (memoised: a frame asks for its variant's canonical form and build options)."""
        return _canonical(self)

    def _canonical(self):
        if self.precision not in PRECISION_OPTIONS:
            raise ValueError(f"precision: expected one of {PRECISIONS}, got {self.precision!r}")
        if self.model not in MODELS:
            raise ValueError(f"model: expected one of {MODELS}, got {self.model!r}")
        if self.target not in TARGET_DEFINES:
            raise ValueError(f"target: expected one of {tuple(TARGET_DEFINES)}, got "
                             f"{self.target!r}")
        if self.output not in OUTPUT_DEFINES:
            raise ValueError(f"output: expected one of {OUTPUTS}, got {self.output!r}")
        v = self
        if v.precision != "float32":
            v = dataclasses.replace(v, correct_div_sqrt=False)
        if not v.has_ranged:
            v = dataclasses.replace(v, range_linear=False, range_invsq=False, has_spot=False,
                                    tiled=False)
        if not (v.tiled and v.target == "gpu"):
            v = dataclasses.replace(v, tile_local=False)
        if not (v.has_point or v.has_directional or v.has_ranged or v.has_shadows):
            v = dataclasses.replace(v, has_diffuse=False, has_specular=False)
        if not v.has_diffuse:
            v = dataclasses.replace(v, kd_src=SRC_CONST)
        if not v.has_specular:
            v = dataclasses.replace(v, ks_src=SRC_CONST, n_src=SRC_CONST, shininess_int=None,
                                    model="phong", high_n=False, view_zero=False)
        if v.high_n:   # repeated squaring of the rounded base is what HIGH_N avoids
            v = dataclasses.replace(v, shininess_int=None)
        if not (v.has_diffuse or v.has_specular):
            v = dataclasses.replace(v, energy_conserving=False, light_block=0)
        if SRC_PIXEL not in (v.ka_src, v.kd_src, v.ks_src, v.n_src):
            v = dataclasses.replace(v, pixel_planes=0)   # no plane is read: layout irrelevant
        if v.light_block < 0:
            raise ValueError(f"light_block: must be >= 0, got {v.light_block}")
        if v.shininess_int is not None:
            if v.n_src == SRC_PIXEL or not 0 <= v.shininess_int <= MAX_INT_SHININESS:
                v = dataclasses.replace(v, shininess_int=None)
        return v

    @property
    def needs_id(self):
        return self.has_background or SRC_TABLE in (self.ka_src, self.kd_src, self.ks_src,
                                                    self.n_src)

    def build_options(self):
        """OpenCL build options: the precision mode's pinned options, then the -D flags."""
        return _build_options(self)

    def _build_options(self):
        v = self.canonical()
        opts = list(PRECISION_OPTIONS[v.precision])
        if v.correct_div_sqrt:
            opts.append(CORRECT_DIV_SQRT_OPTION)
        if TARGET_DEFINES[v.target]:
            opts.append(TARGET_DEFINES[v.target])
        if OUTPUT_DEFINES[v.output]:
            opts.append(OUTPUT_DEFINES[v.output])
        opts.append("-DPRECISION_" + v.precision.upper())
        opts.append("-DMODEL_PHONG" if v.model == "phong" else "-DMODEL_BLINN")
        for flag, on in (("HAS_POINT", v.has_point), ("HAS_DIRECTIONAL", v.has_directional),
                         ("HAS_DIFFUSE", v.has_diffuse), ("HAS_SPECULAR", v.has_specular),
                         ("AMBIENT_PER_PIXEL", v.ambient_per_pixel),
                         ("NEEDS_ID", v.needs_id), ("HAS_BACKGROUND", v.has_background),
                         ("VIEW_PER_PIXEL", v.view_per_pixel),
                         ("ENERGY_CONSERVING", v.energy_conserving),
                         ("HAS_RANGED", v.has_ranged), ("RANGE_LINEAR", v.range_linear),
                         ("RANGE_INVSQ", v.range_invsq), ("HAS_SPOT", v.has_spot),
                         ("TILED", v.tiled), ("TILE_LOCAL", v.tile_local),
                         ("HIGH_N", v.high_n), ("HAS_SHADOWS", v.has_shadows),
                         ("VIEW_ZERO", v.view_zero)):
            if on:
                opts.append("-D" + flag)
        for name, src in (("KA_SRC", v.ka_src), ("KD_SRC", v.kd_src), ("KS_SRC", v.ks_src),
                          ("N_SRC", v.n_src)):
            opts.append(f"-D{name}={int(src)}")
        if v.shininess_int is not None:
            opts.append(f"-DSHININESS_INT={int(v.shininess_int)}")
        opts.append(f"-DLIGHT_BLOCK={int(v.light_block)}")
        if v.pixel_planes:
            opts.append(f"-DPIXEL_PLANES={int(v.pixel_planes)}")
        return tuple(opts)

    @property
    def lanes(self):
        """Pixels per work-item (kernels/common.h LANES)."""
        if self.target == "gpu":
            return 1
        return 8 if self.precision == "float64" else 16


@functools.lru_cache(maxsize=1024)
def _canonical(v):
    return v._canonical()


@functools.lru_cache(maxsize=1024)
def _build_options(v):
    return v._build_options()
