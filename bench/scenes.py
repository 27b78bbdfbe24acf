"""Benchmark scenes: the demo G-buffer (spheres on a plane, ray-cast by
`pyphongcl.scene.demo_gbuffer`) in five material set-ups, and n point lights.

Scene variants (what each one makes the kernel compile, see pyphongcl/variants.py):

  n32      one Material(diffuse, specular, shininess=32), no material ids (material_id=None):
           every pixel is material 0 and nothing is background; sky pixels keep their ray-cast
           values (position = camera, normal = 0), so they get ambient light only, but they
           still run the full light loop like every other pixel. The fully specialised kernel:
           material constants, exponent by repeated squaring (SHININESS_INT=32), no ids read.
  n37.5    the same with shininess 37.5: the exponent goes through the polynomial pow
           (log2/exp2 polynomials; float64: the exp2/log2 built-ins).
  n32+bg   `n32` with material ids: 0 on geometry, -1 (background) on the sky. Adds the id plane
           read and the background select (NEEDS_ID, HAS_BACKGROUND).
  table    the demo material table (pyphongcl.scene.demo_materials(), six materials, shininess
           8..256) with the demo's ids and background: the general kernel (every material field
           gathered per pixel from the table, non-constant exponent -> polynomial pow).
  pixel-n  one material, but a per-pixel shininess plane (the demo table's exponent of each
           pixel's material, 32 on the sky), no ids: exponent read per pixel, polynomial pow.

Lights: `lights(n)` is exactly n PointLights from pyphongcl.scene.demo_lights(n, seed) (its
directional "sun" is dropped), total intensity 2.2 spread over the n lights.
"""

from __future__ import annotations

import functools

import numpy as np

import pyphongcl as pp
from pyphongcl import scene as pscene

SPHERES = 9
SEED = 0
#: uniform ambient light and background colour used for every case
AMBIENT_LIGHT = (0.1, 0.1, 0.1)
BACKGROUND = (0.05, 0.06, 0.09)

ONE_MATERIAL = dict(ambient=(0.2, 0.2, 0.2), diffuse=(0.6, 0.55, 0.5),
                    specular=(0.5, 0.5, 0.5))

VARIANTS = ("n32", "n37.5", "n32+bg", "table", "pixel-n", "n300.5")
DESCRIPTIONS = {
    "n32": "one material, n=32 (integer: squaring), no ids/background",
    "n37.5": "one material, n=37.5 (polynomial pow), no ids/background",
    "n32+bg": "one material, n=32, ids with background (sky)",
    "table": "demo material table (6 materials), ids with background",
    "pixel-n": "one material, per-pixel shininess plane, no ids",
    "n300.5": "one material, n=300.5 (high exponent: the complement's polynomial pow)",
}


def parse_size(text):
    """'1024x768' -> (width, height)."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"size: expected WIDTHxHEIGHT, got {text!r}") from None
    if w < 1 or h < 1:
        raise ValueError(f"size: must be positive, got {text!r}")
    return w, h


@functools.lru_cache(maxsize=4)
def demo_gbuffer(width, height):
    """The ray-cast demo GBuffer (float64 arrays, ids index demo_materials, -1 = sky)."""
    gbuf, _ = pscene.demo_gbuffer(width, height, SPHERES, SEED)
    return gbuf


class Scene:
    """One benchmark scene: a host GBuffer and its material list.

    arrays: the per-pixel arrays the GBuffer was built from (kept so that `subsample` can
    slice them into a smaller GBuffer for the slow float64 reference).
    """

    def __init__(self, name, arrays, materials):
        self.name, self.arrays, self.materials = name, arrays, materials
        self.gbuffer = pp.GBuffer(**arrays)
        self.height, self.width = self.gbuffer.height, self.gbuffer.width
        self.description = DESCRIPTIONS[name]

    @property
    def pixels(self):
        return self.height * self.width

    @property
    def reads_ids(self):
        return self.arrays.get("material_id") is not None

    def subsample(self, stride):
        """A GBuffer of every `stride`-th row and column (same values, same camera)."""
        if stride <= 1:
            return self.gbuffer
        sub = {k: (np.ascontiguousarray(v[::stride, ::stride])
                   if isinstance(v, np.ndarray) and v.ndim >= 2 else v)
               for k, v in self.arrays.items()}
        return pp.GBuffer(**sub)


def make_scene(name, width, height):
    """The scene variant `name` (one of VARIANTS) at width x height."""
    g = demo_gbuffer(width, height)
    ids = g.material_id
    arrays = dict(position=g.position, normal=g.normal, camera_position=g.camera_position)
    if name == "n32":
        mats = [pp.Material(shininess=32.0, **ONE_MATERIAL)]
    elif name == "n37.5":
        mats = [pp.Material(shininess=37.5, **ONE_MATERIAL)]
    elif name == "n300.5":
        mats = [pp.Material(shininess=300.5, **ONE_MATERIAL)]
    elif name == "n32+bg":
        mats = [pp.Material(shininess=32.0, **ONE_MATERIAL)]
        arrays["material_id"] = np.where(ids >= 0, 0, -1).astype(np.int32)
    elif name == "table":
        mats = pscene.demo_materials()
        arrays["material_id"] = ids
    elif name == "pixel-n":
        mats = [pp.Material(shininess=32.0, **ONE_MATERIAL)]
        table_n = np.array([m.shininess for m in pscene.demo_materials()])
        arrays["shininess"] = np.where(ids >= 0, table_n[np.maximum(ids, 0)], 32.0)
    else:
        raise ValueError(f"variant: expected one of {VARIANTS}, got {name!r}")
    return Scene(name, arrays, mats)


def lights(count, seed=SEED):
    """Exactly `count` point lights spread over the scene (demo_lights without its sun)."""
    point = pscene.demo_lights(count, seed)[0]
    assert isinstance(point, pp.PointLights) and len(point) == count
    return point
