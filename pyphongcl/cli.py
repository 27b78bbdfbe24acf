"""The `pyphongcl` command (also `python -m pyphongcl`).

    pyphongcl render [SCENE] -o out.png [--lights 64] [--config settings.json] ...
                                   the demo scene (no SCENE) or a mesh/scene file, rasterised
    pyphongcl shade GBUFFER.exr -o out.png [--config settings.json] ...
                                   a G-buffer EXR (e.g. from Blender) with lights/materials JSON
    pyphongcl devices              list OpenCL devices and the one that would be used
    pyphongcl bench [--quick] ...  run the benchmark (its options: pyphongcl bench --help)

Settings files (camera, lights, materials, ambient light, background): see pyphongcl/config.py
and the README. Options given on the command line win over the settings file.

Exit codes: 0 success, 1 failure (message on stderr), 2 bad command line.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


#: image size when neither the options nor the settings file give one
DEFAULT_SIZE = (960, 600)


def _vec3(text):
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected x,y,z numbers, got {text!r}") from None
    if len(vals) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers, got {text!r}")
    return vals


class _Steps:
    """A progress bar over the named steps of a command (tqdm), silent with --quiet."""

    def __init__(self, names, quiet):
        self.bar, self.started = None, False
        if not quiet:
            from tqdm import tqdm

            # disable=None: no bar when stderr is not a terminal (logs, pipes)
            self.bar = tqdm(total=len(names), unit="step", leave=False, file=sys.stderr,
                            disable=None,
                            bar_format="{desc:<12} {bar} {n_fmt}/{total_fmt}")

    def step(self, name):
        if self.bar is not None:
            if self.started:
                self.bar.update(1)
            self.started = True
            self.bar.set_description_str(name)

    def close(self):
        if self.bar is not None:
            self.bar.update(self.bar.total - self.bar.n)
            self.bar.close()


def _check_output(path):
    """Fail before the work, not after it: a writable folder and a known image extension."""
    from pathlib import Path

    from .io import _EIGHT_BIT

    path = Path(path)
    if path.suffix.lower() not in (".exr",) + _EIGHT_BIT:
        raise ValueError(f"{path}: unsupported image extension {path.suffix!r} (use .exr or "
                         ".png)")
    if not path.parent.resolve().is_dir():
        raise FileNotFoundError(f"{path}: folder {path.parent} does not exist")


def _settings(args):
    from .config import load_config

    return load_config(args.config) if args.config else {}


def _camera(args, cfg, default):
    """The camera, field by field: an option given on the command line wins, then the settings
    file's camera, then `default` (a function of (width, height, fov) giving a Camera: the
    demo's camera, or one that frames the whole scene)."""
    from .config import parse_camera

    raw = dict(cfg.get("camera", {}))
    for key, value in (("position", args.camera_position), ("look_at", args.look_at),
                       ("up", args.up), ("fov_y", args.fov), ("width", args.width),
                       ("height", args.height)):
        if value is not None:
            raw[key] = list(value) if isinstance(value, tuple) else value
    width, height = raw.get("width", DEFAULT_SIZE[0]), raw.get("height", DEFAULT_SIZE[1])
    if "position" in raw or "look_at" in raw:
        if "position" not in raw or "look_at" not in raw:
            raise ValueError("camera: a position needs a look_at point and the other way "
                             "round (--camera-position and --look-at, or the settings file)")
        return parse_camera(raw, width, height, where="camera (settings and options)")
    base = default(width, height, raw.get("fov_y"))
    if "up" in raw:
        from .scene import Camera

        return Camera(base.position, base.look_at, up=tuple(raw["up"]), fov_y=base.fov_y,
                      width=width, height=height)
    return base


def _shade_and_write(args, shader, gbuf, materials, lights, cfg, steps, t0, what):
    from .io import write_image

    ambient = (args.ambient,) * 3 if args.ambient is not None else cfg.get("ambient_light",
                                                                           (0.25,) * 3)
    background = cfg.get("background", (0.05, 0.06, 0.09))
    steps.step("shade")
    img = shader.shade(gbuf, materials, lights, ambient_light=ambient, model=args.model,
                       precision=args.precision, background=background,
                       energy_conserving=args.energy_conserving)
    steps.step("write")
    write_image(args.output, img, encoding="linear" if args.linear else "srgb",
                half=args.half)
    steps.close()
    if not args.quiet:
        n_lights = sum(len(s) for s in lights)
        print(f"wrote {args.output}: {gbuf.width}x{gbuf.height}, {what}, {n_lights} lights, "
              f"{args.model}, {args.precision}, on {shader.device.name.strip()} "
              f"({time.perf_counter() - t0:.2f} s)")
    return 0


