"""A sequence's job: the scene data every frame shares, the frames, their file names, and the
two ways of building one (sequence_job: render-sequence; gbuffer_job: shade-many)."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from .. import frame as fr
from ..config import parse_camera
from ..meshes import load_scene
from .sources import load_path, orbit

DEFAULT_FRAMES = fr.DEFAULT_FRAMES
DEFAULT_AMBIENT = fr.DEFAULT_AMBIENT
DEFAULT_BACKGROUND = fr.DEFAULT_BACKGROUND
FORMATS = fr.FORMATS


@dataclasses.dataclass
class SceneData:
    """What every frame shares; sent to each worker once.

    kind: "demo" (ray-cast spheres, `spheres` and `seed`), "mesh" (`mesh`: a MeshScene,
    rasterised per frame) or "gbuffer" (each frame reads its file with `layer`, `material`,
    `camera_position`). lights: the frames' lights (None for "gbuffer" without a settings
    file's lights); light_count ("gbuffer": --lights N, given): that many lights scattered over
    each frame's G-buffer with `seed` instead (pyphongcl.frame.choose_lights). The shading
    fields (ambient_light ... half) are pyphongcl.frame.Shading's."""

    kind: str
    materials: list
    lights: list | None
    ambient_light: tuple = (DEFAULT_AMBIENT,) * 3
    background: tuple = DEFAULT_BACKGROUND
    model: str = fr.DEFAULT_MODEL
    precision: str = fr.DEFAULT_PRECISION
    energy_conserving: bool = False
    encoding: str = "srgb"
    half: bool = False
    device: str | None = None
    spheres: int = 9
    seed: int = 0
    mesh: object = None
    layer: str | None = None
    material: str = "auto"
    camera_position: tuple | None = None
    light_count: int | None = None


@dataclasses.dataclass
class Frame:
    """One frame: its index, output file, and camera (demo, mesh), lights (None: the scene's)
    or source G-buffer file (gbuffer)."""

    index: int
    path: str
    camera: object = None
    lights: list | None = None
    source: str | None = None


@dataclasses.dataclass
class Job:
    scene: SceneData
    frames: list
    out_dir: str


def frame_name(index, total, fmt="png"):
    """frame_0000.png: four digits, more when `total` frames need them."""
    digits = max(4, len(str(max(total - 1, 0))))
    return f"frame_{index:0{digits}d}.{fmt}"


def _out_dir(out):
    if out is None:
        raise ValueError("out: an output directory is required")
    path = Path(out).expanduser().absolute()
    if path.exists() and not path.is_dir():
        raise ValueError(f"out: {path} exists and is not a directory")
    return path


def _positive(name, value):
    if isinstance(value, bool) or int(value) != value or int(value) < 1:
        raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
    return int(value)


def _shading(settings, fmt, **options):
    """SceneData's shading fields (pyphongcl.frame.shading), the frame format checked."""
    fr.check_format(fmt)
    return dataclasses.asdict(fr.shading(settings, **options))


