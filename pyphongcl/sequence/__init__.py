"""Render frame sequences on a Dask distributed cluster: a camera path through a scene,
animated lights, or many G-buffer files written by another tool.

    from pyphongcl import sequence
    result = sequence.render_sequence(frames=64, out="frames/", workers=2)   # demo orbit
    result = sequence.shade_many(["a.exr", "b.exr"], out="shaded/")
    print(result.summary())

    pyphongcl render-sequence [SCENE] --frames N --out DIR [--workers N | --scheduler ADDR]
                              [--resume] [--path PATH.json] [--config SETTINGS.json] ...
    pyphongcl shade-many GBUFFER_FILES... --out DIR [same options]

Dask is an optional extra (`pip install pyphongcl[dask]`): this package imports it inside the
functions that need it, and `import pyphongcl` does not import this package.

Modules: job (SceneData, Frame, Job, frame names; sequence_job, gbuffer_job build jobs),
sources (orbits and camera path files), worker (the task: render_frame, worker_shader),
runner (start_cluster, run_job, SequenceResult, render_sequence, shade_many). A frame is
made, shaded and written by pyphongcl.frame, as `pyphongcl render` and `shade` make theirs;
the command line (render-sequence, shade-many) is in pyphongcl.cli.sequences.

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
Each file is read on the worker with pyphongcl.io.read_gbuffer (--layer, --material,
--camera-position, else the settings file's camera position). As in `pyphongcl shade`,
materials and lights come from the settings file (--config); --lights N replaces the lights by
N coloured point lights scattered over each file's G-buffer (the lights `pyphongcl shade FILE
--lights N` uses). Frames are numbered in the order the files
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

from ..frame import mesh_lights
from .job import (DEFAULT_AMBIENT, DEFAULT_BACKGROUND, DEFAULT_FRAMES, FORMATS, Frame, Job,
                  SceneData, frame_name, gbuffer_job, sequence_job)
from .runner import (NO_MALLOC_TRIM, POCL_THREAD_VARS, SequenceResult, default_workers,
                     pocl_env, render_sequence, run_job, shade_many, start_cluster)
from .sources import (FRAME_KEYS, PATH_KEYS, demo_orbit, load_path, mesh_orbit, orbit,
                      orbit_camera)
from .worker import frame_gbuffer, render_frame, worker_shader

__all__ = [
    "DEFAULT_AMBIENT", "DEFAULT_BACKGROUND", "DEFAULT_FRAMES", "FORMATS", "FRAME_KEYS", "Frame",
    "Job", "NO_MALLOC_TRIM", "PATH_KEYS", "POCL_THREAD_VARS", "SceneData", "SequenceResult",
    "default_workers", "demo_orbit", "frame_gbuffer", "frame_name", "gbuffer_job", "load_path",
    "mesh_lights", "mesh_orbit", "orbit", "orbit_camera", "pocl_env",
    "render_frame", "render_sequence", "run_job", "sequence_job", "shade_many",
    "shader_builds", "start_cluster", "worker_shader",
]


def __getattr__(name):
    """shader_builds: this process's count, read live from .worker. (The argparse of the
    sequence commands is pyphongcl.cli.register_cli.)"""
    if name == "shader_builds":
        from . import worker

        return worker.shader_builds
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
