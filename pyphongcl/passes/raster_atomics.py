"""Which atomic path the visibility pass takes on a device, checked once per context.

    key64 = atomic_path(shader, "auto")   # True: 64-bit keys; False: the two-pass 32-bit path
    atomics_work(shader, "int32")             # the self-check, memoised per (context, path)

Devices without 64-bit atomics take a two-pass 32-bit path (same result). Since some drivers
miscompile atomics (Mesa rusticl's llvmpipe dropped the 32-bit path's atomic_min; the kernel
works around it), the first rasterisation on a context runs the path it takes once on a tiny
known scene (probe_atomics): "auto" falls back from int64 to int32 where int64 fails, and where
nothing works a RuntimeError names the device.
"""

from __future__ import annotations

import numpy as np

from .. import _cl
from ..materials import Material
from ..meshes import MeshScene
from ..scene import Camera
from .raster_visibility import ATOMICS, resolve_arrays, visibility

__all__ = ["ATOMICS", "PROBE_SIZE", "atomic_path", "atomics_work", "has_int64_atomics",
           "probe_atomics"]

_INT64_EXTENSIONS = ("cl_khr_int64_base_atomics", "cl_khr_int64_extended_atomics")


def has_int64_atomics(device):
    """True if `device` has 64-bit atom_min (cl_khr_int64_base/extended_atomics)."""
    ext = device.extensions.split()
    return all(e in ext for e in _INT64_EXTENSIONS)


PROBE_SIZE = 20   # pixels per side: 400 > raster.SMALL_AREA, so the big triangles take raster_big


def _probe_scene():
    """The probe: looking down -z from the origin (fov 90, PROBE_SIZE^2 pixels), two triangles
    covering the whole image at view depth 2 (ids 0 and 2) with one at depth 1 between them
    (id 1), and a small one at depth 0.5 (id 3) over the pixels (i, j) with i, j >= 2 and
    i + j <= 10 (its corners at pixel coordinates (2, 2), (9.2, 2), (2, 9.2): no pixel centre
    within 0.2 px of an edge). The expected triangle per pixel, and the scene."""
    s = PROBE_SIZE

    def world(px, py, d):   # pixel coordinates (px, py) at view depth d
        return ((px / (s / 2.0) - 1.0) * d, (1.0 - py / (s / 2.0)) * d, -d)

    def cover(d):
        return [world(-s, -s, d), world(3 * s, -s, d), world(-s, 3 * s, d)]

    tri = np.array([cover(2.0), cover(1.0), cover(2.0),
                    [world(2.0, 2.0, 0.5), world(9.2, 2.0, 0.5), world(2.0, 9.2, 0.5)]])
    j, i = np.mgrid[0:s, 0:s]   # rows j (py), columns i (px)
    want = np.where((i >= 2) & (j >= 2) & (i + j <= 10), 3, 1).astype(np.int32)
    nrm = np.tile((0.0, 0.0, 1.0), (4, 3, 1))
    scene = MeshScene(tri, nrm, np.arange(4, dtype=np.int32), [Material()] * 4)
    cam = Camera((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), fov_y=90.0, width=s, height=s)
    return scene, cam, want


def probe_atomics(shader, kind):
    """Run the probe scene through the `kind` ("int64" / "int32") atomic path on `shader`'s
    device; True if every pixel holds the expected triangle and depth. Some drivers miscompile
    atomics: Mesa rusticl (llvmpipe) dropped the int32 path's atomic_min of a computed depth,
    which returned an empty G-buffer (kernels/raster/visibility.cl works around it)."""
    scene, cam, want = _probe_scene()
    f = visibility(shader, scene, cam, None, kind == "int64", False, shader.queue, [])
    out, _, _ = resolve_arrays(f)
    depth = np.where(want == 3, 0.5, 1.0).astype(np.float32)
    return bool(np.array_equal(out["triangle_id"], want)
                and np.allclose(out["depth"], depth, rtol=1e-5, atol=0.0))


def atomics_work(shader, kind):
    """Whether the `kind` atomic path rasterises correctly on `shader`'s device: probe_atomics,
    memoised per (context, kind) in the context's cache (released with the context)."""
    return _cl.context_cache(shader.context).memo(("atomics_work", kind),
                                                  lambda: probe_atomics(shader, kind))


def atomic_path(shader, atomics):
    """The key width, True for 64-bit, for `atomics` on this device, after the self-check
    (one tiny rasterisation per context and path, the first time): "auto" takes int64 where
    the device has the extensions and the check passes, else int32; a path the caller names
    must pass; if none works a RuntimeError names the device."""
    dev = shader.device
    name = f"{dev.name.strip()!r} ({dev.platform.name.strip()} {dev.platform.version.strip()})"
    key64 = has_int64_atomics(dev)
    if atomics == "int64" and not key64:
        raise ValueError(f"atomics='int64': device {dev.name.strip()!r} lacks "
                         f"{' or '.join(e for e in _INT64_EXTENSIONS if e not in dev.extensions)}"
                         "; use atomics='int32' (two-pass fallback) or 'auto'")
    if atomics in ("auto", "int64") and key64:
        if atomics_work(shader, "int64"):
            return True
        if atomics == "int64":
            raise RuntimeError(f"atomics='int64': the 64-bit atomic rasteriser fails its "
                               f"self-check on device {name}; use atomics='int32' or 'auto'")
    if atomics_work(shader, "int32"):
        return False
    tried = "the 64-bit and the 32-bit atomic paths fail" if key64 and atomics == "auto" \
        else "the 32-bit atomic path fails"
    raise RuntimeError(f"rasterize: {tried} the rasteriser's self-check (a tiny known "
                       f"scene came out with wrong or missing pixels) on device {name}: its "
                       "OpenCL driver miscompiles the atomics; use another device "
                       "(PYPHONGCL_DEVICE)")

