"""Running a sequence's job: this process (workers=0), an embedded LocalCluster, or a running
Dask cluster; SequenceResult; render_sequence and shade_many (build the job, run it)."""

from __future__ import annotations

import dataclasses
import os
import sys
import time
import uuid
import warnings
from collections import Counter
from pathlib import Path

from .job import _positive, gbuffer_job, sequence_job
from .worker import render_frame

#: PoCL's variables for the number of threads of its CPU device (both are set)
POCL_THREAD_VARS = ("POCL_MAX_PTHREAD_COUNT", "POCL_CPU_MAX_CU_COUNT")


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
