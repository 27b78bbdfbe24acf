"""The command line's argument types (checked numbers, x,y,z vectors) and the option groups
several commands share: the frame options (settings file, model, precision, ...) and the
shading options of render and shade (output, device, exposure, tone curve, alpha)."""

from __future__ import annotations

import argparse
import math

from .. import frame
from ..variants import MODELS

#: image size when neither the options nor the settings file give one
DEFAULT_SIZE = frame.DEFAULT_SIZE


def _vec3(text):
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected x,y,z numbers, got {text!r}") from None
    if len(vals) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers, got {text!r}")
    return vals


def _int_at_least(low):
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value
    parse.__name__ = f"integer >= {low}"
    return parse


def _float_in(low, high, closed=False):
    """A finite number in the interval (low, high), or [low, high] when `closed` (None:
    unbounded on that side)."""
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        above = low is None or (value >= low if closed else value > low)
        below = high is None or (value <= high if closed else value < high)
        if not math.isfinite(value) or not above or not below:
            o, c = "[]" if closed else "()"
            where = ("a finite number" if low is None and high is None else
                     f"in {o}{low}, {high}{c}" if low is not None and high is not None else
                     f"> {low}" if low is not None else f"< {high}")
            raise argparse.ArgumentTypeError(f"must be {where}, got {text}")
        return value
    parse.__name__ = "number"
    return parse


def _nonneg_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value >= 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def _frame_options(p):
    """The options of every command that renders (pyphongcl.frame: settings and defaults)."""
    p.add_argument("--config", metavar="JSON",
                   help="settings file: camera, lights, materials, ambient_light, background "
                        "(format in the README and pyphongcl/config.py)")
    p.add_argument("--model", choices=MODELS, default=frame.DEFAULT_MODEL,
                   help=f"specular model (default: {frame.DEFAULT_MODEL})")
    p.add_argument("--precision", choices=frame.COMMAND_PRECISIONS,
                   default=frame.DEFAULT_PRECISION,
                   help=f"precision mode (default: {frame.DEFAULT_PRECISION}; see README: "
                        "speed against accuracy); auto: the cheapest mode whose a-priori "
                        "error bound for the frame is within the tolerance")
    p.add_argument("--ambient", type=_nonneg_float, default=None,
                   help="uniform ambient light intensity Ia (grey; default: the settings "
                        f"file's ambient_light, else {frame.DEFAULT_AMBIENT})")
    p.add_argument("--energy-conserving", action="store_true",
                   help="normalised diffuse and specular lobes")
    p.add_argument("--linear", action="store_true", help="write PNG without the sRGB curve")
    p.add_argument("--half", action="store_true", help="write EXR as half floats")
    p.add_argument("--seed", type=int, default=0,
                   help="random seed of the --lights lights (and of the demo scene)")
    p.add_argument("-q", "--quiet", action="store_true",
                   help="print nothing on success (no progress bar; errors still go to "
                        "stderr)")


#: write_image's tone curves (pyphongcl.io)
TONEMAPS = ("clamp", "reinhard", "aces")


def _shading_options(p, output):
    """The options of render and shade: `output` the default output file."""
    p.add_argument("-o", "--output", default=output,
                   help=f"output file: .png (8-bit sRGB) or .exr (linear float); default: "
                        f"{output} in the current directory")
    p.add_argument("--device", default=None, metavar="SPEC",
                   help="OpenCL device, PYPHONGCL_DEVICE syntax: 1:0 (platform:device as "
                        "`pyphongcl devices` lists them), 1, gpu, cpu, or text of its "
                        "\"platform | version | device\" line (default: PYPHONGCL_DEVICE, "
                        "else the first GPU, else the first CPU)")
    p.add_argument("--exposure", type=_float_in(-32, 32, closed=True), default=0.0,
                   metavar="STOPS",
                   help="exposure in stops, in [-32, 32]: the colour times 2**STOPS when "
                        "written (default 0; pyphongcl.io.write_image)")
    p.add_argument("--tonemap", choices=TONEMAPS, default="clamp",
                   help="tone curve when written (pyphongcl.io.write_image): clamp "
                        "(default), reinhard or aces")
    p.add_argument("--tolerance", type=_float_in(0, None), default=None, metavar="X",
                   help="with --precision auto: the largest absolute error allowed in any "
                        "channel, linear units (default "
                        f"{frame.DEFAULT_TOLERANCE:.4g}: half an 8-bit level)")
    p.add_argument("--alpha", action="store_true",
                   help="write coverage as alpha (RGBA: 1 on surfaces, 0 on background, from "
                        "the G-buffer's valid pixels)")
    _frame_options(p)
