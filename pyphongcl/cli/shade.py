"""`pyphongcl shade`: one G-buffer EXR file shaded with a settings file's lights and materials,
and written."""

from __future__ import annotations

import time

from .. import frame
from ..io.gbuffer_files import CHANNEL_FIELDS
from .arguments import _int_at_least, _shading_options, _vec3
from .one_frame import _check_output, _options, _shade_and_write, _shader, _Steps


def _cmd_shade(args):
    t0 = time.perf_counter()
    _check_output(args.output)
    steps = _Steps(["read", "shade", "write"], args.quiet)
    steps.step("read")
    cfg = frame.load_settings(args.config)
    options = _options(args, cfg)
    eye = frame.gbuffer_eye(cfg, args.camera_position, where=f"{args.config}: camera")
    gbuf = frame.read_gbuffer_for_command(args.gbuffer, layer=args.layer,
                                          material=args.material, camera_position=eye,
                                          channels=dict(args.channel) or None)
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


def _channel(text):
    """--channel FIELD=NAME -> (field, name)."""
    import argparse

    field, eq, name = text.partition("=")
    if not eq or not name or field not in CHANNEL_FIELDS:
        raise argparse.ArgumentTypeError(f"expected FIELD=NAME with FIELD one of "
                                         f"{', '.join(CHANNEL_FIELDS)}, got {text!r}")
    return field, name


def add_parser(sub):
    """The shade subcommand on `sub` (argparse subparsers); returns its parser."""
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
                   help="auto (default): the file's per-pixel passes (a diffuse-colour pass "
                        "becomes per-pixel diffuse) over the settings file's materials, "
                        "selected by the file's material index pass where it has one "
                        "(material_id, Blender's IndexMA); index: the index pass alone "
                        "selects the materials, no per-pixel passes")
    s.add_argument("--channel", action="append", default=[], metavar="FIELD=NAME",
                   type=_channel,
                   help="read G-buffer field FIELD from channel(s) NAME (e.g. position=pp "
                        "for pp.X/Y/Z, as a Mitsuba aov integrator names them); repeatable. "
                        "Fields: " + ", ".join(CHANNEL_FIELDS))
    s.add_argument("--camera-position", type=_vec3, metavar="X,Y,Z", default=None,
                   help="camera position, when the file has no view pass or camera metadata")
    s.add_argument("--lights", type=_int_at_least(0), default=None, metavar="N",
                   help="scatter this many coloured point lights over the G-buffer's bounds "
                        "(wins over the settings file's lights)")
    s.set_defaults(func=_cmd_shade)
    return s
