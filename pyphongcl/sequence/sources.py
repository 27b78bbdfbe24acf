"""Where a sequence's cameras and per-frame lights come from: orbits around the demo or a mesh,
and camera path files (render-sequence --path; format in pyphongcl.sequence's docstring)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import frame as fr
from ..config import ConfigError, _check_keys, parse_camera, parse_lights, read_json
from ..scene import Camera

PATH_KEYS = ("frames",)
FRAME_KEYS = ("camera", "lights")


def orbit_camera(centre, radius, height, angle, fov_y, width, height_px):
    """A Camera on the horizontal circle of `radius` around `centre`, `height` above it, at
    `angle` radians (0 = on the +z side), looking at `centre`."""
    c = np.asarray(centre, np.float64)
    pos = c + np.array([radius * math.sin(angle), height, radius * math.cos(angle)])
    return Camera(position=pos, look_at=c, fov_y=fov_y, width=width, height=height_px)


def orbit(frames, start, look_at, fov_y, width, height):
    """`frames` cameras orbiting `look_at` once (360 degrees), frame 0 at `start`."""
    start = np.asarray(start, np.float64)
    look_at = np.asarray(look_at, np.float64)
    off = start - look_at
    radius = math.hypot(off[0], off[2])
    if radius <= 1e-9:
        raise ValueError("orbit: the start point is straight above or below the centre")
    a0 = math.atan2(off[0], off[2])
    cams = [orbit_camera(look_at, radius, off[1], a0 + 2.0 * math.pi * i / frames, fov_y,
                         width, height) for i in range(frames)]
    if cams:  # exactly the start view (no rounding through the angle)
        cams[0] = Camera(start, look_at, fov_y=fov_y, width=width, height=height)
    return cams


def demo_orbit(frames, width=960, height=600, spheres=9, seed=0):
    """The demo scene's orbit: `frames` cameras around its default view's centre of interest,
    frame 0 at the default view (pyphongcl render's)."""
    cam = fr.demo_view(spheres, seed)
    return orbit(frames, cam.position, cam.look_at, cam.fov_y, width, height)


def mesh_orbit(mesh, frames, width=960, height=600, fov_y=fr.MESH_FOV):
    """Cameras orbiting a MeshScene: frame 0 is `pyphongcl render SCENE`'s default view
    (pyphongcl.frame.mesh_view: the whole bounding box in view), the others go round its
    centre at the same height and distance, so the box stays in view."""
    start = fr.mesh_view(mesh, width, height, fov_y)
    return orbit(frames, start.position, start.look_at, fov_y, width, height)


def load_path(path, width, height):
    """Read a --path file: a list of {"camera": Camera or None, "lights": list or None}."""
    path = Path(path)
    data = read_json(path, "camera path")
    try:
        _check_keys(str(path), data, PATH_KEYS)
        frames = data.get("frames")
        if not isinstance(frames, list) or not frames:
            raise ConfigError(f"{path}: \"frames\": expected a non-empty list of frames")
        out = []
        for i, entry in enumerate(frames):
            where = f"frames[{i}]"
            _check_keys(where, entry, FRAME_KEYS)
            cam = (parse_camera(entry["camera"], width, height, where=f"{where}.camera")
                   if "camera" in entry else None)
            lights = (parse_lights(entry["lights"], where=f"{where}.lights")
                      if "lights" in entry else None)
            out.append({"camera": cam, "lights": lights})
    except ConfigError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ConfigError(f"{path}: {exc}") from None
    return out
