"""Render frame sequences on a Dask distributed cluster: a camera path through a scene,
animated lights, or many G-buffer files written by another tool.

    from pyphongcl import sequence
    result = sequence.render_sequence(frames=64, out="frames/", workers=2)   # demo orbit
    result = sequence.shade_many(["a.exr", "b.exr"], out="shaded/")
    print(result.summary())

    pyphongcl render-sequence [SCENE] --frames N --out DIR [--workers N | --scheduler ADDR]
                              [--resume] [--path PATH.json] [--config SETTINGS.json] ...
    pyphongcl shade-many GBUFFER_FILES... --out DIR [same options]

Dask is an optional extra (`pip install pyphongcl[dask]`): this module imports it inside the
functions that need it, and `import pyphongcl` does not import this module.

How frames become tasks
-----------------------
A sequence is a `Job`: one `SceneData` (materials, default lights, ambient light, background,
shading options, and the geometry: the demo's parameters or a whole MeshScene) and a list of
`Frame` (index, output file, and the frame's camera, lights or G-buffer file). The SceneData is
sent to every worker once (`client.scatter(..., broadcast=True)`); each frame is one task
(`client.submit(render_frame, scene, frame, pure=False, retries=...)`) that makes the frame's
G-buffer (ray-casts the demo, rasterises the mesh, or reads the file), shades it and writes the
image, and returns a small dict (index, path, worker, pid, seconds), never the image. Every
worker thread builds one Shader on its first frame (OpenCL contexts never cross processes) and
keeps it for all later frames (`worker_shader`).

Output and failures
-------------------
Frames are written as DIR/frame_0000.png (or .exr with `format="exr"`: linear float, or half
with `half=True`; more digits when there are more than 10000 frames). `write_image` writes a
temporary name and renames it, so a frame file that exists is complete: a crash never leaves a
truncated image, and `resume=True` skips the frames whose files exist (non-empty) and renders
only the others. A worker that dies mid-frame (killed, out of memory) has its frames run again
on another worker by the scheduler (a rerun rewrites the same file, so nothing is lost or
doubled); a frame whose task raises is retried `retries` times, then reported as failed (the
run goes on with the other frames). Images go to DIR as the workers see it: with a cluster on
other machines, DIR (and the G-buffer files) must be on a filesystem they all share.

Camera path and per-frame lights (render-sequence --path FILE)
--------------------------------------------------------------
One JSON object with exactly one key, "frames": a list with one object per frame, each with the
optional keys "camera" and "lights" (any other key is an error naming it):

    {"frames": [
        {"camera": {"position": [0, 3.2, 4.5], "look_at": [0, 0.3, -2]}},
        {"camera": {"position": [0.4, 3.2, 4.4], "look_at": [0, 0.3, -2]},
         "lights": [{"type": "point", "position": [1, 4, 0], "intensity": 0.8}]},
        {}
    ]}

"camera" and "lights" have the formats of the settings file (pyphongcl.config: camera width
and height default to --width/--height). A frame without "camera" uses the settings file's
camera (--config), else the scene's default view (the demo's fixed camera; for a mesh, the one
`pyphongcl render SCENE` uses). A frame without "lights" uses the default lights, chosen as in
`pyphongcl render`: --lights N coloured point lights when given, else the settings file's
lights, else 16 (the demo's, with its dim sun; for a mesh, scattered over its bounding box).
--frames defaults to the number of frames in the file and may be smaller (the first N frames
are rendered), never larger.

Without --path (and without a camera in --config), the camera orbits the scene once over the N
frames: 360 degrees at constant height and distance, looking at the same point, frame 0 at the
default view of `pyphongcl render` (the demo's, or the one that frames a mesh's bounding box).
Frame sizes default to 960x600, as in `pyphongcl render`.

G-buffer files (shade-many)
---------------------------
Each file is read on the worker with pyphongcl.io.read_gbuffer (--layer, --material). As in
`pyphongcl shade`, materials and lights come from the settings file (--config); --lights N
replaces the lights by the demo's N coloured lights. Frames are numbered in the order the files
are given (or, with --names stem, named after them: a.exr -> a.png).

Cluster
-------
workers=N (default: one per CPU core) starts an embedded LocalCluster of N worker processes with
one thread each; each worker's PoCL may use `pocl_threads` threads (default: cores / N), set
through the environment variables POCL_MAX_PTHREAD_COUNT (PoCL 1.x-3.x "pthread" device;
checked with PoCL 3.0 and 3.1) and POCL_CPU_MAX_CU_COUNT (newer PoCL's "cpu" device). The
embedded workers also run without Dask's MALLOC_TRIM_THRESHOLD_ (see NO_MALLOC_TRIM).
workers=0 renders in this process without Dask (the one-process reference).
scheduler="tcp://host:port" uses a running cluster (docs/cluster.md); client= a
distributed.Client you already have.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import threading
import time
import uuid
import warnings
from collections import Counter
from pathlib import Path

import numpy as np

FORMATS = ("png", "exr")
PATH_KEYS = ("frames",)
FRAME_KEYS = ("camera", "lights")
DEFAULT_FRAMES = 64
DEFAULT_AMBIENT = 0.25
DEFAULT_BACKGROUND = (0.05, 0.06, 0.09)
#: PoCL's variables for the number of threads of its CPU device (both are set)
POCL_THREAD_VARS = ("POCL_MAX_PTHREAD_COUNT", "POCL_CPU_MAX_CU_COUNT")


# ---------------------------------------------------------------------------------------------
# the job: shared scene data and per-frame inputs
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class SceneData:
    """What every frame shares; sent to each worker once.

    kind: "demo" (ray-cast spheres, `spheres` and `seed`), "mesh" (`mesh`: a MeshScene,
    rasterised per frame) or "gbuffer" (each frame reads its file with `layer`, `material`,
    `camera_position`)."""

    kind: str
    materials: list
    lights: list
    ambient_light: tuple = (DEFAULT_AMBIENT,) * 3
    background: tuple = DEFAULT_BACKGROUND
    model: str = "blinn-phong"
    precision: str = "float32"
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


def _check_format(fmt):
    if fmt not in FORMATS:
        raise ValueError(f"format: expected one of {', '.join(FORMATS)}, got {fmt!r}")


def _out_dir(out):
    if out is None:
        raise ValueError("out: an output directory is required")
    path = Path(out).expanduser().absolute()
    if path.exists() and not path.is_dir():
        raise ValueError(f"out: {path} exists and is not a directory")
    return path


def _rgb3(name, value):
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (float(value),) * 3
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected a number or [r, g, b], got {value!r}")
    return tuple(float(v) for v in arr)


def _positive(name, value):
    if isinstance(value, bool) or int(value) != value or int(value) < 1:
        raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
    return int(value)


def orbit_camera(centre, radius, height, angle, fov_y, width, height_px):
    """A Camera on the horizontal circle of `radius` around `centre`, `height` above it, at
    `angle` radians (0 = on the +z side), looking at `centre`."""
    from .scene import Camera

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
        from .scene import Camera

        cams[0] = Camera(start, look_at, fov_y=fov_y, width=width, height=height)
    return cams


def demo_orbit(frames, width=960, height=600, spheres=9, seed=0):
    """The demo scene's orbit: `frames` cameras around its default view's centre of interest,
    frame 0 at the default view (pyphongcl render's)."""
    from .scene import demo_camera

    cam = demo_camera(spheres, seed)
    return orbit(frames, cam.position, cam.look_at, cam.fov_y, width, height)


def mesh_orbit(mesh, frames, width=960, height=600, fov_y=45.0):
    """Cameras orbiting a MeshScene: frame 0 is `pyphongcl render SCENE`'s default view
    (pyphongcl.scene.frame_camera: the whole bounding box in view), the others go round its
    centre at the same height and distance, so the box stays in view."""
    from .scene import frame_camera

    lo, hi = mesh.bounds()
    start = frame_camera(lo, hi, width, height, fov_y)
    return orbit(frames, start.position, start.look_at, fov_y, width, height)


def mesh_lights(mesh, count=16, seed=0):
    """Default lights of a mesh scene, as `pyphongcl render SCENE` makes them
    (pyphongcl.scene.scatter_lights over the bounding box)."""
    from .scene import scatter_lights

    lo, hi = mesh.bounds()
    return [scatter_lights(count, lo, hi, seed)]


def load_path(path, width, height):
    """Read a --path file: a list of {"camera": Camera or None, "lights": list or None}."""
    from .config import ConfigError, _check_keys, parse_camera, parse_lights, read_json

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


def _settings(config):
    if config is None:
        return {}
    if isinstance(config, dict):
        return config
    from .config import load_config

    return load_config(config)


def _default_lights(settings, count, make):
    if count is not None:
        return make(int(count))
    if "lights" in settings:
        return settings["lights"]
    return make(16)


def _shading(settings, ambient, background, model, precision, energy_conserving, fmt, linear,
             half, device):
    from .variants import MODELS, PRECISIONS

    _check_format(fmt)
    # checked here, not once per frame on the workers
    if model not in MODELS:
        raise ValueError(f"model: expected one of {', '.join(MODELS)}, got {model!r}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision: expected one of {', '.join(PRECISIONS)}, got "
                         f"{precision!r}")
    if ambient is not None:
        ia = _rgb3("ambient", ambient)
    else:
        ia = tuple(settings.get("ambient_light", (DEFAULT_AMBIENT,) * 3))
    bg = (_rgb3("background", background) if background is not None
          else tuple(settings.get("background", DEFAULT_BACKGROUND)))
    return dict(ambient_light=ia, background=bg, model=model, precision=precision,
                energy_conserving=bool(energy_conserving),
                encoding="linear" if linear else "srgb", half=bool(half), device=device)


def sequence_job(scene=None, *, out, frames=None, path=None, config=None, width=960, height=600,
                 lights=None, spheres=9, seed=0, model="blinn-phong", precision="float32",
                 ambient=None, background=None, energy_conserving=False, format="png",
                 linear=False, half=False, device=None):
    """The Job of render-sequence: `scene` None (the built-in demo) or a mesh file path (or a
    MeshScene); `path` a camera path / per-frame lights JSON file (module docstring);
    `config` a settings JSON file (or load_config's dict) for the defaults. Lights, as in
    `pyphongcl render`: `lights` coloured point lights when given, else the settings file's,
    else 16 (the demo's, with its sun; for a mesh, scattered over its bounding box)."""
    from .config import parse_camera
    from .scene import demo_lights, demo_materials

    out_dir = _out_dir(out)
    width, height = _positive("width", width), _positive("height", height)
    if frames is not None:
        frames = _positive("frames", frames)
    settings = _settings(config)
    shading = _shading(settings, ambient, background, model, precision, energy_conserving,
                       format, linear, half, device)
    per_frame = load_path(path, width, height) if path is not None else None
    if per_frame is not None:
        if frames is not None and frames > len(per_frame):
            raise ValueError(f"frames: {frames} requested but {path} has {len(per_frame)}")
        per_frame = per_frame[: frames or len(per_frame)]
        n = len(per_frame)
    else:
        n = frames or DEFAULT_FRAMES
    config_camera = (parse_camera(settings["camera"], width, height)
                     if "camera" in settings else None)

    if scene is None:
        from .scene import demo_gbuffer

        data = SceneData(kind="demo", materials=settings.get("materials", demo_materials()),
                         lights=_default_lights(settings, lights,
                                                lambda n: demo_lights(n, seed)),
                         spheres=int(spheres), seed=int(seed), **shading)
        view = demo_gbuffer(1, 1, spheres, seed)[1]  # the demo's view (one ray: cheap)
        fov_y = view.fov_y
    else:
        mesh = scene
        if isinstance(scene, (str, os.PathLike)):
            from .meshes import load_scene

            mesh = load_scene(scene)
        data = SceneData(kind="mesh", materials=settings.get("materials", mesh.materials),
                         lights=_default_lights(settings, lights,
                                                lambda n: mesh_lights(mesh, n, seed)),
                         mesh=mesh, **shading)
        fov_y = 45.0
        view = mesh_orbit(mesh, 1, width, height, fov_y)[0]
    if config_camera is not None:
        view = config_camera
    if per_frame is None:  # orbit from the default view
        w, h = (view.width, view.height) if config_camera is not None else (width, height)
        cams = orbit(n, view.position, view.look_at, view.fov_y, w, h)
    else:
        from .scene import Camera

        if config_camera is None:
            view = Camera(view.position, view.look_at, view.up, fov_y, width, height)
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
    given order. Materials: the settings file's (else none: the files' per-pixel passes).
    Lights, as in `pyphongcl shade`: the settings file's; `lights`=N (given) replaces them by
    the demo's N coloured lights (pyphongcl.scene.demo_lights). names="index"
    writes frame_0000.png, ...; names="stem" writes each file's name with the image suffix
    (a.exr -> a.png; two files of the same name are an error)."""
    from .scene import demo_lights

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
    settings = _settings(config)
    shading = _shading(settings, ambient, background, model, precision, energy_conserving,
                       format, linear, half, device)
    cp = None if camera_position is None else tuple(_rgb3("camera_position", camera_position))
    if lights is None and "lights" not in settings:
        raise ValueError("lights: shading G-buffer files needs lights: a settings file (config)"
                         " with \"lights\", or a number of demo lights (--lights N)")
    data = SceneData(kind="gbuffer", materials=settings.get("materials"),
                     lights=_default_lights(settings, lights, lambda n: demo_lights(n, seed)),
                     layer=layer,
                     material=material, camera_position=cp, **shading)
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


# ---------------------------------------------------------------------------------------------
# the task: runs on a worker
# ---------------------------------------------------------------------------------------------
_SHADERS = {}
_SHADERS_LOCK = threading.Lock()
#: Shaders built in this process (a worker builds one per thread, once)
shader_builds = 0


def worker_shader(device=None):
    """This process's (and thread's) Shader for `device`, built on first use and kept: a
    worker builds its OpenCL context and kernels once, not per frame."""
    global shader_builds
    key = (device, threading.get_ident())
    shader = _SHADERS.get(key)
    if shader is None:
        from .shader import Shader

        with _SHADERS_LOCK:
            shader = _SHADERS.get(key)
            if shader is None:
                shader = Shader(device)
                _SHADERS[key] = shader
                shader_builds += 1
    return shader


def _worker_address():
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return "local"


def frame_gbuffer(shader, scene, frame):
    """The GBuffer of one frame: the demo ray-cast, the mesh rasterised, or the file read."""
    if scene.kind == "demo":
        from .scene import demo_gbuffer

        cam = frame.camera
        gbuf, _ = demo_gbuffer(cam.width, cam.height, scene.spheres, scene.seed, camera=cam)
        return gbuf
    if scene.kind == "mesh":
        return shader.rasterize(scene.mesh, frame.camera)
    if scene.kind == "gbuffer":
        from .io import read_gbuffer

        return read_gbuffer(frame.source, scene.layer, material=scene.material,
                            camera_position=scene.camera_position)
    raise ValueError(f"scene.kind: unknown {scene.kind!r}")


def render_frame(scene, frame):
    """Make, shade and write one frame; returns {index, path, worker, pid, seconds,
    compute_units}. The task every worker runs (and workers=0 runs in this process)."""
    from .io import write_image

    t0 = time.perf_counter()
    shader = worker_shader(scene.device)
    gbuf = frame_gbuffer(shader, scene, frame)
    img = shader.shade(gbuf, scene.materials,
                       frame.lights if frame.lights is not None else scene.lights,
                       ambient_light=scene.ambient_light, model=scene.model,
                       precision=scene.precision, background=scene.background,
                       energy_conserving=scene.energy_conserving)
    os.makedirs(os.path.dirname(frame.path) or ".", exist_ok=True)
    write_image(frame.path, img, encoding=scene.encoding, half=scene.half)
    return {"index": frame.index, "path": frame.path, "worker": _worker_address(),
            "pid": os.getpid(), "seconds": time.perf_counter() - t0,
            "compute_units": int(shader.device.max_compute_units)}


# ---------------------------------------------------------------------------------------------
# running a job
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class SequenceResult:
    """total: frames in the job; rendered / skipped (resume) / failed ({index: message});
    seconds: wall time of the render (after the cluster is up); startup: seconds to start or
    connect to the cluster; per_worker: frames rendered by each worker address; frames: the
    tasks' dicts, by index."""

    total: int
    rendered: int = 0
    skipped: int = 0
    failed: dict = dataclasses.field(default_factory=dict)
    seconds: float = 0.0
    startup: float = 0.0
    workers: int = 0
    per_worker: Counter = dataclasses.field(default_factory=Counter)
    frames: dict = dataclasses.field(default_factory=dict)

    @property
    def ok(self):
        return not self.failed

    @property
    def fps(self):
        return self.rendered / self.seconds if self.seconds > 0 else 0.0

    def summary(self):
        lines = [f"{self.rendered} frame(s) rendered in {self.seconds:.2f} s: {self.fps:.2f} "
                 f"frames/s on {self.workers} worker(s) (cluster start {self.startup:.2f} s); "
                 f"{self.skipped} skipped (already complete), {len(self.failed)} failed, "
                 f"{self.total} in all"]
        if self.frames:
            mean = sum(m["seconds"] for m in self.frames.values()) / len(self.frames)
            lines.append(f"  mean task time {mean * 1e3:.1f} ms per frame")
        for worker, count in sorted(self.per_worker.items()):
            lines.append(f"  {worker}: {count} frame(s)")
        by_message = {}
        for index, message in sorted(self.failed.items()):
            by_message.setdefault(message, []).append(index)
        for message, indices in list(by_message.items())[:10]:
            shown = ", ".join(map(str, indices[:10])) + (", ..." if len(indices) > 10 else "")
            lines.append(f"  FAILED frame{'s' if len(indices) > 1 else ''} {shown}"
                         f"{f' ({len(indices)})' if len(indices) > 1 else ''}: {message}")
        if len(by_message) > 10:
            lines.append(f"  ... and {len(by_message) - 10} more kinds of failure")
        return "\n".join(lines)


