"""One frame, as every command makes it: `pyphongcl render` and `pyphongcl shade` make one,
the sequence workers (`render-sequence`, `shade-many`: pyphongcl.sequence) one per task. The
defaults of all four commands are here, once.

    settings = load_settings("settings.json")           # {} for None; a dict passes through
    options = shading(settings, ambient=0.3, model="phong")
    materials, lights = demo_materials_and_lights(settings, count=None, seed=0)
    img = shade_with_options(shader, gbuf, materials, lights, options)
    write("out.png", img, options)

Settings and options
--------------------
An option given (not None) wins over the settings file (pyphongcl.config), which wins over the
defaults: ambient light 0.25 (grey), background (0.05, 0.06, 0.09), Blinn-Phong, float32,
sRGB 8-bit PNG (or linear float EXR), 960x600.

Materials (apply_materials)
---------------------------
The settings file's materials override the scene's (the demo's: DEMO_MATERIAL_NAMES; a mesh's
own, named as in its file): an entry with a "name" replaces the scene's material of that name
(case as written; an unknown name is an error that lists the scene's names), an entry without
one replaces the material of its position in the list (id i: entry i, as ids index the list);
the scene's other materials stay. A G-buffer file (shade, shade-many) has no material names:
the settings file's list is its table, in order, indexed by the file's material index pass;
without one, every pixel gets the default material pp.Material() (materials=None, as in the
API). Several materials for a file without an index pass are an error
(GBuffer.check_materials in shade_with_options), not a silent material 0.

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
from pathlib import Path

import numpy as np

from . import io, scene
from .config import ConfigError, load_config, parse_camera
from .lights import DirectionalLights, PointLights, SpotLights
from .materials import Material
from .precision import DEFAULT_TOLERANCE
from .variants import MODELS, PRECISIONS

DEFAULT_SIZE = (960, 600)
#: texels per side of the shadow maps the commands make (--shadow-size)
DEFAULT_SHADOW_SIZE = 2048
DEFAULT_LIGHTS = 16
DEFAULT_AMBIENT = 0.25
DEFAULT_BACKGROUND = (0.05, 0.06, 0.09)
DEFAULT_MODEL = "blinn-phong"
DEFAULT_PRECISION = "float32"
#: frames of a sequence without a camera path (render-sequence --frames)
DEFAULT_FRAMES = 64
#: vertical fields of view (degrees) of the default cameras
DEMO_FOV, MESH_FOV = 50.0, 45.0
#: image formats of frames named by a format (sequences); PNG is 8-bit sRGB, EXR linear float
FORMATS = ("png", "exr")
#: names of the demo's materials (pyphongcl.scene.demo_materials), in id order: the plane,
#: then the five sphere materials
DEMO_MATERIAL_NAMES = ("floor", "red", "green", "blue", "gold", "silver")


def rgb3(name, value):
    """A number (grey) or three finite numbers, as a tuple of three floats."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (float(value),) * 3
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        shown = value.tolist() if isinstance(value, np.ndarray) else value
        raise ValueError(f"{name}: expected a number or [r, g, b], got {shown!r}")
    return tuple(float(v) for v in arr)


def load_settings(config, shadows=False):
    """The settings: {} for None, a dict as it is (load_config's), else the JSON file read.
    shadows: whether the caller makes shadow maps (attach_shadows: `pyphongcl render`); where
    not, light groups with "shadows": true are an error (G-buffer files and sequences)."""
    if config is None:
        return {}
    out = config if isinstance(config, dict) else load_config(config)
    if not shadows and any(out.get("shadows") or ()):
        where = f"{out['source']}: " if "source" in out else ""
        raise ConfigError(f"{where}lights: \"shadows\": true needs a scene to cast them; only "
                          "`pyphongcl render` makes shadow maps (not `shade`, `shade-many` or "
                          "`render-sequence`)")
    return out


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


