"""The raster pass's former import path: see pyphongcl/passes/raster.py (same names)."""

from .passes.raster import *  # noqa: F401,F403
from .passes.raster import __all__  # noqa: F401