def default_workers():
    """One worker per CPU core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


#: Dask starts worker processes with MALLOC_TRIM_THRESHOLD_=65536 (its memory accounting
#: likes freed memory returned to the system). Any fixed value turns off glibc's adaptive mmap
#: threshold, so every frame-sized NumPy array is mmap'ed and page-faulted afresh: ~40% slower
#: frames here (bench/sequence.py). The embedded cluster's workers keep glibc's defaults.
NO_MALLOC_TRIM = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}


def pocl_env(threads):
    """The environment that limits PoCL's CPU device to `threads` threads."""
    return {name: str(int(threads)) for name in POCL_THREAD_VARS}


def _import_distributed():
    try:
        import distributed
    except ImportError as exc:
        raise ImportError("rendering on a Dask cluster needs dask.distributed: pip install "
                          "'pyphongcl[dask]' (or render in this process: --workers 0)"
                          ) from exc
    return distributed


def start_cluster(workers=None, pocl_threads=None, silence_logs=None):
    """An embedded LocalCluster: `workers` processes (default: one per core), one thread
    each, each PoCL limited to `pocl_threads` threads (default: cores // workers, >= 1)."""
    import logging

    distributed = _import_distributed()
    n = default_workers() if workers is None else _positive("workers", workers)
    threads = (max(1, default_workers() // n) if pocl_threads is None
               else _positive("pocl_threads", pocl_threads))
    import dask

    with warnings.catch_warnings(), dask.config.set(NO_MALLOC_TRIM):
        # its HTTP server moves off a busy port 8787 by itself: not worth a warning
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        return distributed.LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
            env=pocl_env(threads), silence_logs=silence_logs or logging.WARNING)


