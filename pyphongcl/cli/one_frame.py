"""What render and shade share around their one frame: the progress bar over its steps, the
output check before the work, the Shader and Shading from the options, and shading, writing
and the summary line at the end."""

from __future__ import annotations

import sys
import time

from .. import _cl, frame


class _Steps:
    """A progress bar over the named steps of a command (tqdm), silent with --quiet. On a
    terminal it also says, once, that kernels are being compiled (a cold cache: seconds per
    program on PoCL) and counts them in the bar; piped or logged stderr stays empty."""

    def __init__(self, names, quiet):
        self.bar, self.started, self.name, self.compiled = None, False, "", 0
        # no bar where stderr is not a terminal (logs, pipes; tqdm's disable=None rule): there
        # tqdm is not even imported (10 ms of a 300 ms render)
        if not quiet and _is_terminal(sys.stderr):
            from tqdm import tqdm

            self.bar = tqdm(total=len(names), unit="step", leave=False, file=sys.stderr,
                            disable=None,
                            bar_format="{desc:<12} {bar} {n_fmt}/{total_fmt}")
            if not self.bar.disable:
                _cl.add_build_listener(self._built)

    def _built(self, label, cold):
        if not cold:
            return
        if self.compiled == 0:
            self.bar.write("pyphongcl: compiling kernels for this device (the first run "
                           "only: later runs load them from the cache)", file=sys.stderr)
        self.compiled += 1
        self.bar.set_description_str(f"{self.name} (compiling {self.compiled})")

    def step(self, name):
        if self.bar is not None:
            if self.started:
                self.bar.update(1)
            self.started = True
            self.name = name
            self.bar.set_description_str(name)

    def close(self):
        if self.bar is not None:
            if not self.bar.disable:
                _cl.remove_build_listener(self._built)
            self.bar.update(self.bar.total - self.bar.n)
            self.bar.close()


def _is_terminal(stream):
    try:
        return stream is not None and stream.isatty()
    except (AttributeError, ValueError):   # no isatty, or a closed stream
        return False


def _check_output(path):
    """Fail before the work, not after it: a writable folder and a known image extension."""
    from pathlib import Path

    from ..io.images import EIGHT_BIT_SUFFIXES, SUFFIXES_TEXT

    path = Path(path)
    if path.suffix.lower() not in (".exr",) + EIGHT_BIT_SUFFIXES:
        raise ValueError(f"{path}: unsupported image extension {path.suffix!r}; use "
                         f"{SUFFIXES_TEXT}")
    if not path.parent.resolve().is_dir():
        raise FileNotFoundError(f"{path}: folder {path.parent} does not exist")


def _shader(args):
    """The Shader on --device (PYPHONGCL_DEVICE syntax), else pyphongcl's default device."""
    from .. import Shader

    return Shader(args.device)


def _options(args, cfg):
    """The frame's Shading from the settings file and the options (pyphongcl.frame);
    --tolerance checked here too, before the work."""
    frame.check_tolerance(args.precision, args.tolerance)
    return frame.shading(cfg, ambient=args.ambient, model=args.model, precision=args.precision,
                         energy_conserving=args.energy_conserving, linear=args.linear,
                         half=args.half)


def _shade_and_write(args, shader, gbuf, materials, lights, options, steps, t0, what):
    """`what`: the scene, its materials and lights as the summary line says them."""
    steps.step("shade")
    tolerance = frame.check_tolerance(args.precision, args.tolerance)
    # an 8-bit file's bytes from the device where they are exactly the host's (3.5x less to
    # read back, and no host sRGB curve: ~10-35 ms of a 960x600 render)
    img = frame.shade_with_options(shader, gbuf, materials, lights, options, tolerance,
                                   output=frame.device_output(args.output, options,
                                                              args.exposure, args.tonemap))
    steps.step("write")
    frame.write(args.output, img, options, exposure=args.exposure, tonemap=args.tonemap,
                alpha=frame.coverage(gbuf) if args.alpha else None)
    steps.close()
    if not args.quiet:
        tone = "" if args.exposure == 0 and args.tonemap == "clamp" else (
            f", exposure {args.exposure:+g}, {args.tonemap}")
        print(f"wrote {args.output}: {gbuf.width}x{gbuf.height}, {what}, {args.model}, "
              f"{frame.describe_precision(shader, options, tolerance)}{tone}"
              f"{', alpha' if args.alpha else ''}, on "
              f"{shader.device.name.strip()} ({time.perf_counter() - t0:.2f} s)")
    return 0