def sequence_job(scene=None, *, out, frames=None, path=None, config=None, width=960, height=600,
                 lights=None, spheres=9, seed=0, model="blinn-phong", precision="float32",
                 ambient=None, background=None, energy_conserving=False, format="png",
                 linear=False, half=False, device=None):
    """The Job of render-sequence: `scene` None (the built-in demo) or a mesh file path (or a
    MeshScene); `path` a camera path / per-frame lights JSON file (pyphongcl.sequence's
    docstring); `config` a settings JSON file (or load_config's dict) for the defaults.
    Materials, lights and shading as in `pyphongcl render` (pyphongcl.frame): `lights`
    coloured point lights when given, else the settings file's, else 16 (the demo's, with its
    sun; for a mesh, scattered over its bounding box)."""
    out_dir = _out_dir(out)
    width, height = _positive("width", width), _positive("height", height)
    if frames is not None:
        frames = _positive("frames", frames)
    settings = fr.load_settings(config)
    shading = _shading(settings, format, ambient=ambient, background=background, model=model,
                       precision=precision, energy_conserving=energy_conserving,
                       linear=linear, half=half)
    per_frame = load_path(path, width, height) if path is not None else None
    if per_frame is not None:
        if frames is not None and frames > len(per_frame):
            raise ValueError(f"frames: {frames} requested but {path} has {len(per_frame)}")
        per_frame = per_frame[: frames or len(per_frame)]
        n = len(per_frame)
    else:
        n = frames or DEFAULT_FRAMES

    if scene is None:
        materials, scene_lights = fr.demo_materials_and_lights(settings, lights, seed)
        data = SceneData(kind="demo", materials=materials, lights=scene_lights,
                         spheres=int(spheres), seed=int(seed), device=device, **shading)
        view = fr.demo_view(spheres, seed, width, height)
    else:
        mesh = scene
        if isinstance(scene, (str, os.PathLike)):
            mesh = load_scene(scene)
        materials, scene_lights = fr.mesh_materials_and_lights(settings, mesh, lights, seed)
        # the rasteriser multiplies textures by the diffuse colours: the settings' materials
        mesh = dataclasses.replace(mesh, materials=list(materials))
        data = SceneData(kind="mesh", materials=materials, lights=scene_lights, mesh=mesh,
                         device=device, **shading)
        view = fr.mesh_view(mesh, width, height)
    if "camera" in settings:
        view = parse_camera(settings["camera"], width, height)
    if per_frame is None:  # orbit from the default view
        cams = orbit(n, view.position, view.look_at, view.fov_y, view.width, view.height)
    else:
        cams = [f["camera"] or view for f in per_frame]
    job_frames = []
    for i in range(n):
        f_lights = per_frame[i]["lights"] if per_frame is not None else None
        job_frames.append(Frame(index=i, path=str(out_dir / frame_name(i, n, format)),
                                camera=cams[i], lights=f_lights))
    return Job(scene=data, frames=job_frames, out_dir=str(out_dir))


def gbuffer_job(files, *, out, config=None, lights=None, seed=0, layer=None, material="auto",
                camera_position=None, model="blinn-phong", precision="float32", ambient=None,
                background=None, energy_conserving=False, format="png", linear=False,
                half=False, device=None, names="index"):
    """The Job of shade-many: one frame per G-buffer file (pyphongcl.io.read_gbuffer), in the
    given order. Materials, lights, camera position and shading as in `pyphongcl shade`
    (pyphongcl.frame): the settings file's materials (else none: the files' per-pixel passes)
    and lights; `lights`=N (given) replaces them by N coloured point lights scattered with
    `seed` over each file's G-buffer (pyphongcl.frame.gbuffer_lights); camera_position, else
    the settings file's camera position, for files without a view pass or camera. names="index"
    writes frame_0000.png, ...; names="stem" writes each file's name with the image suffix
    (a.exr -> a.png; two files of the same name are an error)."""
    out_dir = _out_dir(out)
    files = [os.fspath(f) for f in files]
    if not files:
        raise ValueError("files: at least one G-buffer file is required")
    if names not in ("index", "stem"):
        raise ValueError(f"names: expected 'index' or 'stem', got {names!r}")
    missing = [f for f in files if not os.path.isfile(f)]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise FileNotFoundError(f"no such G-buffer file: {missing[0]}{more}")
    settings = fr.load_settings(config)
    shading = _shading(settings, format, ambient=ambient, background=background, model=model,
                       precision=precision, energy_conserving=energy_conserving,
                       linear=linear, half=half)
    fr.require_lights(settings.get("lights"), lights)
    data = SceneData(kind="gbuffer", materials=fr.choose_materials(settings, None),
                     lights=settings.get("lights"),
                     light_count=None if lights is None else int(lights), seed=int(seed),
                     layer=layer, material=material,
                     camera_position=fr.gbuffer_eye(settings, camera_position),
                     device=device, **shading)
    frames, seen = [], {}
    for i, f in enumerate(files):
        if names == "stem":
            name = f"{Path(f).stem}.{format}"
            if name in seen:
                raise ValueError(f"names='stem': {files[seen[name]]} and {f} both write {name}")
            seen[name] = i
        else:
            name = frame_name(i, len(files), format)
        frames.append(Frame(index=i, path=str(out_dir / name),
                            source=str(Path(f).expanduser().absolute())))
    return Job(scene=data, frames=frames, out_dir=str(out_dir))
