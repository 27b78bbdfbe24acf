"""The commands around the renderer: `devices` (OpenCL devices), `kernels` (every kernel variant
as a file, pyphongcl.export) and `bench` (the benchmark)."""

from __future__ import annotations

import argparse


def _cmd_devices(args):
    from ..device import describe_devices

    print(describe_devices())
    return 0


def _cmd_kernels(args):
    from ..export import write

    names = write(args.out, args.only, args.target)
    print(f"wrote {len(names)} kernels (.cl + .opts) to {args.out}")
    return 0


def _cmd_bench(args):
    try:
        from bench.__main__ import main as bench_main  # a source checkout
    except ImportError:
        from ..bench.__main__ import main as bench_main  # the installed wheel
    return bench_main(args.bench_args, prog="pyphongcl bench")


def add_parsers(sub):
    """The devices, kernels and bench subcommands on `sub` (argparse subparsers)."""
    d = sub.add_parser("devices", help="list OpenCL devices and the one pyphongcl would use")
    d.set_defaults(func=_cmd_devices)

    k = sub.add_parser("kernels", help="write every representative kernel variant as a "
                       "self-contained NAME.cl with its build options in NAME.opts (for "
                       "offline compilers and driver bug reports)")
    k.add_argument("--out", required=True, help="output directory (created if missing)")
    k.add_argument("--target", choices=("cpu", "gpu"), default="cpu",
                   help="the kernels' shape (default cpu; see pyphongcl devices)")
    k.add_argument("--only", default=None, help="only kernels whose name contains this text")
    k.set_defaults(func=_cmd_kernels)

    b = sub.add_parser("bench", help="run the benchmark (options: pyphongcl bench --help)",
                       add_help=False)
    b.add_argument("bench_args", nargs=argparse.REMAINDER)
    b.set_defaults(func=_cmd_bench)
