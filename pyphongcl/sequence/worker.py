"""The task every worker runs: make one frame's G-buffer, shade it and write it
(pyphongcl.frame), with one Shader per worker thread kept for all its frames."""

from __future__ import annotations

import os
import threading
import time

from .. import frame as fr
from .. import Shader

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
        return fr.demo_gbuffer(frame.camera, scene.spheres, scene.seed)
    if scene.kind == "mesh":
        return shader.rasterize(scene.mesh, frame.camera)
    if scene.kind == "gbuffer":
        return fr.read_gbuffer_for_command(frame.source, scene.layer, material=scene.material,
                                           camera_position=scene.camera_position)
    raise ValueError(f"scene.kind: unknown {scene.kind!r}")


def frame_lights(scene, frame, gbuf):
    """The frame's own lights (a --path file's), else the scene's: pyphongcl.frame's rule,
    with shade-many's --lights N scattered over this frame's G-buffer."""
    if frame.lights is not None:
        return frame.lights
    return fr.choose_lights(scene.lights, scene.light_count,
                            lambda n: fr.gbuffer_lights(gbuf, n, scene.seed), default=None)


def render_frame(scene, frame):
    """Make, shade and write one frame; returns {index, path, worker, pid, seconds,
    compute_units}. The task every worker runs (and workers=0 runs in this process)."""
    t0 = time.perf_counter()
    shader = worker_shader(scene.device)
    gbuf = frame_gbuffer(shader, scene, frame)
    img = fr.shade_with_options(shader, gbuf, scene.materials, frame_lights(scene, frame, gbuf),
                                scene)
    os.makedirs(os.path.dirname(frame.path) or ".", exist_ok=True)
    fr.write(frame.path, img, scene)
    return {"index": frame.index, "path": frame.path, "worker": _worker_address(),
            "pid": os.getpid(), "seconds": time.perf_counter() - t0,
            "compute_units": int(shader.device.max_compute_units)}