def _cmd_render(args):
    from . import scene as scn
    from .shader import Shader

    t0 = time.perf_counter()
    _check_output(args.output)
    steps = _Steps(["load", "rasterize", "shade", "write"] if args.scene else
                   ["load", "shade", "write"], args.quiet)
    steps.step("load")
    cfg = _settings(args)
    shader = Shader()
    if args.scene is None:
        camera = _camera(args, cfg, lambda w, h, fov: scn.demo_camera(args.spheres, args.seed,
                                                                       w, h, fov or 50.0))
        gbuf, _ = scn.demo_gbuffer(camera.width, camera.height, args.spheres, args.seed, camera)
        materials = scn.demo_materials()
        lights = scn.demo_lights(args.lights, args.seed)
        what = "demo scene"
    else:
        from .meshes import load_scene

        mesh = load_scene(args.scene)
        lo, hi = mesh.bounds()
        camera = _camera(args, cfg, lambda w, h, fov: scn.frame_camera(lo, hi, w, h,
                                                                       fov or 45.0))
        steps.step("rasterize")
        gbuf = shader.rasterize(mesh, camera)
        materials = mesh.materials
        lights = [scn.scatter_lights(args.lights, lo, hi, args.seed)]
        what = f"{mesh.triangle_count} triangles"
    if "materials" in cfg:
        materials = cfg["materials"]
    if "lights" in cfg and args.lights_given is False:
        lights = cfg["lights"]
    return _shade_and_write(args, shader, gbuf, materials, lights, cfg, steps, t0, what)


def _cmd_shade(args):
    from .io import read_gbuffer
    from .shader import Shader

    t0 = time.perf_counter()
    _check_output(args.output)
    steps = _Steps(["read", "shade", "write"], args.quiet)
    steps.step("read")
    cfg = _settings(args)
    eye = args.camera_position
    if eye is None and "position" in cfg.get("camera", {}):
        from .config import parse_camera

        raw = dict(cfg["camera"])
        raw.setdefault("look_at", [0.0, 0.0, 0.0])  # only the position matters here
        eye = tuple(parse_camera(raw, 1, 1, where=f"{args.config}: camera").position)
    try:
        gbuf = read_gbuffer(args.gbuffer, layer=args.layer, material=args.material,
                            camera_position=eye)
    except ValueError as exc:
        if "camera_position=" not in str(exc):
            raise
        raise ValueError(f"{exc} (on the command line: --camera-position X,Y,Z, or a camera "
                         "position in the --config file)") from None
    if args.lights is not None:   # given: wins over the settings file's lights
        from .scene import scatter_lights

        valid = gbuf.valid_mask()
        pts = gbuf.position[valid] if valid.any() else np.zeros((1, 3))
        lights = [scatter_lights(args.lights, pts.min(axis=0), pts.max(axis=0), args.seed)]
    elif "lights" in cfg:
        lights = cfg["lights"]
    else:
        raise ValueError("no lights: give --lights N or a --config settings file with "
                         "\"lights\"")
    shader = Shader()
    return _shade_and_write(args, shader, gbuf, cfg.get("materials"), lights, cfg,
                            steps, t0, f"G-buffer {args.gbuffer}")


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


def _shading_options(p):
    from .variants import MODELS, PRECISIONS

    p.add_argument("-o", "--output", default="demo.png",
                   help="output file: .png (8-bit sRGB) or .exr (linear float)")
    p.add_argument("--config", metavar="JSON",
                   help="settings file: camera, lights, materials, ambient_light, background "
                        "(format in the README and pyphongcl/config.py)")
    p.add_argument("--model", choices=MODELS, default="blinn-phong",
                   help="specular model (default: blinn-phong)")
    p.add_argument("--precision", choices=PRECISIONS, default="float32",
                   help="precision mode (default: float32; see README: speed against accuracy)")
    p.add_argument("--ambient", type=float, default=None,
                   help="uniform ambient light intensity Ia (grey; default: the settings "
                        "file's ambient_light, else 0.25)")
    p.add_argument("--energy-conserving", action="store_true",
                   help="normalised diffuse and specular lobes")
    p.add_argument("--linear", action="store_true", help="write PNG without the sRGB curve")
    p.add_argument("--half", action="store_true", help="write EXR as half floats")
    p.add_argument("-q", "--quiet", action="store_true",
                   help="print nothing on success (no progress bar)")


