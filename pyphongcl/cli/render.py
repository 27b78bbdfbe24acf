"""`pyphongcl render`: the demo scene (ray-cast) or a mesh file (rasterised) as a G-buffer,
with optional shadow maps, shaded and written (`--list-materials`: the scene's materials
instead)."""

from __future__ import annotations

import dataclasses
import time

from .. import frame
from .arguments import DEFAULT_SIZE, _float_in, _int_at_least, _shading_options, _vec3
from .one_frame import _check_output, _options, _shade_and_write, _shader, _Steps


def _camera(args, cfg, default):
    """The camera, field by field: an option given on the command line wins, then the settings
    file's camera, then `default` (a function of (width, height, fov) giving a Camera: the
    demo's camera, or one that frames the whole scene)."""
    from ..config import parse_camera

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
        from ..scene import Camera

        return Camera(base.position, base.look_at, up=tuple(raw["up"]), fov_y=base.fov_y,
                      width=width, height=height)
    return base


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
    from ..scene import demo_materials

    t0 = time.perf_counter()
    if args.list_materials:
        cfg = frame.load_settings(args.config, shadows=True)
        if args.scene is None:
            base, names = demo_materials(), frame.DEMO_MATERIAL_NAMES
        else:
            from ..meshes import load_scene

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
        from ..meshes import load_scene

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
        from ..scene import demo_mesh

        steps.step("shadows")
        occluders = mesh if args.scene is not None else demo_mesh(args.spheres, args.seed)
        lights = frame.attach_shadows(shader, occluders, lights, flags, args.shadow_size)
    what += (f", {frame.describe_materials(names, replaced)}, "
             f"{frame.describe_lights(lights, demo_sun=args.scene is None and scattered)}")
    return _shade_and_write(args, shader, gbuf, materials, lights, options, steps, t0, what)


def add_parser(sub):
    """The render subcommand on `sub` (argparse subparsers); returns its parser."""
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
    return r
