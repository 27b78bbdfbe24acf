"""One frame, as every command makes it: `pyphongcl render` and `pyphongcl shade` make one,
the sequence workers (`render-sequence`, `shade-many`: pyphongcl.sequence) one per task. The
defaults of all four commands are here, once.

    settings = load_settings("settings.json")           # {} for None; a dict passes through
    options = shading(settings, ambient=0.3, model="phong")
    materials, lights = demo_materials_and_lights(settings, count=None, seed=0)
    img = shade(shader, gbuf, materials, lights, options)
    write("out.png", img, options)

Settings and options
--------------------
An option given (not None) wins over the settings file (pyphongcl.config), which wins over the
defaults: ambient light 0.25 (grey), background (0.05, 0.06, 0.09), Blinn-Phong, float32,
sRGB 8-bit PNG (or linear float EXR), 960x600. The settings file's materials replace the
scene's (the demo's, a mesh's own; a G-buffer file's per-pixel passes).

Lights (--lights N)
-------------------
The same rule everywhere (choose_lights): `count` (--lights N, given) coloured point lights
win over the settings file's lights; without either, a scene (render, render-sequence) gets
DEFAULT_LIGHTS of them and a G-buffer file (shade, shade-many) is an error. The N lights are
scattered over the frame's scene: the demo's own (pyphongcl.scene.demo_lights, with its dim
directional light), a mesh's bounding box (mesh_lights), a G-buffer's valid positions
(gbuffer_lights: shade-many scatters them over each file, as `pyphongcl shade FILE` does).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import io, scene
from .config import load_config, parse_camera
from .variants import MODELS, PRECISIONS

DEFAULT_SIZE = (960, 600)
DEFAULT_LIGHTS = 16
DEFAULT_AMBIENT = 0.25
DEFAULT_BACKGROUND = (0.05, 0.06, 0.09)
DEFAULT_MODEL = "blinn-phong"
DEFAULT_PRECISION = "float32"
#: vertical fields of view (degrees) of the default cameras
DEMO_FOV, MESH_FOV = 50.0, 45.0
#: image formats of frames named by a format (sequences); PNG is 8-bit sRGB, EXR linear float
FORMATS = ("png", "exr")


def rgb3(name, value):
    """A number (grey) or three finite numbers, as a tuple of three floats."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (float(value),) * 3
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected a number or [r, g, b], got {value!r}")
    return tuple(float(v) for v in arr)


def load_settings(config):
    """The settings: {} for None, a dict as it is (load_config's), else the JSON file read."""
    if config is None:
        return {}
    if isinstance(config, dict):
        return config
    return load_config(config)


def check_format(fmt):
    if fmt not in FORMATS:
        raise ValueError(f"format: expected one of {', '.join(FORMATS)}, got {fmt!r}")


# ---------------------------------------------------------------------------------------------
# shading options
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Shading:
    """How a frame is shaded and written (Shader.shade's and write_image's options)."""

    ambient_light: tuple = (DEFAULT_AMBIENT,) * 3
    background: tuple = DEFAULT_BACKGROUND
    model: str = DEFAULT_MODEL
    precision: str = DEFAULT_PRECISION
    energy_conserving: bool = False
    encoding: str = "srgb"
    half: bool = False


def shading(settings, *, ambient=None, background=None, model=DEFAULT_MODEL,
            precision=DEFAULT_PRECISION, energy_conserving=False, linear=False, half=False):
    """The Shading of a frame: `ambient`, `background` (a number or RGB) win over the
    settings file's ambient_light and background; model and precision are checked here (once,
    not per frame on the workers)."""
    if model not in MODELS:
        raise ValueError(f"model: expected one of {', '.join(MODELS)}, got {model!r}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision: expected one of {', '.join(PRECISIONS)}, got "
                         f"{precision!r}")
    ambient_light = (rgb3("ambient", ambient) if ambient is not None
                     else tuple(settings.get("ambient_light", (DEFAULT_AMBIENT,) * 3)))
    bg = (rgb3("background", background) if background is not None
          else tuple(settings.get("background", DEFAULT_BACKGROUND)))
    return Shading(ambient_light=ambient_light, background=bg, model=model,
                   precision=precision, energy_conserving=bool(energy_conserving),
                   encoding="linear" if linear else "srgb", half=bool(half))


# ---------------------------------------------------------------------------------------------
# materials and lights
# ---------------------------------------------------------------------------------------------
NO_LIGHTS = ("no lights: shading a G-buffer file needs lights: give --lights N (lights=N) or a "
             "settings file (--config) with \"lights\"")