def _complete(path):
    try:
        return os.path.getsize(path) > 0
    except OSError:
        return False


def _remove_temporaries(frame):
    """Temporary files of a frame left by a killed writer (pyphongcl.io's '.NAME.tmpPID...')."""
    p = Path(frame.path)
    for tmp in p.parent.glob(f".{p.name}.tmp*"):
        try:
            tmp.unlink()
        except OSError:
            pass


def _message(exc, limit=300):
    text = " ".join(str(exc).split())
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def run_job(job, *, workers=None, scheduler=None, client=None, resume=False, progress=True,
            retries=2, pocl_threads=None, on_frame=None, connect_timeout=30.0):
    """Render `job`'s frames; returns a SequenceResult (failures are reported there, not
    raised).

    Where: client= a distributed.Client; else scheduler="tcp://host:port" (a running
    cluster); else workers=N (an embedded LocalCluster, default one worker per core, closed
    at the end; pocl_threads PoCL threads per worker); workers=0 renders in this process.
    resume: skip frames whose file exists. progress: a tqdm bar over frames on stderr (when
    it is a terminal).
    retries: reruns of a frame whose task raised. on_frame(meta): called here after each
    rendered frame."""
    if sum(x is not None for x in (client, scheduler)) > 1:
        raise ValueError("give client or scheduler, not both")
    if (client is not None or scheduler is not None) and (workers is not None
                                                          or pocl_threads is not None):
        raise ValueError("workers / pocl_threads start an embedded cluster: not with "
                         "client or scheduler")
    if workers is not None and (isinstance(workers, bool) or int(workers) != workers
                                or workers < 0):
        raise ValueError(f"workers: expected an integer >= 0, got {workers!r}")
    os.makedirs(job.out_dir, exist_ok=True)
    result = SequenceResult(total=len(job.frames))
    todo = job.frames
    if resume:
        todo = [f for f in job.frames if not _complete(f.path)]
        result.skipped = len(job.frames) - len(todo)

    from tqdm import tqdm

    # disable=None: no bar when stderr is not a terminal (logs, pipes), as the other commands
    bar = tqdm(total=len(todo), unit="frame", disable=None if progress and todo else True,
               desc="frames", file=sys.stderr)

    def done(meta):
        result.rendered += 1
        result.frames[meta["index"]] = meta
        result.per_worker[meta["worker"]] += 1
        bar.update(1)
        if on_frame is not None:
            on_frame(meta)

    def failed(frame, exc):
        result.failed[frame.index] = _message(exc)
        bar.update(1)

    try:
        if workers == 0:
            result.workers = 1
            t0 = time.perf_counter()
            for frame in todo:
                try:
                    meta = render_frame(job.scene, frame)
                except Exception as exc:  # reported, the run goes on
                    failed(frame, exc)
                else:
                    done(meta)
            result.seconds = time.perf_counter() - t0
        else:
            _run_distributed(job, todo, result, done, failed, client, scheduler, workers,
                             pocl_threads, retries, connect_timeout)
    finally:
        bar.close()
    for frame in job.frames:
        if frame.index not in result.failed:
            _remove_temporaries(frame)
    return result


