"""The precision modes' error figures, a-priori error bounds per scene, and the choice of the
cheapest mode for a tolerance (`Shader.shade(..., precision="auto", tolerance=T)`).

Parameter table (per mode; every figure relative to the float64 reference of the same inputs):

| mode    | atol  | rtol  | n_rtol | sqrt_n_rtol | where the figures come from                      |
|---------|-------|-------|--------|-------------|--------------------------------------------------|
| float64 | 1e-14 | 1e-12 | 1e-15  | 5e-12       | eps = 1.1e-16; built-in exp2/log2/log1p <= 3 ulp |
| float32 | 1e-6  | 1e-5  | 1e-6   | 1e-6        | 1/sqrt <= 1.49 ulp, pow polynomial 1.4e-7/1.9e-7 |
| fast    | 1e-5  | 1e-4  | 2e-5   | 1e-5        | rsqrt <= 2.5e-6 rel., polynomial 7.5e-6/2.9e-6   |
| fast, accurate rsqrt | 1e-5 | 1e-4 | 2e-6 | 1e-5 | AVX-512 or AVX estimate + 1 step (1.3e-7, 2.9e-7) or the gpu target's built-in rsqrt (2 ulp) |

The fast row is sized for the portable bit-trick rsqrt (kernels/common.h RSQRT_KIND 3); where
the device's fast kernels use an accurate one (RSQRT_KIND 1, 4 or 5, `rsqrt_kind`) the scene bound
uses the last row. Measured on the random-geometry sweep behind HIGH_N_MIN (n = 100 .. 1e6,
both models, AVX-512): classic-base error per unit of n 1.8e-7 .. 5.2e-7 (Phong), up to 2.6e-6
(Blinn-Phong, kappa <= 5); complement error at n = 1e6: float32 1.7e-4 / 3.6e-4 (Phong /
Blinn-Phong), fast 1.6e-4 / 3.6e-4, float64 7.5e-10 / 3.3e-10 (in units of the peak).

Per pixel and channel, with ref the reference value and spec the specular part of it:
    classic base (n <= variants.HIGH_N_MIN):   err <= atol + rtol * ref + n * n_rtol * kappa * spec
    complement (HIGH_N, larger n):             err <= atol + rtol * ref
                                                      + sqrt(n) * sqrt_n_rtol * kappa * peak
where peak is the specular peak sum_k Ik * ks (what S = 1 would give) and kappa the condition
of the base: 1 for Phong, max(1, 1/|L + V|) for Blinn-Phong (the half vector is
ill-conditioned near L = -V; pp.reference.shade_with_condition). The classic base's error is
n x eps (R.V near 1 moves in steps of eps); the complement's is about theta x eps, which
makes the exponent term grow as sqrt(n) (kernels/phong.cl spec_complement). tests/conftest.py
asserts exactly these per-pixel figures against the reference in every kernel test.

The scene bound (`scene_bound`) is the per-pixel bound at the worst pixel the inputs allow:
every light at full strength (attenuation 1, inverse-square 1/d_min^2), the largest ka, kd,
ks, c(n) and n of any material or per-pixel plane, and, for Blinn-Phong, kappa <= BLINN_KAPPA:
pixels where |L + V| < 1/BLINN_KAPPA (a light within ~7 degrees of straight behind the surface
as seen from the camera, i.e. a back-lit grazing pixel) are outside the bound, and their error
may grow as 1/|L + V| (README "Choosing a precision").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .layout import MATERIAL
from .lights import FALLOFFS
from .materials import specular_normalisation
from .variants import HIGH_N_MIN

if TYPE_CHECKING:   # names for the annotations only (passes/ imports this module)
    import pyopencl as cl

    from .passes.shading import ShadingInputs
    from .passes.upload import DeviceGBuffer, DevicePlanes

#: default tolerance of precision="auto": half an 8-bit level, in linear units
DEFAULT_TOLERANCE = 0.5 / 255
#: the largest Blinn-Phong condition max(1, 1/|L + V|) the scene bound covers
BLINN_KAPPA = 16.0
#: the smallest tolerance precision="auto" meets by re-shading tiles of a float32 image (its
#: own rounding, 6e-8 of a value of 1, must stay well below it); below, the a-priori bound
#: picks one mode for the whole frame (float64: a float64 image)
TILE_MIN_TOLERANCE = 1e-6
#: modes from the cheapest to the most accurate (bench/: fast and float32 cost about the same
#: on PoCL, float64 2.5-3x more)
BY_COST = ("fast", "float32", "float64")


@dataclasses.dataclass(frozen=True)
class ModeError:
    """One mode's error figures (module docstring)."""

    atol: float
    rtol: float
    n_rtol: float
    sqrt_n_rtol: float

    def exponent_term(self, n: float, high_n: bool) -> float:
        """The exponent's factor on kappa * spec (classic) or kappa * peak (HIGH_N)."""
        return math.sqrt(n) * self.sqrt_n_rtol if high_n else n * self.n_rtol


