"""The `pyphongcl` command (also `python -m pyphongcl`).

    pyphongcl render [SCENE] -o out.png [--lights 64] [--config settings.json] ...
                                   the demo scene (no SCENE) or a mesh/scene file, rasterised
    pyphongcl shade GBUFFER.exr -o out.png [--config settings.json] ...
                                   a G-buffer EXR (e.g. from Blender) with lights/materials JSON
                                   (no materials: the default material, as the API's None)
    pyphongcl render [SCENE] --list-materials
                                   the scene's material names in id order (what the settings
                                   file's named materials match), then exit
    pyphongcl render-sequence [SCENE] --frames N --out DIR ...
    pyphongcl shade-many GBUFFER_FILES... --out DIR ...
                                   frame sequences on Dask (pyphongcl.sequence)
    pyphongcl devices              list OpenCL devices, the one that would be used, targets
    pyphongcl kernels --out DIR [--target cpu|gpu]
                                   write every representative kernel variant (.cl + .opts)
    pyphongcl bench [--quick] ...  run the benchmark (its options: pyphongcl bench --help)
    pyphongcl cache [--clear]      where the compiled kernels are cached, their sizes; clear them
    pyphongcl --version            the version (pyphongcl.__version__)

render and shade take --precision auto [--tolerance X]: the cheapest precision mode whose
a-priori error bound is within X (Shader.shade's precision="auto"); the summary line says
which mode ran.

Settings files (camera, lights, materials, ambient light, background): see pyphongcl/config.py
and the README. Options given on the command line win over the settings file. Every command
makes its frames with pyphongcl.frame: the same defaults and the same --lights rule.

One module per command group: render, shade (one frame each, on one_frame's steps),
sequences (render-sequence, shade-many), tools (devices, kernels, bench, cache); the options they
share in arguments.

Exit codes: 0 success, 1 failure (message on stderr), 2 bad command line.
The command's entry point is `run()` (main(), then a quick exit: see `exit_quickly`); `main`
is the one to call from Python.
"""

from __future__ import annotations

import argparse
import atexit
import os
import sys
import threading

from . import render, shade, tools
from .arguments import DEFAULT_SIZE, TONEMAPS  # noqa: F401 (importable here before the split)
from .sequences import register_cli
from .tools import _cmd_bench


def build_parser():
    from .. import __version__

    parser = argparse.ArgumentParser(prog="pyphongcl", description="Deferred Phong shading "
                                     "with many lights, in OpenCL.")
    parser.add_argument("--version", action="version", version=f"pyphongcl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    r = render.add_parser(sub)
    s = shade.add_parser(sub)
    tools.add_parsers(sub)
    register_cli(sub)
    #: the subcommands' parsers, for their own usage in errors found after parsing
    parser.commands = {"render": r, "shade": s}
    return parser


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if argv[:1] == ["bench"]:
        # argparse's REMAINDER does not capture a leading "--option": pass everything through
        args = argparse.Namespace(command="bench", func=_cmd_bench, bench_args=argv[1:])
    else:
        args = parser.parse_args(argv)
    if args.command == "render":
        if (args.camera_position is None) != (args.look_at is None) and not args.config:
            parser.commands["render"].error("--camera-position and --look-at go together")
    try:
        return args.func(args)
    except (ValueError, TypeError, RuntimeError, OSError) as exc:
        print(f"pyphongcl {args.command}: error: {exc}", file=sys.stderr)
        return 1


def run(argv=None):
    """The `pyphongcl` and `python -m pyphongcl` entry point: main(argv), then exit_quickly."""
    exit_quickly(main(argv))


def exit_quickly(code):
    """End the process with exit status `code` after the exit handlers (atexit: pyphongcl's
    kernel-cache records, logging's flush) and a flush of stdout and stderr, skipping the
    interpreter's finalisation: that took 45-50 ms of a 330 ms `pyphongcl render` (Zen 5),
    most of it the OpenCL drivers' teardown (PoCL's and its LLVM's destructors, one set per
    platform), none of it work a finished command needs. Where other non-daemon threads are
    alive (the normal exit joins them) or the status is not an int, the normal exit."""
    code = 0 if code is None else code
    run_exit_handlers = getattr(atexit, "_run_exitfuncs", None)
    joined = [t for t in threading.enumerate()
              if t is not threading.main_thread() and not t.daemon and t.is_alive()]
    if not isinstance(code, int) or joined or run_exit_handlers is None:
        sys.exit(code)
    run_exit_handlers()
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):   # a closed pipe: Python's own exit says 120
            code = code or 120
    os._exit(code)

