"""Scene features -> a canonical shading variant -> its ProgramSpec (pyphongcl/spec.py).

A `Variant` is a small frozen set of feature flags of kernels/phong.cl. `Variant.canonical()`
drops what cannot matter (e.g. the exponent source when nothing is specular), so that
equivalent scenes share one compiled program; `spec()` turns it into a ProgramSpec (its
defines and the precision mode's pinned flags), whose `build_options()` are the only option
strings of the shading kernel. `all_specs(target)` is the enumerable list of every program
(shading variants and the other passes' programs) that export, the register check and tests
iterate.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Optional

from .layout import SRC_CONST, SRC_PIXEL, SRC_TABLE  # where a material channel comes from
from . import spec as spec_mod
from .spec import PRECISION_OPTIONS, PRECISIONS, ProgramSpec

__all__ = ["HIGH_N_MIN", "MAX_INT_SHININESS", "MODELS", "OUTPUTS", "PRECISIONS",
           "PRECISION_OPTIONS", "TARGETS", "Variant", "all_specs", "encode_spec",
           "representative_variants"]

MODELS = ("phong", "blinn-phong")
#: image formats the shading kernel stores (kernels/output.h) and the define of each
OUTPUT_DEFINES = {"float": None, "half": "OUTPUT_HALF", "srgb8": "OUTPUT_SRGB8",
                  "linear8": "OUTPUT_LINEAR8"}
OUTPUTS = tuple(OUTPUT_DEFINES)
#: internal: a float64 kernel storing float32 (precision="auto" re-shading a float32 image)
OUTPUT_DEFINES["float32"] = "OUTPUT_FLOAT32"
#: kernel shapes (pyphongcl/device.py target_for) and the define of each
TARGET_DEFINES = {"cpu": None, "gpu": "TARGET_GPU"}
TARGETS = tuple(TARGET_DEFINES)

#: largest exponent compiled as repeated squaring (13 bits, kernels/phong.cl spec_pow)
MAX_INT_SHININESS = 4096
#: exponents above which a variant computes the specular complement 1 - R.V (1 - N.H) without
#: cancellation (HIGH_N, kernels/phong.cl spec_complement). The classic base's error grows as
#: n * eps: 2.6e-6 * n in float32 Blinn-Phong and 4.9e-6 * n in fast (the portable rsqrt), a
#: quarter of an 8-bit level near n = 200 .. 380; 5e-15 * n in float64 (python -m
#: bench.accuracy, exponent sweep). Below the threshold the classic base keeps integer
#: exponents on repeated squaring (cheaper than any pow).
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
    #: the per-pixel error bound computed with the frame (kernels/bound.h; pyphongcl/passes/
    #: bound.py): a float32 plane beside the image; off, the program is the plain mode's
    error_bound: bool = False
    #: shade only the work-items in a tile whose bound maximum (the tile maxima's region 0)
    #: is above the tolerance: precision="auto" re-shading tiles in place
    select_tiles: bool = False

    def canonical(self) -> Variant:
        """The equivalent variant with every flag that cannot change the result normalised
        (memoised: a frame asks for its variant's canonical form and build options)."""
        return _canonical(self)

    def _canonical(self) -> Variant:
        if self.precision not in PRECISIONS:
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
        if v.select_tiles and not v.error_bound:
            raise ValueError("select_tiles: needs error_bound (the tile maxima it reads)")
        if v.light_block < 0:
            raise ValueError(f"light_block: must be >= 0, got {v.light_block}")
        if v.shininess_int is not None:
            if v.n_src == SRC_PIXEL or not 0 <= v.shininess_int <= MAX_INT_SHININESS:
                v = dataclasses.replace(v, shininess_int=None)
        return v

    @property
    def needs_id(self) -> bool:
        return self.has_background or SRC_TABLE in (self.ka_src, self.kd_src, self.ks_src,
                                                    self.n_src)

    def spec(self) -> ProgramSpec:
        """The ProgramSpec of kernels/phong.cl for this variant (canonicalised; memoised)."""
        return _spec(self)

    def build_options(self) -> tuple[str, ...]:
        """OpenCL build options: the precision mode's pinned options, then the defines."""
        return self.spec().build_options()

    def _spec(self) -> ProgramSpec:
        v = self.canonical()
        defines = []
        for name in (TARGET_DEFINES[v.target], OUTPUT_DEFINES[v.output]):
            if name:
                defines.append(name)
        defines.append("PRECISION_" + v.precision.upper())
        defines.append("MODEL_PHONG" if v.model == "phong" else "MODEL_BLINN")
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
                         ("VIEW_ZERO", v.view_zero), ("ERROR_BOUND", v.error_bound),
                         ("SELECT_TILES", v.select_tiles)):
            if on:
                defines.append(flag)
        pairs: list[tuple[str, Optional[int]]] = [(d, None) for d in defines]
        pairs += [("KA_SRC", int(v.ka_src)), ("KD_SRC", int(v.kd_src)),
                  ("KS_SRC", int(v.ks_src)), ("N_SRC", int(v.n_src))]
        if v.shininess_int is not None:
            pairs.append(("SHININESS_INT", int(v.shininess_int)))
        pairs.append(("LIGHT_BLOCK", int(v.light_block)))
        if v.pixel_planes:
            pairs.append(("PIXEL_PLANES", int(v.pixel_planes)))
        flags = ("correct_div_sqrt",) if v.correct_div_sqrt else ()
        return ProgramSpec("phong.cl", tuple(pairs), v.precision, flags)

    @property
    def lanes(self) -> int:
        """Pixels per work-item (kernels/common.h LANES)."""
        if self.target == "gpu":
            return 1
        return 8 if self.precision == "float64" else 16


