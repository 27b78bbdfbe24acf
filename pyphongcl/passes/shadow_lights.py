"""Shadowed lights packed for the shading kernel (kernels/shadow.h): the light rows, the
faces' matrices and texel offsets, and every map's depth in one device buffer (the atlas).

    rows, faces, faces_i, depth, events, keep = pack_shadowed(context, queue, dev, sets,
                                                               pack_ranged)

The maps come from pyphongcl/passes/shadow_depth.py (make_maps: already one buffer) or from
the host (pyphongcl.shadows.ShadowMap of an array: copied into a new buffer once, kept per
context while the same maps are shaded).
"""

from __future__ import annotations

import threading
import weakref

import numpy as np
import pyopencl as cl

from .. import _cl
from .. import shadows as shadows_mod
from ..layout import (RANGED_LIGHTS, SHADOW_FACES, SHADOW_FACES_I, SHADOW_LIGHTS,
                      shadow_face_texels)
from ..lights import DirectionalLights, PointLights, SpotLights, _ranged_rows

__all__ = ["pack_shadowed"]

_ATLAS_LOCK = threading.Lock()


def atlas_entry(context):
    """The context's kept atlas, {"entry": (key, weak refs to its maps, buffer, offsets)} (in
    the context's cache: released with it)."""
    return _cl.context_cache(context).memo("shadow_atlas", dict)


def _atlas(context, queue, maps):
    """(buffer, texel0 per map, events, keep): every map's depth in one device buffer. Maps of
    one make_maps call already share one; others are copied into a new buffer once, kept
    (per context, the last set) while the same maps are shaded."""
    devs = [m._device for m in maps]
    for d in devs:
        if d is not None:
            d.settle()
    if devs and all(d is not None and d.context == context and d.buffer is devs[0].buffer
                    for d in devs):
        events = [e for d in devs for e in d.events]
        return devs[0].buffer, [d.texel0 for d in devs], events, [devs[0].buffer]
    key = tuple(id(m) for m in maps)
    kept = atlas_entry(context)
    with _ATLAS_LOCK:
        entry = kept.get("entry")
    if entry is not None and entry[0] == key and all(r() is m for r, m in zip(entry[1], maps)):
        return entry[2], entry[3], [], [entry[2]]
    sizes = [m.faces * shadow_face_texels(m.width, m.height) for m in maps]
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    buf = cl.Buffer(context, cl.mem_flags.READ_ONLY, max(int(sum(sizes)), 1) * 4)
    for m, off, n in zip(maps, offsets, sizes):
        d = m._device
        if d is not None and d.context == context and m._depth is None:
            cl.enqueue_copy(queue, buf, d.buffer, byte_count=4 * n, src_offset=4 * d.texel0,
                            dst_offset=4 * int(off), wait_for=d.events)
        else:
            cl.enqueue_copy(queue, buf, shadows_mod.to_blocked(m.depth),
                            dst_offset=4 * int(off), is_blocking=True)
    queue.finish()
    with _ATLAS_LOCK:
        kept["entry"] = (key, [weakref.ref(m) for m in maps], buf, [int(o) for o in offsets])
    return buf, [int(o) for o in offsets], [], [buf]


def _directional_rows(s):
    k = len(s)
    z = np.zeros(k)
    return dict(point=z, pos=s.to_light, intensity=s.intensity, r2=np.full(k, np.inf),
                lin_a=z, lin_b=np.ones(k), inv_r4=z, invsq=z, inv_dmin2=np.ones(k), dmin2=z,
                axis=np.zeros((k, 3)), cos_outer=np.full(k, -2.0), spot_scale=np.ones(k))


def _positioned_rows(s, dev, pack_ranged):
    rl = pack_ranged(_ranged_rows(s), dev)
    out = {f: rl[RANGED_LIGHTS.rows(f)].T for f, _ in RANGED_LIGHTS.fields}
    out["point"] = np.ones(len(s))
    return out


def pack_shadowed(context, queue, dev, sets, pack_ranged):
    """The shadowed lights of `sets` (light sets with shadow maps) for kernels/shadow.h:
    (SHADOW_LIGHTS rows, SHADOW_FACES rows, SHADOW_FACES_I rows (int32), the depth buffer,
    events to wait for, buffers to keep), in the device frame of `dev`; pack_ranged: the
    shading pass's RANGED_LIGHTS packing (point and spot rows are those rows)."""
    fields, maps = [], []
    for s in sets:
        if isinstance(s, DirectionalLights):
            fields.append(_directional_rows(s))
        elif isinstance(s, (PointLights, SpotLights)):
            fields.append(_positioned_rows(s, dev, pack_ranged))
        maps.extend(s.shadow_maps)
    names = [f for f, _ in SHADOW_LIGHTS.fields]
    light_cols = {n: np.concatenate([np.asarray(f[n], np.float64).reshape(len(f["point"]), -1)
                                     for f in fields]) for n in names if n in fields[0]}
    buf, offsets, events, keep = _atlas(context, queue, maps)
    # per face: the world-to-clip matrix in the device frame p = (x - origin) * scale
    inv = np.eye(4)
    inv[:3, :3] /= dev.scale
    inv[:3, 3] = dev.origin
    face_m, face_t, face_off, face0, nfaces = [], [], [], [], []
    for m, off in zip(maps, offsets):
        face0.append(len(face_m))
        nfaces.append(m.faces)
        md = m.matrix @ inv
        face_m.extend(md.reshape(m.faces, 16))
        face_t.extend(shadows_mod.texel_sizes(md, m.width, m.height))
        face_off.extend(off + np.arange(m.faces) * shadow_face_texels(m.width, m.height))
    with np.errstate(over="ignore", invalid="ignore"):
        rows = SHADOW_LIGHTS.pack(
            len(maps), face0=face0, faces=nfaces, width=[m.width for m in maps],
            height=[m.height for m in maps], pcf=[m.pcf for m in maps],
            bias=[m.bias for m in maps], normal_offset=[m.normal_offset for m in maps],
            **light_cols)
    faces = SHADOW_FACES.pack(len(face_m), m=np.array(face_m), texel=face_t)
    faces_i = SHADOW_FACES_I.pack(len(face_m), texel0=face_off).astype(np.int32)
    return rows, faces, faces_i, buf, events, keep
