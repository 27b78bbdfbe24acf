"""Former home of the shadow passes, kept so that `pyphongcl.passes.shadows` still imports:
the depth-only rasteriser is pyphongcl/passes/shadow_depth.py, the shading kernel's shadowed
lights pyphongcl/passes/shadow_lights.py."""

from __future__ import annotations

from . import shadow_depth as _shadow_depth
from .shadow_depth import (GPU_TILE_ITEMS, chunk_spheres, gpu_tiles_fit,  # noqa: F401
                           make_maps, render_depth, shadow_depth_options, work_units)
from .shadow_lights import atlas_entry, pack_shadowed  # noqa: F401


def __getattr__(name):
    # last_phases is rebound by every render_depth call: read it from its module
    if name == "last_phases":
        return _shadow_depth.last_phases
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
