"""The `pyphongcl` command (also `python -m pyphongcl`).

    pyphongcl render -o demo.png [--lights 64] [--precision fast] ...   shade the demo scene
    pyphongcl devices                                                   list OpenCL devices
    pyphongcl bench [--quick] ...                                       run the benchmark

Exit codes: 0 success, 1 failure (message on stderr), 2 bad command line.
"""

from __future__ import annotations

import argparse
import sys
import time


def _cmd_render(args):
    from .io import write_image
    from .scene import demo_scene
    from .shader import Shader

    t0 = time.perf_counter()
    gbuf, materials, lights, _ = demo_scene(args.width, args.height, lights=args.lights,
                                            spheres=args.spheres, seed=args.seed)
    shader = Shader()
    img = shader.shade(gbuf, materials, lights, ambient_light=(args.ambient,) * 3,
                       model=args.model, precision=args.precision,
                       background=(0.05, 0.06, 0.09), energy_conserving=args.energy_conserving)
    write_image(args.output, img, encoding="linear" if args.linear else "srgb")
    if not args.quiet:
        n_lights = sum(len(s) for s in lights)
        print(f"wrote {args.output}: {args.width}x{args.height}, {n_lights} lights, "
              f"{args.model}, {args.precision}, on {shader.device.name.strip()} "
              f"({time.perf_counter() - t0:.2f} s)")
    return 0


def _cmd_devices(args):
    from .device import describe_devices

    print(describe_devices())
    return 0


def _cmd_bench(args):
    try:
        from bench.__main__ import main as bench_main  # a source checkout
    except ImportError:
        from .bench.__main__ import main as bench_main  # the installed wheel
    return bench_main(args.bench_args)


def build_parser():
    from .variants import MODELS, PRECISIONS

    parser = argparse.ArgumentParser(prog="pyphongcl", description="Deferred Phong shading "
                                     "with many lights, in OpenCL.")
    sub = parser.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="shade the built-in demo scene (spheres on a plane) "
                       "and write an image")
    r.add_argument("-o", "--output", default="demo.png",
                   help="output file: .png (8-bit sRGB) or .exr (linear float)")
    r.add_argument("--width", type=int, default=960, help="image width in pixels")
    r.add_argument("--height", type=int, default=600, help="image height in pixels")
    r.add_argument("--lights", type=int, default=16,
                   help="number of coloured point lights scattered with --seed")
    r.add_argument("--spheres", type=int, default=9, help="number of spheres")
    r.add_argument("--seed", type=int, default=0, help="random seed of the scene")
    r.add_argument("--model", choices=MODELS, default="blinn-phong",
                   help="specular model")
    r.add_argument("--precision", choices=PRECISIONS, default="float32",
                   help="precision mode (see README: speed against accuracy)")
    r.add_argument("--ambient", type=float, default=0.25,
                   help="uniform ambient light intensity Ia (grey)")
    r.add_argument("--energy-conserving", action="store_true",
                   help="normalised diffuse and specular lobes")
    r.add_argument("--linear", action="store_true", help="write PNG without the sRGB curve")
    r.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    r.set_defaults(func=_cmd_render)

    d = sub.add_parser("devices", help="list OpenCL devices and the one pyphongcl would use")
    d.set_defaults(func=_cmd_devices)

    b = sub.add_parser("bench", help="run the benchmark (options: pyphongcl bench -- --help)",
                       add_help=False)
    b.add_argument("bench_args", nargs=argparse.REMAINDER)
    b.set_defaults(func=_cmd_bench)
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
        for name in ("width", "height", "spheres"):
            if getattr(args, name) < 1:
                parser.error(f"--{name} must be >= 1")
        if args.lights < 0:
            parser.error("--lights must be >= 0")
        if args.ambient < 0:
            parser.error("--ambient must be >= 0")
    try:
        return args.func(args)
    except (ValueError, TypeError, RuntimeError, OSError) as exc:
        print(f"pyphongcl {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