def require_lights(given, count):
    """The G-buffer commands' check, before any work: lights from the settings file
    (`given`) or a number of them (`count`)."""
    if given is None and count is None:
        raise ValueError(NO_LIGHTS)


def choose_lights(given, count, scatter, default=DEFAULT_LIGHTS):
    """The lights of a frame: scatter(count) when `count` (--lights N) is given, else `given`
    (the settings file's lights, None when it has none), else scatter(default); default=None
    (a G-buffer file): an error instead."""
    if count is not None:
        return scatter(int(count))
    if given is not None:
        return given
    if default is None:
        require_lights(given, count)
    return scatter(default)


def choose_materials(settings, default):
    """The settings file's materials, else `default` (the scene's; None: per-pixel passes)."""
    return settings.get("materials", default)


def mesh_lights(mesh, count=DEFAULT_LIGHTS, seed=0):
    """`count` coloured point lights over a MeshScene's bounding box
    (pyphongcl.scene.scatter_lights)."""
    lo, hi = mesh.bounds()
    return [scene.scatter_lights(count, lo, hi, seed)]


def gbuffer_lights(gbuf, count=DEFAULT_LIGHTS, seed=0):
    """`count` coloured point lights over the box of a GBuffer's valid positions (the origin
    when it has none)."""
    valid = gbuf.valid_mask()
    pts = gbuf.position[valid] if valid.any() else np.zeros((1, 3))
    return [scene.scatter_lights(count, pts.min(axis=0), pts.max(axis=0), seed)]


def demo_materials_and_lights(settings, count=None, seed=0):
    """(materials, lights) of the demo scene under the settings and --lights `count`."""
    return (choose_materials(settings, scene.demo_materials()),
            choose_lights(settings.get("lights"), count, lambda n: scene.demo_lights(n, seed)))


def mesh_materials_and_lights(settings, mesh, count=None, seed=0):
    """(materials, lights) of a MeshScene under the settings and --lights `count`."""
    return (choose_materials(settings, mesh.materials),
            choose_lights(settings.get("lights"), count, lambda n: mesh_lights(mesh, n, seed)))


# ---------------------------------------------------------------------------------------------
# cameras and G-buffers
# ---------------------------------------------------------------------------------------------
def demo_view(spheres=9, seed=0, width=DEFAULT_SIZE[0], height=DEFAULT_SIZE[1], fov_y=None):
    """The demo's default camera (fov_y None: DEMO_FOV)."""
    return scene.demo_camera(spheres, seed, width, height, DEMO_FOV if fov_y is None else fov_y)


def mesh_view(mesh, width=DEFAULT_SIZE[0], height=DEFAULT_SIZE[1], fov_y=None):
    """A mesh's default camera: its whole bounding box in view (fov_y None: MESH_FOV)."""
    lo, hi = mesh.bounds()
    return scene.frame_camera(lo, hi, width, height, MESH_FOV if fov_y is None else fov_y)


def demo_gbuffer(camera, spheres=9, seed=0):
    """The demo scene ray-cast for `camera`."""
    return scene.demo_gbuffer(camera.width, camera.height, spheres, seed, camera=camera)[0]


def gbuffer_eye(settings, camera_position=None, where="camera"):
    """The camera position for G-buffer files without a view pass or camera metadata:
    `camera_position` when given, else the settings file's camera position, else None."""
    if camera_position is not None:
        return rgb3("camera_position", camera_position)
    raw = dict(settings.get("camera", {}))
    if "position" not in raw:
        return None
    raw.setdefault("look_at", [0.0, 0.0, 0.0])  # only the position matters here
    return tuple(parse_camera(raw, 1, 1, where=where).position)


def read_gbuffer(path, layer=None, material="auto", camera_position=None):
    """pyphongcl.io.read_gbuffer, its missing-camera error saying how to give one."""
    try:
        return io.read_gbuffer(path, layer, material=material, camera_position=camera_position)
    except ValueError as exc:
        if "camera_position=" not in str(exc):
            raise
        raise ValueError(f"{exc} (on the command line: --camera-position X,Y,Z, or a camera "
                         "position in the --config file)") from None


# ---------------------------------------------------------------------------------------------
# shade and write
# ---------------------------------------------------------------------------------------------
def shade(shader, gbuf, materials, lights, options):
    """The (H, W, 3) float32 image; `options`: a Shading (or an object with its attributes,
    such as a sequence's SceneData)."""
    return shader.shade(gbuf, materials, lights, ambient_light=options.ambient_light,
                        model=options.model, precision=options.precision,
                        background=options.background,
                        energy_conserving=options.energy_conserving)


def write(path, img, options):
    """Write the image (the format from the suffix; options' encoding and half)."""
    return io.write_image(path, img, encoding=options.encoding, half=options.half)