def _run_distributed(job, todo, result, done, failed, client, scheduler, workers, pocl_threads,
                     retries, connect_timeout):
    distributed = _import_distributed()
    cluster = None
    own_client = client is None
    t0 = time.perf_counter()
    if client is None:
        if scheduler is not None:
            client = distributed.Client(scheduler, timeout=connect_timeout)
        else:
            cluster = start_cluster(workers, pocl_threads)
            client = distributed.Client(cluster)
    try:
        try:
            client.wait_for_workers(1, timeout=connect_timeout)
        except (TimeoutError, OSError) as exc:
            raise RuntimeError(f"no Dask worker connected to the scheduler within "
                               f"{connect_timeout:g} s") from exc
        result.startup = time.perf_counter() - t0
        result.workers = len(client.scheduler_info(n_workers=-1)["workers"])
        if not todo:
            return
        t1 = time.perf_counter()
        # hash=False: a fresh key per run (re-scattering equal data under the key a previous
        # run has just released can race with its release and cancel this run's tasks)
        scene = client.scatter(job.scene, broadcast=True, hash=False)
        tag = uuid.uuid4().hex[:8]
        futures = {}
        for frame in todo:
            fut = client.submit(render_frame, scene, frame, pure=False, retries=retries,
                                key=f"pyphongcl-frame-{frame.index}-{tag}")
            futures[fut.key] = (fut, frame)
        for fut in distributed.as_completed([f for f, _ in futures.values()]):
            frame = futures.pop(fut.key)[1]
            if fut.status == "finished":
                done(fut.result())
            else:
                try:
                    exc = fut.exception()
                except Exception as e:  # cancelled
                    exc = e
                if exc is None:
                    exc = RuntimeError(f"task {fut.status}")
                failed(frame, exc)
        result.seconds = time.perf_counter() - t1
        result.workers = max(result.workers, len(result.per_worker))
        del scene
    finally:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()


