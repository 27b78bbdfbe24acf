"""Image and G-buffer files through OpenImageIO, one format or concern a module:

    images           write_image / read_image: EXR (linear float or half), PNG and other 8-bit
                     formats; exposure and tone curve (pyphongcl.tonemap), alpha, EXR AOVs
    gbuffer_files    write_gbuffer / read_gbuffer: G-buffers as EXR files (pyphongcl's,
                     plain channel names, Blender's multilayer passes)
    exr_layers       which EXR channel is which pass of which layer (read_gbuffer's table)
    exr_reader       one EXR file's parts, channels and pixels, read on demand
    camera_metadata  the viewer position from an EXR header
    oiio_files       the OpenImageIO module, EXR channel specs, atomic writes

Every name is importable from pyphongcl.io, as before the split.
"""

from ..color import linear_to_srgb, to_rgb8  # noqa: F401 (importable here before the split)
from ..tonemap import TONEMAPS, aces, reinhard, tone_map  # noqa: F401 (exported)
from .gbuffer_files import (BACKGROUND_DEPTH, MATERIAL_MODES, MAX_SHININESS_FROM_ROUGHNESS,
                            read_gbuffer, write_gbuffer)
from .images import EIGHT_BIT_SUFFIXES, HALF_MAX, read_image, write_image

_EIGHT_BIT = EIGHT_BIT_SUFFIXES  # its name before the split (pyphongcl.cli used it)

__all__ = ["BACKGROUND_DEPTH", "EIGHT_BIT_SUFFIXES", "HALF_MAX", "MATERIAL_MODES",
           "MAX_SHININESS_FROM_ROUGHNESS", "TONEMAPS", "aces", "linear_to_srgb", "read_gbuffer",
           "read_image", "reinhard", "to_rgb8", "tone_map", "write_gbuffer", "write_image"]