#: the precision modes of the commands: Shader.shade's, and "auto" (the cheapest mode whose
#: error bound is within the tolerance)
COMMAND_PRECISIONS = tuple(PRECISIONS) + ("auto",)


def check_tolerance(precision, tolerance):
    """`tolerance` (None, or a finite number > 0 with precision "auto") as a float or None;
    a ValueError naming tolerance otherwise."""
    if tolerance is None:
        return None
    if precision != "auto":
        raise ValueError(f"tolerance: only with precision 'auto' (got precision "
                         f"{precision!r}, which runs as asked)")
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float, np.number)):
        raise ValueError(f"tolerance: expected a number > 0, got {tolerance!r}")
    value = float(tolerance)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"tolerance: expected a finite number > 0 (the largest absolute "
                         f"error in any channel, linear units), got {value!r}")
    return value


def shading(settings, *, ambient=None, background=None, model=DEFAULT_MODEL,
            precision=DEFAULT_PRECISION, energy_conserving=False, linear=False, half=False):
    """The Shading of a frame: `ambient`, `background` (a number or RGB) win over the
    settings file's ambient_light and background; model and precision (a mode of
    COMMAND_PRECISIONS) are checked here (once, not per frame on the workers). precision
    "auto"'s tolerance travels beside it (check_tolerance, shade_with_options)."""
    if model not in MODELS:
        raise ValueError(f"model: expected one of {', '.join(MODELS)}, got {model!r}")
    if precision not in COMMAND_PRECISIONS:
        raise ValueError(f"precision: expected one of {', '.join(COMMAND_PRECISIONS)}, got "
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


def _names(names, count):
    names = list(names or [])
    return names + [f"material{i}" for i in range(len(names), count)]


def _name_list(names, limit=40):
    shown = ", ".join(f"{i} {n!r}" for i, n in enumerate(names[:limit]))
    more = f", ... ({len(names) - limit} more)" if len(names) > limit else ""
    return (shown + more) if names else "none"


def apply_materials(settings, materials, names=None, where=None):
    """The frame's material table under the settings file's "materials" (see the module
    docstring): returns (materials, names, replaced), `replaced` the set of ids the settings
    file set. `materials`: the scene's list (None: a G-buffer file, no scene materials);
    `names`: the scene's material names in id order (default material0, material1, ...)."""
    given = settings.get("materials")
    if where is None:
        where = (f"{settings['source']}: " if "source" in settings else "") + "materials"
    if given is None:
        mats = None if materials is None else list(materials)
        return mats, _names(names, 0 if mats is None else len(mats)), set()
    given_names = settings.get("material_names") or [None] * len(given)
    if materials is None:   # a G-buffer file: the list is the table ([]: none, the default)
        if not given:
            return None, [], set()
        return (list(given), [n or f"material{i}" for i, n in enumerate(given_names)],
                set(range(len(given))))
    table = list(materials)
    table_names = _names(names, len(table))
    owner = {}              # scene id -> the settings entry that replaces it
    for i, (mat, name) in enumerate(zip(given, given_names)):
        if name is None:
            targets = [i]
        else:
            targets = [j for j, n in enumerate(table_names) if n == name]
            if not targets:
                raise ConfigError(f"{where}[{i}].name: the scene has no material {name!r}; its "
                                  f"materials, by id: {_name_list(table_names)}")
        for j in targets:
            if j in owner:
                raise ConfigError(f"{where}[{owner[j]}] and [{i}] both replace material {j} "
                                  f"({table_names[j]!r})")
            owner[j] = i
            if j == len(table):     # unnamed entries past the scene's: more ids
                table.append(mat)
                table_names.append(f"material{j}")
            elif j > len(table):
                table.extend([Material()] * (j - len(table)) + [mat])
                table_names.extend(f"material{k}" for k in range(len(table_names), j + 1))
            else:
                table[j] = mat
    return table, table_names, set(owner)


def choose_materials(settings, default, names=None):
    """The frame's materials: `default` (the scene's; None for a G-buffer file) with the
    settings file's over it (apply_materials)."""
    return apply_materials(settings, default, names)[0]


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
    return (choose_materials(settings, scene.demo_materials(), DEMO_MATERIAL_NAMES),
            choose_lights(settings.get("lights"), count, lambda n: scene.demo_lights(n, seed)))


def mesh_materials_and_lights(settings, mesh, count=None, seed=0):
    """(materials, lights) of a MeshScene under the settings and --lights `count`."""
    return (choose_materials(settings, mesh.materials, mesh.material_names),
            choose_lights(settings.get("lights"), count, lambda n: mesh_lights(mesh, n, seed)))


def shadow_flags(settings, lights, demo_sun=False):
    """One bool per set of `lights`: does it get shadow maps? The settings file's "shadows"
    where `lights` are its lights (not --lights N ones); demo_sun (--shadows, the caller
    checks that the frame has the demo's sun): its last set, the demo's sun, too."""
    lights = list(lights or [])
    given = settings.get("lights")
    ours = (given is not None and len(given) == len(lights)
            and all(a is b for a, b in zip(given, lights)))
    flags = [bool(f) for f in settings.get("shadows") or ()] if ours else []
    flags += [False] * (len(lights) - len(flags))
    if demo_sun and lights:
        flags[-1] = True
    return flags


def attach_shadows(shader, mesh, lights, flags, size=DEFAULT_SHADOW_SIZE):
    """`lights` with shadow maps of `mesh` (a MeshScene: shader.shadow_maps, one call) on the
    sets whose flag is set; the others as they are."""
    lights = list(lights)
    chosen = [s for s, f in zip(lights, flags) if f]
    if not chosen:
        return lights
    maps = iter(shader.shadow_maps(mesh, chosen, size=size))
    return [s.with_shadow_maps(next(maps)) if f else s for s, f in zip(lights, flags)]


def describe_lights(lights, demo_sun=False):
    """'16 lights', '2 point + 1 spot + 1 directional lights', or with `demo_sun` (the
    demo's own lights: the last set is its dim directional light) '16 lights + the demo's
    sun'."""
    lights = list(lights or [])
    shadowed = sum(len(s) for s in lights if s.shadowed)
    note = f" ({shadowed} with shadows)" if shadowed else ""
    if demo_sun and lights and isinstance(lights[-1], DirectionalLights):
        sun = "the demo's sun" + (" with shadows" if lights[-1].shadowed else "")
        rest = sum(len(s) for s in lights[:-1] if s.shadowed)
        return (f"{sum(len(s) for s in lights[:-1])} lights"
                + (f" ({rest} with shadows)" if rest else "") + f" + {sun}")
    kinds = {}
    for s in lights:
        kind = ("point" if isinstance(s, PointLights) else "spot" if isinstance(s, SpotLights)
                else "directional")
        kinds[kind] = kinds.get(kind, 0) + len(s)
    total = sum(kinds.values())
    if set(kinds) <= {"point"}:
        return f"{total} light{'' if total == 1 else 's'}{note}"
    return " + ".join(f"{n} {k}" for k, n in kinds.items()) + " lights" + note


def describe_materials(names, replaced=(), limit=8):
    """'6 materials (floor*, red, ...; * from the settings file)' for a summary line: the
    names in id order, the first `limit` of them."""
    marked = [n + ("*" if i in replaced else "") for i, n in enumerate(names)]
    shown = ", ".join(marked[:limit]) + (f", +{len(marked) - limit} more"
                                         if len(marked) > limit else "")
    note = "; * from the settings file" if replaced else ""
    return f"{len(names)} material{'' if len(names) == 1 else 's'} ({shown}{note})"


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


def read_gbuffer_for_command(path, layer=None, material="auto", camera_position=None,
                             channels=None):
    """A G-buffer file as the commands read it (shade, shade-many): pyphongcl.io.read_gbuffer,
    its missing-camera error extended with the command line's ways to give one."""
    try:
        return io.read_gbuffer(path, layer, material=material, camera_position=camera_position,
                               channels=channels)
    except ValueError as exc:
        if "camera_position=" not in str(exc):
            raise
        raise ValueError(f"{exc} (on the command line: --camera-position X,Y,Z, or a camera "
                         "position in the --config file)") from None


# ---------------------------------------------------------------------------------------------
# shade and write
# ---------------------------------------------------------------------------------------------
def device_output(path, options, exposure=0.0, tonemap="clamp"):
    """The `output=` of shade whose image write() puts in `path` as it is: "srgb8" or
    "linear8" (options' encoding) for an 8-bit file with no exposure or tone map, in the fast
    and float32 modes, whose float32 images the device encodes to exactly the host's bytes
    (docs/output.md); else "float" (float64 and "auto" images are encoded on the host: the
    device would round a float64 image to float32 first, and "auto" would choose its mode
    a priori)."""
    if (Path(path).suffix.lower() in io.EIGHT_BIT_SUFFIXES and exposure == 0.0
            and tonemap == "clamp" and options.precision in ("fast", "float32")):
        return "linear8" if options.encoding == "linear" else "srgb8"
    return "float"


def shade_with_options(shader, gbuf, materials, lights, options, tolerance=None,
                       output="float"):
    """shader.shade with a frame's options: the (H, W, 3) image; `options`: a Shading (or an
    object with its attributes, such as a sequence's SceneData). materials None: the default
    material for every pixel. (The NumPy float64 shading is pyphongcl.reference.shade.)
    tolerance: precision "auto"'s largest error (None: Shader.shade's default); output: as
    Shader.shade's (device_output).
    Several materials for a G-buffer file without a material index pass are a ValueError
    (GBuffer.check_materials)."""
    check = getattr(gbuf, "check_materials", None)
    if check is not None:
        check(materials)
    extra = {} if tolerance is None else {"tolerance": tolerance}
    return shader.shade(gbuf, materials, lights, ambient_light=options.ambient_light,
                        model=options.model, precision=options.precision,
                        background=options.background,
                        energy_conserving=options.energy_conserving, output=output, **extra)


def describe_precision(shader, options, tolerance=None):
    """The precision of the frame just shaded, for a summary line: 'float32', or for "auto"
    the mode that ran and its bound ('auto: fast, error <= 0.0012 (tolerance 0.002)')."""
    if options.precision != "auto":
        return options.precision
    ran = getattr(shader, "last_precision", None)
    bound = getattr(shader, "last_error_bound", None)
    tol = DEFAULT_TOLERANCE if tolerance is None else tolerance
    text = f"auto: {ran}"
    if bound is not None:
        text += f", error <= {bound:.2g}"
    return text + f" (tolerance {tol:.3g})"


#: write_image's defaults of the tone options (pyphongcl.io): not passed when unchanged
TONE_DEFAULTS = {"exposure": 0.0, "tonemap": "clamp", "alpha": None}


def coverage(gbuf):
    """(H, W) float32: 1 where the G-buffer has a surface, 0 on background (the alpha of
    --alpha). A rasterised G-buffer's from its triangle ids, a host one's from its valid
    pixels."""
    tid = getattr(gbuf, "triangle_id", None)
    mask = (np.asarray(tid) >= 0) if tid is not None else gbuf.valid_mask()
    return mask.astype(np.float32)


def write(path, img, options, **tone):
    """Write the image (the format from the suffix; options' encoding and half). `tone`:
    write_image's exposure (stops), tonemap and alpha ((H, W) mask, a 4th channel), passed
    only where they differ from its defaults."""
    kw = {k: v for k, v in tone.items()
          if v is not None and not (k in TONE_DEFAULTS and not isinstance(v, np.ndarray)
                                    and v == TONE_DEFAULTS[k])}
    return io.write_image(path, img, encoding=options.encoding, half=options.half, **kw)