def render_sequence(scene=None, *, out, frames=None, path=None, config=None, width=960,
                    height=600, lights=None, spheres=9, seed=0, model="blinn-phong",
                    precision="float32", ambient=None, background=None,
                    energy_conserving=False, format="png", linear=False, half=False,
                    device=None, **run):
    """Render a camera path (or the demo orbit) into `out`; `run`: run_job's options
    (workers, scheduler, client, resume, progress, retries, pocl_threads, on_frame)."""
    job = sequence_job(scene, out=out, frames=frames, path=path, config=config, width=width,
                       height=height, lights=lights, spheres=spheres, seed=seed, model=model,
                       precision=precision, ambient=ambient, background=background,
                       energy_conserving=energy_conserving, format=format, linear=linear,
                       half=half, device=device)
    return run_job(job, **run)


def shade_many(files, *, out, config=None, lights=None, seed=0, layer=None, material="auto",
               camera_position=None, model="blinn-phong", precision="float32", ambient=None,
               background=None, energy_conserving=False, format="png", linear=False,
               half=False, device=None, names="index", **run):
    """Shade G-buffer files into `out`; `run`: run_job's options."""
    job = gbuffer_job(files, out=out, config=config, lights=lights, seed=seed, layer=layer,
                      material=material, camera_position=camera_position, model=model,
                      precision=precision, ambient=ambient, background=background,
                      energy_conserving=energy_conserving, format=format, linear=linear,
                      half=half, device=device, names=names)
    return run_job(job, **run)