@functools.lru_cache(maxsize=1024)
def _canonical(v: Variant) -> Variant:
    return v._canonical()


@functools.lru_cache(maxsize=1024)
def _spec(v: Variant) -> ProgramSpec:
    return v._spec()


#: representative material set-ups (Variant fields) of the enumerable list
MATERIALS: dict[str, dict[str, Any]] = {
    "constant": dict(shininess_int=32),
    "table": dict(ka_src=SRC_TABLE, kd_src=SRC_TABLE, ks_src=SRC_TABLE, n_src=SRC_TABLE,
                  has_background=True, energy_conserving=True),
    "pixel": dict(ka_src=SRC_PIXEL, kd_src=SRC_PIXEL, ks_src=SRC_PIXEL, n_src=SRC_PIXEL,
                  pixel_planes=15, ambient_per_pixel=True, view_per_pixel=True,
                  energy_conserving=True),
    # per-pixel exponents above HIGH_N_MIN (the specular complement) and zero view vectors
    "highn": dict(n_src=SRC_PIXEL, pixel_planes=8, high_n=True, view_zero=True),
}
#: representative light set-ups (Variant fields)
LIGHTS: dict[str, dict[str, Any]] = {
    "point": dict(has_point=True),
    "directional": dict(has_directional=True),
    "ranged": dict(has_ranged=True, range_linear=True, range_invsq=True),
    "tiled": dict(has_ranged=True, range_linear=True, range_invsq=True, tiled=True),
    "spot": dict(has_ranged=True, range_linear=True, range_invsq=True, has_spot=True,
                 tiled=True),
}


def representative_variants(target: str = "cpu") -> dict[str, Variant]:
    """{name: canonical Variant} of kernels/phong.cl for `target`: every model x precision x
    MATERIALS x LIGHTS, named `shade_<model>_<precision>_<materials>_<lights>` (model
    blinn-phong written blinn_phong)."""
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


def encode_spec(precision: str, target: str, output: str) -> ProgramSpec:
    """The ProgramSpec of kernels/encode.cl: a float image of `precision`'s real type into
    `output` (it shares phong.cl's precision, target and output defines)."""
    return dataclasses.replace(
        Variant(precision=precision, target=target, output=output).spec(), source="encode.cl")


def all_specs(target: str = "cpu") -> list[tuple[str, ProgramSpec]]:
    """[(name, ProgramSpec)] of the representative programs of kernel shape `target`: every
    representative shading variant, the output encoder per mode and format, culling (cpu: the
    gpu target culls inside its tiled shading kernel), the G-buffer upload per input/output
    type, the visibility rasteriser's paths and the shadow-depth pass. Names are unique."""
    if target not in TARGETS:
        raise ValueError(f"target: expected one of {TARGETS}, got {target!r}")
    rows = [(name, v.spec()) for name, v in representative_variants(target).items()]
    # the error-bound builds (precision="auto", error_bound=True) and auto's tile re-shading
    # (selecting its tiles; float64 over a float32 image stores float32); fast is never a
    # re-shading mode
    for model in MODELS:
        for precision in PRECISIONS:
            m = model.replace("-", "_")
            local = target == "gpu"
            bound = Variant(precision=precision, model=model, target=target, tile_local=local,
                            error_bound=True, **MATERIALS["pixel"], **LIGHTS["spot"])
            rows.append((f"bound_{m}_{precision}", bound.canonical().spec()))
            if precision != "fast":
                again = Variant(precision=precision, model=model, target=target,
                                error_bound=True, select_tiles=True,
                                output="float32" if precision == "float64" else "float",
                                **MATERIALS["highn"], **LIGHTS["point"])
                rows.append((f"bound_{m}_{precision}_tiles", again.canonical().spec()))
    for precision in PRECISIONS:
        for output in OUTPUTS:
            if output != "float":
                rows.append((f"encode_{precision}_{output}",
                             encode_spec(precision, target, output)))
    if target == "cpu":
        rows += [(f"cull_{p}", spec_mod.culling(p)) for p in ("float32", "float64")]
    for i in ("float32", "float64"):
        for o in ("float32", "float64"):
            rows.append((f"gbuffer_{i}_{o}", spec_mod.gbuffer(i, o)))
            if target == "cpu":
                rows.append((f"gbuffer16_{i}_{o}", spec_mod.gbuffer(i, o, "gbuffer16.cl")))
    rows += [("raster_key64", spec_mod.raster(key64=True)),
             ("raster_key32_pass1", spec_mod.raster(key64=False, pass_=1)),
             ("raster_key32_pass2", spec_mod.raster(key64=False, pass_=2)),
             ("raster_convert", spec_mod.raster_convert()),
             ("shadow_depth", spec_mod.shadow_depth(gpu=target == "gpu"))]
    names = [r[0] for r in rows]
    assert len(set(names)) == len(names), "program names must be unique"
    return rows
