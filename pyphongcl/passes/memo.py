"""The host work of a frame, kept for the next frame that shades with the same inputs.

    memo = FrameMemo()                                   # one per Shader
    inputs = memo.scene_inputs(dev, planes, materials, lights, model)   # or the last frame's
    value = memo.derived(("name", inputs, ...), make)    # make() once per inputs and key
    buf, evt = memo.upload(context, queue, ("ranged", inputs, dtype), make_rows)   # likewise

A frame packs its lights and materials on the host (pyphongcl/passes/shading.py scene_inputs,
the light rows, the culling spheres) and uploads them. When the next frame passes the same
light sets and materials, unchanged, and the same DeviceGBuffer, all of that is the same
again; on a 2-core CPU device, redoing it cost 5.5% of a 1280x720 frame with 1024 lights
(ISPC's scene, bench.culling --ispc), also because a blocking upload enqueued after the culling
passes waited for them. So the memo keeps the last frame's ShadingInputs and the device buffers made from
them, and returns them while

  - the light sets are the same objects, of the same type and falloff, with arrays equal to
    copies taken when they were packed (compared every frame: an array changed in place, or
    an attribute replaced, is seen and everything is packed again);
  - the materials have the same values (compared by value: a new list of equal Materials is
    a hit);
  - the DeviceGBuffer is the same object (held by a weak reference) with the same origin,
    scale, per-pixel channels and largest id, and the model is the same.

Anything else packs afresh and replaces the memo (one entry: the last frame). Shadowed light
sets are never memoised (their maps are device buffers the memo cannot compare). Buffers are
pooled (pyphongcl/_cl.py) and held by the memo and by every frame that used them, so a
buffer returns to the pool only when neither needs it.
"""

from __future__ import annotations

import dataclasses
import weakref

import numpy as np

from .. import _cl
from ..lights import light_sets
from ..materials import collect_materials
from . import shading

#: key items kept as they are (anything else in a key is an object, kept by its id)
_PLAIN = (str, int, float, bool, type(None), tuple)
#: light-set attributes that packing reads (pyphongcl/lights.py): arrays, compared by value
_LIGHT_ARRAYS = ("position", "intensity", "direction", "range", "falloff_start",
                 "min_distance", "inner_angle", "outer_angle")


def _light_snapshot(s):
    """What packing reads of light set `s`: (type, falloff, shadowed, copies of its arrays)."""
    arrays = tuple(None if getattr(s, a, None) is None else np.array(getattr(s, a), copy=True)
                   for a in _LIGHT_ARRAYS)
    return (type(s), getattr(s, "falloff", None), s.shadow_maps is not None, arrays)


def _same_light(s, snap):
    kind, falloff, shadowed, arrays = snap
    if type(s) is not kind or getattr(s, "falloff", None) != falloff or shadowed:
        return False
    for a, old in zip(_LIGHT_ARRAYS, arrays):
        new = getattr(s, a, None)
        if (new is None) != (old is None):
            return False
        if new is not None and not (isinstance(new, np.ndarray) and new.shape == old.shape
                                    and new.dtype == old.dtype and np.array_equal(new, old)):
            return False
    return True


def _material_values(materials):
    return None if materials is None else tuple(
        (tuple(m.ambient), tuple(m.diffuse), tuple(m.specular), m.shininess)
        for m in collect_materials(materials))


class FrameMemo:
    """The last frame's ShadingInputs and the buffers derived from them (module docstring)."""

    def __init__(self):
        self.hits = self.misses = 0   # tests and benchmarks read these
        #: re-shading passes the last "auto" frame ran: the next enqueues that many at once,
        #: before reading its bound (passes/plan.py _escalate; frames in a row are alike)
        self.auto_passes = 0
        self._clear()

    def _clear(self):
        self._dev = None                    # weakref.ref to the DeviceGBuffer
        self._key = None
        self._sets = ()                     # (light set, snapshot) pairs
        self._materials = None
        self._inputs = None
        self._derived = {}

    def scene_inputs(self, dev, planes, materials, lights, model):
        """shading.scene_inputs(dev, planes, materials, lights, model), the same object as the
        last call's where nothing it reads has changed."""
        sets = light_sets(lights)
        key = (model, planes.dtype.str, planes.max_id, tuple(dev.origin), dev.scale,
               dev.pixel_channels, dev.has_ids, materials is None)
        mats = _material_values(materials)
        if (self._inputs is not None and self._dev is not None and self._dev() is dev
                and key == self._key and mats == self._materials
                and len(sets) == len(self._sets)
                and all(s is old and _same_light(s, snap)
                        for s, (old, snap) in zip(sets, self._sets))):
            self.hits += 1
            return self._inputs
        self.misses += 1
        inputs = shading.scene_inputs(dev, planes, materials, lights, model)
        self._clear()
        if not inputs.shadowed:
            self._dev, self._key, self._materials = weakref.ref(dev), key, mats
            self._sets = tuple((s, _light_snapshot(s)) for s in sets)
            self._inputs = inputs
        return inputs

    def _owned(self, obj):
        """Whether `obj` is the current inputs or one of their fields (e.g. inputs.ranged)."""
        inp = self._inputs
        return inp is not None and (obj is inp or any(
            obj is getattr(inp, f.name) for f in dataclasses.fields(inp)))

    def derived(self, key, make):
        """make(), kept with the current inputs under `key` (a tuple whose first item names
        it; include every value make() reads beyond the inputs). Uncached (make() each call)
        when `key` holds neither the current inputs object nor one of its fields (a part of a
        frame split across launches is a new object)."""
        if not any(not isinstance(k, _PLAIN) and self._owned(k) for k in key):
            return make()
        hit = self._derived.get(_hashable(key))
        if hit is None:
            hit = self._derived[_hashable(key)] = make()
        return hit

    def upload(self, context, queue, key, make):
        """(buffer, event): a pooled upload of the host array make() returns, kept like
        derived() (an upload already done gives the same buffer and its complete event)."""
        def do():
            return _cl.buffers(context).upload(queue, make())
        return self.derived(key, do)


def _hashable(key):
    """`key` with objects (the inputs, a part of them) replaced by their ids: they are held by
    the memo while the entry exists, so an id cannot be reused meanwhile."""
    return tuple(k if isinstance(k, _PLAIN) else id(k) for k in key)
