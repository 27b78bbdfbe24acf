"""pyphongcl: deferred Phong and Blinn-Phong shading with many lights, in OpenCL.

    import pyphongcl as pp
    shader = pp.Shader()
    img = shader.shade(gbuf, materials, lights, precision="fast")

Modules: device (platform/device and target choice), gbuffer (GBuffer), lights, materials,
culling (tiled light culling: stats, heat map), precision (error bounds, precision="auto"),
variants (kernel feature flags and build
options), layout (the packed layouts shared with the kernels), shader (Shader, the facade over
passes/: upload, shading, culling, raster), _cl (programs, kernels, buffers), reference (NumPy
float64 twin), color, meshes (MeshScene, load_scene via trimesh), io (EXR/PNG via OpenImageIO:
write_image, read_gbuffer), config (JSON settings), scene (Camera, the built-in demo scene),
frame (one frame as every command makes it), sequence (frame sequences on Dask; optional),
export (every kernel variant as a file), cli (the `pyphongcl` command), shadows (ShadowMap:
shadow maps as data, their conventions).
"""

from . import culling, precision, reference
from .color import linear_to_srgb, srgb_to_linear, to_rgb8
from .device import choose_device, describe_devices, list_devices
from .gbuffer import GBuffer
from .io import TONEMAPS, read_gbuffer, read_image, tone_map, write_gbuffer, write_image
from .lights import DirectionalLights, PointLights, SpotLights
from .materials import Material, specular_normalisation
from .meshes import MeshScene, Texture, load_scene
from .scene import Camera
from .shader import DeviceGBuffer, DeviceImage, Shader
from .shadows import ShadowMap
from .variants import PRECISIONS, Variant

from ._version import version as _version

#: the version of this code: the source checkout's pyproject.toml, else the installed package
#: metadata (pyphongcl/_version.py)
__version__: str = _version()

__all__ = [
    "Camera", "MeshScene", "load_scene", "read_gbuffer", "read_image", "write_gbuffer",
    "write_image", "DeviceGBuffer", "DeviceImage", "DirectionalLights", "GBuffer", "Material", "PRECISIONS",
    "PointLights", "Shader", "ShadowMap", "SpotLights", "Variant", "choose_device", "describe_devices", "linear_to_srgb",
    "list_devices", "culling", "precision", "reference", "TONEMAPS", "tone_map", "Texture", "specular_normalisation", "srgb_to_linear", "to_rgb8",
]