# ---------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------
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


def _nonneg_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value >= 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def _common_options(p):
    from .variants import MODELS, PRECISIONS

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
    p.add_argument("--config", metavar="FILE",
                   help="JSON settings (pyphongcl.config): camera, lights, materials, "
                   "ambient_light, background")
    p.add_argument("--format", choices=FORMATS, default="png",
                   help="png (8-bit sRGB) or exr (linear float)")
    p.add_argument("--half", action="store_true", help="EXR frames as half floats")
    p.add_argument("--linear", action="store_true", help="PNG frames without the sRGB curve")
    p.add_argument("--lights", type=_int_at_least(0), metavar="N",
                   help="N coloured point lights scattered with --seed; given, they win over "
                   "the settings file's lights (render-sequence default: the settings file's, "
                   "else 16)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the default lights "
                   "(and the demo scene)")
    p.add_argument("--model", choices=MODELS, default="blinn-phong", help="specular model")
    p.add_argument("--precision", choices=PRECISIONS, default="float32",
                   help="precision mode")
    p.add_argument("--ambient", type=_nonneg_float,
                   help="uniform ambient light (grey; default: --config's, else 0.25)")
    p.add_argument("--energy-conserving", action="store_true",
                   help="normalised diffuse and specular lobes")
    p.add_argument("--device", help="OpenCL device of every worker (PYPHONGCL_DEVICE syntax)")
    p.add_argument("-q", "--quiet", action="store_true",
                   help="no progress bar and no summary (errors still go to stderr)")