MODE_ERRORS = {
    "float64": ModeError(atol=1e-14, rtol=1e-12, n_rtol=1e-15, sqrt_n_rtol=5e-12),
    "float32": ModeError(atol=1e-6, rtol=1e-5, n_rtol=1e-6, sqrt_n_rtol=1e-6),
    "fast": ModeError(atol=1e-5, rtol=1e-4, n_rtol=2e-5, sqrt_n_rtol=1e-5),
}
#: fast with an accurate rsqrt in the light loop (RSQRT_KIND 1 or 4)
FAST_ACCURATE_RSQRT = ModeError(atol=1e-5, rtol=1e-4, n_rtol=2e-6, sqrt_n_rtol=1e-5)
#: kernels/common.h RSQRT_KIND values whose fast rsqrt is accurate to ~2 ulp: AVX-512's
#: estimate + 1 step (1.3e-7), the gpu target's built-in (2 ulp), AVX's estimate + 1 step in
#: correction form (2.9e-7 for any seed within Intel's documented bound)
ACCURATE_RSQRT_KINDS = (1, 4, 5)


def mode_error(precision: str, rsqrt_kind: int | None = None) -> ModeError:
    """The ModeError of `precision` on a device whose fast kernels use RSQRT_KIND
    `rsqrt_kind` (None: the portable figure)."""
    if precision == "fast" and rsqrt_kind in ACCURATE_RSQRT_KINDS:
        return FAST_ACCURATE_RSQRT
    return MODE_ERRORS[precision]




def rsqrt_kind(context: cl.Context, precision: str, target: str = "cpu") -> int:
    """kernels/common.h's RSQRT_KIND for `precision` and `target` on the device of `context`
    (a probe kernel, run once per context, mode and target): which reciprocal square root
    the light loop uses there."""
    import pyopencl as cl

    from . import _cl, spec

    def probe() -> int:
        k = _cl.kernel(context, spec.rsqrt_probe(precision, target), "kind")
        queue = cl.CommandQueue(context)
        buf = cl.Buffer(context, cl.mem_flags.WRITE_ONLY, 4)
        k(queue, 1, out=buf)
        out = np.zeros(1, np.int32)
        cl.enqueue_copy(queue, out, buf)
        return int(out[0])

    return _cl.context_cache(context).memo(("rsqrt_kind", precision, target), probe)


def uses_high_n(precision: str, n_max: float) -> bool:
    """Whether the variant for exponents up to `n_max` computes the complement (HIGH_N)."""
    return n_max > HIGH_N_MIN[precision]


