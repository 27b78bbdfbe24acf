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

Settings files (camera, lights, materials, ambient light, background): see pyphongcl/config.py
and the README. Options given on the command line win over the settings file. Every command
makes its frames with pyphongcl.frame: the same defaults and the same --lights rule.

Exit codes: 0 success, 1 failure (message on stderr), 2 bad command line.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time

from . import frame
from .variants import MODELS, PRECISIONS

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

    from .io import EIGHT_BIT_SUFFIXES

    path = Path(path)
    if path.suffix.lower() not in (".exr",) + EIGHT_BIT_SUFFIXES:
        raise ValueError(f"{path}: unsupported image extension {path.suffix!r} (use .exr or "
                         ".png)")
    if not path.parent.resolve().is_dir():
        raise FileNotFoundError(f"{path}: folder {path.parent} does not exist")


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


def _shader(args):
    """The Shader on --device (PYPHONGCL_DEVICE syntax), else pyphongcl's default device."""
    from . import Shader

    return Shader(args.device)


def _options(args, cfg):
    """The frame's Shading from the settings file and the options (pyphongcl.frame)."""
    return frame.shading(cfg, ambient=args.ambient, model=args.model, precision=args.precision,
                         energy_conserving=args.energy_conserving, linear=args.linear,
                         half=args.half)


def _shade_and_write(args, shader, gbuf, materials, lights, options, steps, t0, what):
    """`what`: the scene, its materials and lights as the summary line says them."""
    steps.step("shade")
    img = frame.shade(shader, gbuf, materials, lights, options)
    steps.step("write")
    frame.write(args.output, img, options, exposure=args.exposure, tonemap=args.tonemap,
                alpha=frame.coverage(gbuf) if args.alpha else None)
    steps.close()
    if not args.quiet:
        tone = "" if args.exposure == 0 and args.tonemap == "clamp" else (
            f", exposure {args.exposure:+g}, {args.tonemap}")
        print(f"wrote {args.output}: {gbuf.width}x{gbuf.height}, {what}, {args.model}, "
              f"{args.precision}{tone}{', alpha' if args.alpha else ''}, on "
              f"{shader.device.name.strip()} ({time.perf_counter() - t0:.2f} s)")
    return 0


def _list_materials(materials, names, replaced):
    """`render --list-materials`: one line per material, in id order."""
    for i, (name, m) in enumerate(zip(names, materials)):
        def col(v):
            return ",".join(f"{x:g}" for x in v)
        print(f"{i:3d}  {name:<20s} diffuse {col(m.diffuse)}  specular {col(m.specular)}  "
              f"ambient {col(m.ambient)}  shininess {m.shininess:g}"
              f"{'  (settings file)' if i in replaced else ''}")
    return 0


def _cmd_render(args):
    from .scene import demo_materials

    t0 = time.perf_counter()
    if args.list_materials:
        cfg = frame.load_settings(args.config, shadows=True)
        if args.scene is None:
            base, names = demo_materials(), frame.DEMO_MATERIAL_NAMES
        else:
            from .meshes import load_scene

            mesh = load_scene(args.scene)
            base, names = mesh.materials, mesh.material_names
        return _list_materials(*frame.apply_materials(cfg, base, names))
    _check_output(args.output)
    cfg = frame.load_settings(args.config, shadows=True)
    shadowing = args.shadows or any(cfg.get("shadows") or ())
    steps = _Steps(["load"] + (["rasterize"] if args.scene else [])
                   + (["shadows"] if shadowing else []) + ["shade", "write"], args.quiet)
    steps.step("load")
    options = _options(args, cfg)
    shader = _shader(args)
    scattered = args.lights is not None or cfg.get("lights") is None
    if args.scene is None:
        camera = _camera(args, cfg, lambda w, h, fov: frame.demo_view(args.spheres, args.seed,
                                                                      w, h, fov))
        gbuf = frame.demo_gbuffer(camera, args.spheres, args.seed)
        _, lights = frame.demo_materials_and_lights(cfg, args.lights, args.seed)
        materials, names, replaced = frame.apply_materials(
            cfg, demo_materials(), frame.DEMO_MATERIAL_NAMES)
        what = "demo scene"
    else:
        from .meshes import load_scene

        mesh = load_scene(args.scene)
        camera = _camera(args, cfg, lambda w, h, fov: frame.mesh_view(mesh, w, h, fov))
        _, lights = frame.mesh_materials_and_lights(cfg, mesh, args.lights, args.seed)
        materials, names, replaced = frame.apply_materials(cfg, mesh.materials,
                                                           mesh.material_names)
        # the rasteriser multiplies textures by the materials' diffuse colours: give it the
        # settings file's materials too, not only the shading pass
        mesh = dataclasses.replace(mesh, materials=list(materials))
        steps.step("rasterize")
        gbuf = shader.rasterize(mesh, camera)
        what = f"{mesh.triangle_count} triangles"
    if args.shadows and not (args.scene is None and scattered):
        raise ValueError("--shadows: the demo's sun casts them, and this frame has none (a "
                         "scene file, or the settings file's lights): give light groups "
                         "\"shadows\": true in the settings file (--config) instead")
    flags = frame.shadow_flags(cfg, lights, demo_sun=args.shadows)
    if any(flags):   # shadow maps of the scene (the demo: its spheres as meshes)
        from .scene import demo_mesh

        steps.step("shadows")
        occluders = mesh if args.scene is not None else demo_mesh(args.spheres, args.seed)
        lights = frame.attach_shadows(shader, occluders, lights, flags, args.shadow_size)
    what += (f", {frame.describe_materials(names, replaced)}, "
             f"{frame.describe_lights(lights, demo_sun=args.scene is None and scattered)}")
    return _shade_and_write(args, shader, gbuf, materials, lights, options, steps, t0, what)