def _run_command(name, args, make_job):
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
    def make_job():
        return sequence_job(args.scene, out=args.out, frames=args.frames, path=args.path,
                            config=args.config, width=args.width, height=args.height,
                            lights=args.lights, spheres=args.spheres, seed=args.seed,
                            model=args.model, precision=args.precision, ambient=args.ambient,
                            energy_conserving=args.energy_conserving, format=args.format,
                            linear=args.linear, half=args.half, device=args.device)
    return _run_command("render-sequence", args, make_job)


def _cmd_shade_many(args):
    def make_job():
        return gbuffer_job(args.gbuffers, out=args.out, config=args.config, lights=args.lights,
                           seed=args.seed, layer=args.layer, material=args.material,
                           model=args.model, precision=args.precision, ambient=args.ambient,
                           energy_conserving=args.energy_conserving, format=args.format,
                           linear=args.linear, half=args.half, device=args.device,
                           names=args.names)
    return _run_command("shade-many", args, make_job)


def register_cli(subparsers):
    """Add the render-sequence and shade-many subcommands to an argparse subparsers object;
    each sets func(args) -> exit code (0 ok, 1 failure)."""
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
    r.add_argument("--width", type=_int_at_least(1), default=960, help="frame width")
    r.add_argument("--height", type=_int_at_least(1), default=600, help="frame height")
    r.add_argument("--spheres", type=_int_at_least(1), default=9,
                   help="spheres of the demo scene")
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
    _common_options(s)
    s.set_defaults(func=_cmd_shade_many)
    return r, s
