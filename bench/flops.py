"""Floating-point operations per light-pixel evaluation of kernels/phong.cl, counted by hand.

What counts: one flop per float add, subtract, multiply, divide or square root, and 2 per fused
multiply-add (a*b+c is 2 flops whether or not -cl-mad-enable fuses it), as bench/peak.py counts
its FMAs. Not counted: comparisons, selects (the WHERE/POS/clamp masks), integer and bit
operations (the rsqrt seed, the exponent/mantissa tricks of the polynomial pow), loads, and
multiplications by the literal 1 (x * 1 folds to x; r = 1 * p in the squaring chain).
Note that a sqrt or a divide counts 1 flop but occupies the vector unit for many FMA slots, so
the IEEE modes' "fraction of peak" understates how busy the hardware is.

Point-light loop body (the `for k < n_point` loop, ADD_LIGHT/ADD_DIFFUSE/ADD_SPECULAR):

    u = light - p                       3   (3 subtracts)
    |u|^2                               5   (3 mul + 2 add)
    inv = RSQRT(|u|^2)                  by kernels/common.h RSQRT_KIND (rsqrt_kind() asks the
                                        device): 0 IEEE (float32 off AVX-512, float64):
                                        2 (sqrt, divide); 1 AVX-512 fast: 5 (0.5*x, one Newton
                                        step of 4: y*y, hx*(y*y), 1.5-(.), y*(.)); 7 AVX-512
                                        float32: 6 (one step in correction form: y*y, x*(.)-1
                                        as 2, y*e, (.)*-0.5+y as 2); 3 bit-trick fast: 10 (two
                                        steps, the centring *1.0000023); 5 AVX fast: 6 (0.5*x,
                                        y*y, hx*(.), 0.5-(.), y*(.), y+(.)); 6 AVX float32: 10
                                        (a plain step, then that correction step)
    ndl = (N.u) * inv                   6   (dot 5 + scale 1)
    sdot = spec_dot(u) * inv            6   (Phong u.Rv, Blinn u.V: dot 5 + scale 1)
    lit, dif = N.L clamped to [0, 1]    0   (compares and selects only)
    diffuse: d += I * dif  (rgb)        6   (3 multiply-adds)
    specular base  Phong                0   (R.V = sdot: Rv = 2 (N.V) N - V once per pixel)
                   Blinn                4 + RSQRT  ((ndl+ndv), 2+2*sdot as 2, final multiply)
    pow(base, n)   SHININESS_INT=n      floor(log2 n) squarings + popcount(n)-1 products
                                        (n=32: 5 squarings, 0 products = 5)
                   polynomial pow       log2_poly 2*dq+4 (m-1, exponent-1 as float, Horner 2*dq,
                                        u*Q, +e) + 1 (n*log2) + exp2_poly 2*dp+4 (y+C, y-(t-C)
                                        as 2, Horner 2*dp, *scale); dq, dp = polynomial degrees
                                        (bench/fit_pow.py MODES): fast 5,4 -> 27; float32 8,5
                                        -> 35
                   float64 built-ins    n*log2(x), exp2(...): 1 + the two library calls counted
                                        as 1 flop each = 3. A LOWER BOUND (libm's exp2/log2
                                        cost tens of flops each): flagged "lower bound".
    specular: s += I * S  (rgb)         6   (3 multiply-adds)

Totals per light-pixel (from `per_light` below), RSQRT_KIND 3 / 0 (no AVX) and 5 / 6 (AVX
without AVX-512, e.g. AMD Zen 3) for fast / float32:

                      n=32 (squaring)    polynomial pow (n=37.5, table, pixel-n)
                      no AVX   AVX         no AVX   AVX
    phong   fast       47      43          69      65
    phong   float32    39      47          69      77
    phong   float64    39                    37 (lower bound: built-ins)
    blinn   fast       61      53          83      75
    blinn   float32    45      61          75      91
    blinn   float64    45                    43 (lower bound: built-ins)

Blocked summation (LIGHT_BLOCK, Shader(light_block=256)): each block of lights ends with 6
adds of the block sums into the totals, 6 * ceil(lights / block) per pixel (one block if 0).

Per pixel, outside the light loop: normalise N (|N|^2 5, sqrt, divide, 3 scales = 10), V
(likewise 10), N.V 5, combine (Ia*ka 3, kd*d + 3 and ks*s + 3 as 2 each = 12): PER_PIXEL = 40
(the material gathers of the table variant and the background select add no flops); Phong
adds Rv = 2 (N.V) N - V, 7 (PHONG_PIXEL). (On AVX the normalisations use RSQRT_KIND 6's 10
flops instead of sqrt and divide: 16 more, not counted: the per-pixel terms are below 0.5%
of a frame at 256 lights.)
A frame costs pixels * (PER_PIXEL + lights * per_light + 6 * blocks) flops.

Counted on kernels/phong.cl and common.h as of commit d6e910b ("Extremes: blocked light
summation, ..., centred fast rsqrt"), updated for spec_dot and RSQRT_KIND 5 / 6 (issue 14);
the benchmark's JSON records a hash of the kernel source it ran, so a later kernel change
shows.
"""

