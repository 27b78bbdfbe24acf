"""pyphongcl: deferred Phong and Blinn-Phong shading with many lights, in OpenCL.

    import pyphongcl as pp
    shader = pp.Shader()
    img = shader.shade(gbuf, materials, lights, precision="fast")

Modules: device (platform/device choice), gbuffer (GBuffer), lights, materials, variants (kernel
feature flags and build options), shader (Shader), reference (NumPy float64 twin), color,
scene (the built-in demo scene), cli (the `pyphongcl` command).
"""

from . import reference
from .color import linear_to_srgb, to_rgb8
from .device import choose_device, describe_devices, list_devices
from .gbuffer import GBuffer
from .lights import DirectionalLights, PointLights
from .materials import Material, specular_normalisation
from .shader import DeviceGBuffer, DeviceImage, Shader
from .variants import PRECISIONS, Variant

__version__ = "0.1.0"

__all__ = [
    "DeviceGBuffer", "DeviceImage", "DirectionalLights", "GBuffer", "Material", "PRECISIONS",
    "PointLights", "Shader", "Variant", "choose_device", "describe_devices", "linear_to_srgb",
    "list_devices", "reference", "specular_normalisation", "to_rgb8",
]