def _cmd_shade(args):
    t0 = time.perf_counter()
    _check_output(args.output)
    steps = _Steps(["read", "shade", "write"], args.quiet)
    steps.step("read")
    cfg = frame.load_settings(args.config)
    options = _options(args, cfg)
    eye = frame.gbuffer_eye(cfg, args.camera_position, where=f"{args.config}: camera")
    gbuf = frame.read_gbuffer(args.gbuffer, layer=args.layer, material=args.material,
                              camera_position=eye)
    lights = frame.choose_lights(cfg.get("lights"), args.lights,
                                 lambda n: frame.gbuffer_lights(gbuf, n, args.seed),
                                 default=None)
    shader = _shader(args)
    materials, names, _ = frame.apply_materials(cfg, None)
    what = (f"G-buffer {args.gbuffer}, "
            + (frame.describe_materials(names) + " from the settings file" if materials
               else "the default material (no materials in the settings)")
            + f", {frame.describe_lights(lights)}")
    return _shade_and_write(args, shader, gbuf, materials, lights, options, steps, t0, what)


def _cmd_devices(args):
    from .device import describe_devices

    print(describe_devices())
    return 0


def _cmd_kernels(args):
    from .export import write

    names = write(args.out, args.only, args.target)
    print(f"wrote {len(names)} kernels (.cl + .opts) to {args.out}")
    return 0