def build_parser():
    parser = argparse.ArgumentParser(prog="pyphongcl", description="Deferred Phong shading "
                                     "with many lights, in OpenCL.")
    sub = parser.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="render the built-in demo scene (spheres on a plane) or "
                       "a mesh/scene file (OBJ+MTL, PLY, STL, glTF/GLB) and write an image",
                       description="Render a scene: rasterise it into a G-buffer on the "
                       "OpenCL device, shade it under many lights, write PNG or EXR.")
    r.add_argument("scene", nargs="?", default=None,
                   help="mesh or scene file; omitted: the built-in demo scene")
    _shading_options(r)
    r.add_argument("--width", type=int, default=None,
                   help=f"image width in pixels (default: the settings file's camera, else "
                        f"{DEFAULT_SIZE[0]})")
    r.add_argument("--height", type=int, default=None,
                   help=f"image height in pixels (default: the settings file's camera, else "
                        f"{DEFAULT_SIZE[1]})")
    r.add_argument("--lights", type=int, default=None,
                   help="number of coloured point lights scattered with --seed (default 16; "
                        "given, it wins over the settings file's lights)")
    r.add_argument("--seed", type=int, default=0, help="random seed of lights and demo scene")
    r.add_argument("--spheres", type=int, default=9, help="spheres of the demo scene")
    r.add_argument("--camera-position", type=_vec3, metavar="X,Y,Z",
                   help="camera position (with --look-at); default: the settings file's "
                        "camera, else the demo's or one that frames the whole scene")
    r.add_argument("--look-at", type=_vec3, metavar="X,Y,Z", help="point the camera looks at")
    r.add_argument("--up", type=_vec3, metavar="X,Y,Z",
                   help="camera up direction (default 0,1,0)")
    r.add_argument("--fov", type=float, default=None, help="vertical field of view, degrees "
                   "(default: the settings file's, else 50 for the demo, 45 for a scene file)")
    r.set_defaults(func=_cmd_render)

    s = sub.add_parser("shade", help="shade a G-buffer EXR with lights and materials from JSON",
                       description="Shade a G-buffer read from an EXR file (plain channel "
                       "names or Blender multilayer; see the README) with the lights and "
                       "materials of a settings file.")
    s.add_argument("gbuffer", help="G-buffer EXR file")
    _shading_options(s)
    s.add_argument("--layer", default=None, help="layer of a multilayer EXR (default: the one "
                   "holding Position and Normal)")
    s.add_argument("--material", choices=("auto", "index"), default="auto",
                   help="auto: a diffuse-colour pass becomes per-pixel diffuse; index: the "
                        "material index pass selects the settings file's materials")
    s.add_argument("--camera-position", type=_vec3, metavar="X,Y,Z", default=None,
                   help="camera position, when the file has no view pass or camera metadata")
    s.add_argument("--lights", type=int, default=None,
                   help="scatter this many coloured point lights over the G-buffer's bounds "
                        "(wins over the settings file's lights)")
    s.add_argument("--seed", type=int, default=0, help="random seed of --lights")
    s.set_defaults(func=_cmd_shade, output="shaded.png")

    d = sub.add_parser("devices", help="list OpenCL devices and the one pyphongcl would use")
    d.set_defaults(func=_cmd_devices)

    b = sub.add_parser("bench", help="run the benchmark (options: pyphongcl bench --help)",
                       add_help=False)
    b.add_argument("bench_args", nargs=argparse.REMAINDER)
    b.set_defaults(func=_cmd_bench)

    try:
        from . import sequence
    except ImportError:  # pragma: no cover - the module ships with the package
        sequence = None
    if sequence is not None:
        sequence.register_cli(sub)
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
        args.lights_given = args.lights is not None
        if args.lights is None:
            args.lights = 16
        for name in ("width", "height", "spheres"):
            if getattr(args, name) is not None and getattr(args, name) < 1:
                parser.error(f"--{name} must be >= 1")
        if (args.camera_position is None) != (args.look_at is None) and not args.config:
            parser.error("--camera-position and --look-at go together")
        if args.lights < 0:
            parser.error("--lights must be >= 0")
    if args.command in ("render", "shade"):
        if args.lights is not None and args.lights < 0:
            parser.error("--lights must be >= 0")
        if args.ambient is not None and args.ambient < 0:
            parser.error("--ambient must be >= 0")
        if getattr(args, "fov", None) is not None and not 0 < args.fov < 180:
            parser.error("--fov must be in (0, 180) degrees")
    try:
        return args.func(args)
    except (ValueError, TypeError, RuntimeError, OSError) as exc:
        print(f"pyphongcl {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
