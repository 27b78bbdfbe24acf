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
    pyphongcl --version            the version (pyphongcl.__version__)

render and shade take --precision auto [--tolerance X]: the cheapest precision mode whose
a-priori error bound is within X (Shader.shade's precision="auto"); the summary line says
which mode ran.

Settings files (camera, lights, materials, ambient light, background): see pyphongcl/config.py
and the README. Options given on the command line win over the settings file. Every command
makes its frames with pyphongcl.frame: the same defaults and the same --lights rule.

One module per command group: render, shade (one frame each, on one_frame's steps),
sequences (render-sequence, shade-many), tools (devices, kernels, bench); the options they
share in arguments.

Exit codes: 0 success, 1 failure (message on stderr), 2 bad command line.
"""

from __future__ import annotations

import argparse
import sys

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