def _cmd_bench(args):
    try:
        from bench.__main__ import main as bench_main  # a source checkout
    except ImportError:
        from .bench.__main__ import main as bench_main  # the installed wheel
    return bench_main(args.bench_args, prog="pyphongcl bench")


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
    p.add_argument("--precision", choices=PRECISIONS, default=frame.DEFAULT_PRECISION,
                   help=f"precision mode (default: {frame.DEFAULT_PRECISION}; see README: "
                        "speed against accuracy)")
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
    p.add_argument("--alpha", action="store_true",
                   help="write coverage as alpha (RGBA: 1 on surfaces, 0 on background, from "
                        "the G-buffer's valid pixels)")
    _frame_options(p)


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
    _shading_options(r, "demo.png")
    r.add_argument("--list-materials", action="store_true",
                   help="print the scene's materials in id order (names as the settings "
                        "file's named materials match them; with --config, after its "
                        "overrides) and exit")
    r.add_argument("--width", type=_int_at_least(1), default=None,
                   help=f"image width in pixels (default: the settings file's camera, else "
                        f"{DEFAULT_SIZE[0]})")
    r.add_argument("--height", type=_int_at_least(1), default=None,
                   help=f"image height in pixels (default: the settings file's camera, else "
                        f"{DEFAULT_SIZE[1]})")
    r.add_argument("--lights", type=_int_at_least(0), default=None, metavar="N",
                   help=f"number of coloured point lights scattered with --seed (default: the "
                        f"settings file's lights, else {frame.DEFAULT_LIGHTS}; given, it wins "
                        "over the settings file's lights)")
    r.add_argument("--spheres", type=_int_at_least(1), default=9,
                   help="spheres of the demo scene (default 9)")
    r.add_argument("--shadows", action="store_true",
                   help="the demo's sun casts shadows (a shadow map of its spheres); for a "
                        "scene file's or the settings file's lights, \"shadows\": true on "
                        "their groups in --config")
    r.add_argument("--shadow-size", type=_int_at_least(16), default=frame.DEFAULT_SHADOW_SIZE,
                   metavar="N", help=f"texels per side of each shadow map (default "
                                     f"{frame.DEFAULT_SHADOW_SIZE})")
    r.add_argument("--camera-position", type=_vec3, metavar="X,Y,Z",
                   help="camera position (with --look-at); default: the settings file's "
                        "camera, else the demo's or one that frames the whole scene")
    r.add_argument("--look-at", type=_vec3, metavar="X,Y,Z", help="point the camera looks at")
    r.add_argument("--up", type=_vec3, metavar="X,Y,Z",
                   help="camera up direction (default 0,1,0)")
    r.add_argument("--fov", type=_float_in(0, 180), default=None,
                   help="vertical field of view, degrees, in (0, 180) "
                   "(default: the settings file's, else 50 for the demo, 45 for a scene file)")
    r.set_defaults(func=_cmd_render)

    s = sub.add_parser("shade", help="shade a G-buffer EXR with lights and materials from JSON",
                       description="Shade a G-buffer read from an EXR file (plain channel "
                       "names or Blender multilayer; see the README) with the lights and "
                       "materials of a settings file. Without materials there, every pixel "
                       "gets the default material (pp.Material(): kd 0.8 grey), except the "
                       "file's own per-pixel passes.")
    s.add_argument("gbuffer", help="G-buffer EXR file")
    _shading_options(s, "shaded.png")
    s.add_argument("--layer", default=None, help="layer of a multilayer EXR (default: the one "
                   "holding Position and Normal)")
    s.add_argument("--material", choices=("auto", "index"), default="auto",
                   help="auto: a diffuse-colour pass becomes per-pixel diffuse; index: the "
                        "material index pass selects the settings file's materials")
    s.add_argument("--camera-position", type=_vec3, metavar="X,Y,Z", default=None,
                   help="camera position, when the file has no view pass or camera metadata")
    s.add_argument("--lights", type=_int_at_least(0), default=None, metavar="N",
                   help="scatter this many coloured point lights over the G-buffer's bounds "
                        "(wins over the settings file's lights)")
    s.set_defaults(func=_cmd_shade)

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

    register_cli(sub)
    #: the subcommands' parsers, for their own usage in errors found after parsing
    parser.commands = {"render": r, "shade": s}
    return parser


# ---------------------------------------------------------------------------------------------
# frame sequences on Dask (pyphongcl.sequence)
# ---------------------------------------------------------------------------------------------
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
    from .sequence import run_job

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
    from .sequence import sequence_job

    def make_job():
        return sequence_job(args.scene, out=args.out, frames=args.frames, path=args.path,
                            config=args.config, width=args.width, height=args.height,
                            lights=args.lights, spheres=args.spheres, seed=args.seed,
                            model=args.model, precision=args.precision, ambient=args.ambient,
                            energy_conserving=args.energy_conserving, format=args.format,
                            linear=args.linear, half=args.half, device=args.device)
    return _run_command("render-sequence", args, make_job)


def _cmd_shade_many(args):
    from .sequence import gbuffer_job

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
    each sets func(args) -> exit code (0 ok, 1 failure)."""
    from .sequence import DEFAULT_FRAMES

    r = subparsers.add_parser(
        "render-sequence", help="render a frame sequence (camera path / animated lights) "
        "on a Dask cluster",
        description="Render a sequence of frames with Dask: the built-in demo scene (or a mesh "
        "SCENE) along --path's cameras and lights, or orbiting the scene.")
    r.add_argument("scene", nargs="?", metavar="SCENE",
                   help="mesh file (OBJ, PLY, glTF, ...); default: the built-in demo scene")
    r.add_argument("--frames", type=_int_at_least(1), metavar="N",
                   help=f"number of frames (default: --path's count, else {DEFAULT_FRAMES})")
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


if __name__ == "__main__":
    sys.exit(main())