from __future__ import annotations

from .fit_pow import MODES

PER_PIXEL = 40
#: Phong's reflected view vector per pixel (kernels/phong.cl spec_dot)
PHONG_PIXEL = 7

_COMMON = 3 + 5 + 6 + 6 + 6 + 6   # u, |u|^2, N.L, L.V, diffuse, specular accumulation
#: by RSQRT_KIND (4: the built-in rsqrt, gpu target; 5 / 6: AVX without AVX-512)
RSQRT_FLOPS = {0: 2, 1: 5, 3: 10, 4: 1, 5: 6, 6: 10, 7: 6}
_DEFAULT_KIND = {"fast": 3, "float32": 0, "float64": 0}  # a device without AVX-512
#: the RSQRT_KINDs of an AVX CPU without AVX-512 (5, 6; float64 IEEE): counts by these are
#: the same on every machine, so shares of the peak by them compare machines and kernel
#: versions (the report's "%pk AVX" column; Phong n=32 fast 43, float32 47, n=37.5 65 and 77,
#: float64 39 a light-pixel), where the device's own counts move with its rsqrt
AVX_KINDS = {"fast": 5, "float32": 6, "float64": 0}
#: adds that fold one block's six sums (diffuse rgb, specular rgb) into the totals
BLOCK_FLOPS = 6


def int_pow_flops(n):
    """Multiplies of kernels/phong.cl spec_pow for a compile-time integer exponent n."""
    n = int(n)
    if n <= 0:
        return 0
    return (n.bit_length() - 1) + (bin(n).count("1") - 1)


def poly_pow_flops(precision):
    """Flops of pow_poly (float32/fast) or of the float64 built-in path (lower bound)."""
    if precision == "float64":
        return 3
    dq, dp = MODES["FAST" if precision == "fast" else "F32"]
    return (2 * dq + 4) + 1 + (2 * dp + 4)


def rsqrt_kind(context, precision):
    """kernels/common.h's RSQRT_KIND for `precision` on the device of `context` (cpu target):
    which reciprocal square root the light loop uses there (pyphongcl.precision.rsqrt_kind)."""
    from pyphongcl.precision import rsqrt_kind as kind

    return kind(context, precision)


def per_light(model, precision, shininess_int=None, rsqrt=None):
    """(flops per point-light evaluation of one pixel, is_lower_bound). rsqrt: the device's
    RSQRT_KIND (rsqrt_kind()); None assumes a device without AVX-512."""
    rsqrt = RSQRT_FLOPS[_DEFAULT_KIND[precision] if rsqrt is None else rsqrt]
    base = 0 if model == "phong" else 4 + rsqrt
    if shininess_int is not None:
        pow_f, lower = int_pow_flops(shininess_int), False
    else:
        pow_f, lower = poly_pow_flops(precision), precision == "float64"
    return _COMMON + rsqrt + base + pow_f, lower


def frame_flops(pixels, lights, model, precision, shininess_int=None, light_block=0,
                rsqrt=None):
    """(flops of one frame, is_lower_bound). light_block: lights per summation block (0 = one
    block), as in the variant's -DLIGHT_BLOCK; rsqrt: as in per_light."""
    f, lower = per_light(model, precision, shininess_int, rsqrt)
    blocks = -(-lights // light_block) if light_block > 0 else (1 if lights else 0)
    per_pixel = PER_PIXEL + (PHONG_PIXEL if model == "phong" else 0)
    return pixels * (per_pixel + lights * f + BLOCK_FLOPS * blocks), lower


def table(kinds=None):
    """{"phong/fast/n=32": {"flops": 50, ...}, ...}: the per-light counts of the docstring.
    kinds: {precision: RSQRT_KIND} of the device (None: a device without AVX-512)."""
    out = {}
    for model in ("phong", "blinn-phong"):
        for precision in ("fast", "float32", "float64"):
            for label, n in (("n=32", 32), ("poly", None)):
                f, lower = per_light(model, precision, n, (kinds or {}).get(precision))
                out[f"{model}/{precision}/{label}"] = {"flops": f, "lower_bound": lower}
    return out
