"""The frame-sequence commands on Dask (pyphongcl.sequence): `render-sequence` and
`shade-many`, added to a parser by register_cli."""

from __future__ import annotations

import sys

from .. import frame
from .arguments import DEFAULT_SIZE, _frame_options, _int_at_least, _vec3


def _common_options(p):
    """The options of render-sequence and shade-many."""
    p.add_argument("--out", "-o", required=True, metavar="DIR",
                   help="output directory (frame_0000.png, ...); created if missing")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_int_at_least(0), metavar="N",
                       help="worker processes of the embedded Dask cluster (default: one per "
                       "CPU core); 0 renders in this process without Dask")
    where.add_argument("--scheduler", metavar="ADDR",
                       help="address of a running Dask scheduler, e.g. tcp://host:8786 "
                       "(see docs/cluster.md)")
    p.add_argument("--pocl-threads", type=_int_at_least(1), metavar="N",
                   help="PoCL threads per worker of the embedded cluster (default: cores / "
                   "workers)")
    p.add_argument("--resume", action="store_true",
                   help="skip frames whose file already exists (complete: files are renamed "
                   "into place)")
    p.add_argument("--retries", type=_int_at_least(0), default=2,
                   help="reruns of a frame whose task fails (default 2)")
    p.add_argument("--format", choices=frame.FORMATS, default="png",
                   help="png (8-bit sRGB) or exr (linear float)")
    _frame_options(p)
    p.add_argument("--device", help="OpenCL device of every worker (PYPHONGCL_DEVICE syntax)")


def _run_command(name, args, make_job):
    from ..sequence import run_job

    kw = dict(resume=args.resume, progress=not args.quiet, retries=args.retries)
    if args.scheduler is not None:
        if args.pocl_threads is not None:
            print(f"pyphongcl {name}: error: --pocl-threads applies to the embedded cluster; "
                  "set POCL_MAX_PTHREAD_COUNT where the workers start", file=sys.stderr)
            return 1
        kw["scheduler"] = args.scheduler
    else:
        kw["workers"] = args.workers
        kw["pocl_threads"] = args.pocl_threads if args.workers != 0 else None
    try:
        job = make_job()
        result = run_job(job, **kw)
    except KeyboardInterrupt:
        print(f"pyphongcl {name}: interrupted; complete frames are kept (rerun with --resume)",
              file=sys.stderr)
        return 1
    except (ImportError, ValueError, TypeError, RuntimeError, OSError) as exc:
        print(f"pyphongcl {name}: error: {exc}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(result.summary())
    elif result.failed:
        for index, message in sorted(result.failed.items()):
            print(f"pyphongcl {name}: frame {index} failed: {message}", file=sys.stderr)
    return 0 if result.ok else 1


def _cmd_render_sequence(args):
    from ..sequence import sequence_job

    def make_job():
        return sequence_job(args.scene, out=args.out, frames=args.frames, path=args.path,
                            config=args.config, width=args.width, height=args.height,
                            lights=args.lights, spheres=args.spheres, seed=args.seed,
                            model=args.model, precision=args.precision, ambient=args.ambient,
                            energy_conserving=args.energy_conserving, format=args.format,
                            linear=args.linear, half=args.half, device=args.device)
    return _run_command("render-sequence", args, make_job)


def _cmd_shade_many(args):
    from ..sequence import gbuffer_job

    def make_job():
        return gbuffer_job(args.gbuffers, out=args.out, config=args.config, lights=args.lights,
                           seed=args.seed, layer=args.layer, material=args.material,
                           camera_position=args.camera_position, model=args.model,
                           precision=args.precision, ambient=args.ambient,
                           energy_conserving=args.energy_conserving, format=args.format,
                           linear=args.linear, half=args.half, device=args.device,
                           names=args.names)
    return _run_command("shade-many", args, make_job)


def register_cli(subparsers):
    """Add the render-sequence and shade-many subcommands to an argparse subparsers object;
    each sets func(args) -> exit code (0 ok, 1 failure). It imports nothing of
    pyphongcl.sequence: every command builds this parser, and only these two run a sequence."""
    r = subparsers.add_parser(
        "render-sequence", help="render a frame sequence (camera path / animated lights) "
        "on a Dask cluster",
        description="Render a sequence of frames with Dask: the built-in demo scene (or a mesh "
        "SCENE) along --path's cameras and lights, or orbiting the scene.")
    r.add_argument("scene", nargs="?", metavar="SCENE",
                   help="mesh file (OBJ, PLY, glTF, ...); default: the built-in demo scene")
    r.add_argument("--frames", type=_int_at_least(1), metavar="N",
                   help=f"number of frames (default: --path's count, else {frame.DEFAULT_FRAMES})")
    r.add_argument("--path", metavar="FILE",
                   help='JSON {"frames": [{"camera": {...}, "lights": [...]}, ...]}: per-frame '
                   "camera and lights (default: an orbit around the scene)")
    r.add_argument("--width", type=_int_at_least(1), default=DEFAULT_SIZE[0],
                   help="frame width")
    r.add_argument("--height", type=_int_at_least(1), default=DEFAULT_SIZE[1],
                   help="frame height")
    r.add_argument("--spheres", type=_int_at_least(1), default=9,
                   help="spheres of the demo scene")
    r.add_argument("--lights", type=_int_at_least(0), metavar="N",
                   help="coloured point lights scattered with --seed, as `pyphongcl render` "
                   "does; given, they win over the settings file's lights (default: the "
                   f"settings file's, else {frame.DEFAULT_LIGHTS})")
    _common_options(r)
    r.set_defaults(func=_cmd_render_sequence)

    s = subparsers.add_parser(
        "shade-many", help="shade many G-buffer EXR files on a Dask cluster",
        description="Shade G-buffer files (pyphongcl.io.read_gbuffer: pyphongcl's or "
        "Blender's EXR passes) with Dask, one frame per file.")
    s.add_argument("gbuffers", nargs="+", metavar="GBUFFER_FILES",
                   help="G-buffer EXR files, one frame each, in this order")
    s.add_argument("--layer", help="EXR layer holding the passes (default: the only one)")
    s.add_argument("--material", choices=("auto", "index"), default="auto",
                   help="per-pixel material passes (auto) or material ids into the "
                   "materials list (index)")
    s.add_argument("--names", choices=("index", "stem"), default="index",
                   help="output names: frame_0000.png, ... (index) or the input's name (stem)")
    s.add_argument("--camera-position", type=_vec3, metavar="X,Y,Z",
                   help="camera position, for files without a view pass or camera metadata "
                   "(default: the settings file's camera position)")
    s.add_argument("--lights", type=_int_at_least(0), metavar="N",
                   help="scatter this many coloured point lights over each G-buffer's bounds, "
                   "as `pyphongcl shade` does (wins over the settings file's lights)")
    _common_options(s)
    s.set_defaults(func=_cmd_shade_many)
    return r, s