@dataclasses.dataclass(frozen=True)
class SceneMaxima:
    """What the scene bound needs, per channel (rgb arrays, float64): the largest value a
    pixel can reach (ambient + diffuse + specular at full strength), its specular peak, and
    the largest exponent."""

    value: np.ndarray
    peak: np.ndarray
    n_max: float
    background: np.ndarray

    def bound(self, precision: str, model: str, rsqrt_kind: int | None = None) -> float:
        """The a-priori bound of the largest absolute error in any channel (rsqrt_kind: see
        mode_error)."""
        e = mode_error(precision, rsqrt_kind)
        kappa = 1.0 if model == "phong" else BLINN_KAPPA
        term = e.exponent_term(self.n_max, uses_high_n(precision, self.n_max))
        per = e.atol + e.rtol * self.value + term * kappa * self.peak
        bg = e.atol + e.rtol * self.background
        return float(max(np.max(per, initial=0.0), np.max(bg, initial=0.0)))


def scene_maxima(dev: DeviceGBuffer, planes: DevicePlanes, inputs: ShadingInputs, model: str,
                 ambient: ArrayLike, background: ArrayLike,
                 energy_conserving: bool) -> SceneMaxima:
    """SceneMaxima of a frame: `inputs` a passes.shading.ShadingInputs (its table and lights),
    `dev`/`planes` the G-buffer and its checks (the per-pixel planes' maxima)."""
    table = inputs.table

    def plane_max(channel):
        m = None if planes.maximum is None else planes.maximum.get(channel)
        if m is None:
            raise ValueError(f"precision='auto': the largest value of the per-pixel "
                             f"{channel} plane is not known; pass a precision mode")
        return m

    def top(channel, rows):
        if channel in dev.pixel_channels:
            return np.full(rows.stop - rows.start, plane_max(channel))
        return np.max(table[rows], axis=1)

    ka, kd, ks = (top(c, MATERIAL.rows(r)) for c, r in
                  (("ambient", "ka"), ("diffuse", "kd"), ("specular", "ks")))
    n_max = float(top("shininess", MATERIAL.rows("n"))[0])
    if energy_conserving:
        kd = kd / np.pi
        if "shininess" in dev.pixel_channels:   # c(n) grows with n
            ks = ks * float(specular_normalisation(np.array([n_max]), model)[0])
        else:
            ks = ks * float(np.max(table[MATERIAL.rows("norm")]))
    light = np.sum(inputs.point_intensity, axis=0) + np.sum(inputs.dir_intensity, axis=0)
    rl = inputs.ranged
    if len(rl):
        inv = rl.kind == FALLOFFS.index("inverse-square")
        att = np.where(inv, 1.0 / np.where(inv, rl.min_distance, 1.0) ** 2, 1.0)
        light = light + np.sum(rl.intensity * att[:, None], axis=0)
    ia = plane_max("ambient_light") if dev.ambient_per_pixel else np.asarray(ambient)
    peak = light * ks
    value = ia * ka + light * kd + peak
    return SceneMaxima(value, peak, n_max, np.abs(np.asarray(background, np.float64)))


def choose(maxima: SceneMaxima, model: str, tolerance: float, available: Collection[str],
           rsqrt_kind: int | None = None) -> tuple[str, float]:
    """(mode, bound): the cheapest of `available` (in BY_COST order) whose scene bound is at
    most `tolerance`; a ValueError naming `tolerance` when none is. rsqrt_kind: the fast
    kernels' RSQRT_KIND on this device (mode_error)."""
    bounds = {}
    for mode in BY_COST:
        if mode not in available:
            continue
        bounds[mode] = maxima.bound(mode, model, rsqrt_kind)
        if bounds[mode] <= tolerance:
            return mode, bounds[mode]
    best = min(bounds, key=bounds.get)  # type: ignore[arg-type]  # every key is present
    raise ValueError(f"tolerance: {float(tolerance):.3g} is below every available mode's "
                     f"error bound for this scene (the tightest: {best} {bounds[best]:.3g}; "
                     + ", ".join(f"{m} {b:.3g}" for m, b in bounds.items())
                     + "); raise it, or scale the scene's intensities down")
