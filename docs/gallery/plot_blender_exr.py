"""
A Blender-style EXR, re-lit
===========================

Blender writes its render passes into one multilayer EXR: ``ViewLayer.Position.X``,
``ViewLayer.Normal.X``, ``ViewLayer.IndexMA.X``, ``ViewLayer.Depth.Z`` and so on, with 1e10 in
Depth where nothing was hit. The script writes such a file with OpenImageIO (from the demo's
G-buffer, standing in for a render), reads it back with :func:`pyphongcl.read_gbuffer`
(``material="index"``: the material index pass selects the materials) and lights it twice.
"""

import tempfile

import matplotlib.pyplot as plt
import numpy as np
import OpenImageIO as oiio

import pyphongcl as pp

gbuf, materials, _, camera = pp.scene.demo_scene(240, 150)
fg = gbuf.material_id >= 0
position = np.where(fg[..., None], gbuf.position, 0).astype(np.float32)
normal = np.where(fg[..., None], gbuf.normal, 0).astype(np.float32)
depth = np.where(fg, np.linalg.norm(gbuf.position - gbuf.camera_position, axis=-1), 1e10)
index = np.where(fg, gbuf.material_id, 0).astype(np.float32)

names = ([f"ViewLayer.Position.{c}" for c in "XYZ"] + [f"ViewLayer.Normal.{c}" for c in "XYZ"]
         + ["ViewLayer.IndexMA.X", "ViewLayer.Depth.Z"])
pixels = np.concatenate([position, normal, index[..., None],
                         depth[..., None].astype(np.float32)], axis=-1)
path = f"{tempfile.mkdtemp()}/render.exr"
spec = oiio.ImageSpec(gbuf.width, gbuf.height, len(names), oiio.FLOAT)
spec.channelnames = tuple(names)
out = oiio.ImageOutput.create(path)
out.open(path, spec)
out.write_image(np.ascontiguousarray(pixels))
out.close()

g = pp.read_gbuffer(path, layer="ViewLayer", material="index",
                    camera_position=gbuf.camera_position)
shader = pp.Shader()
# both sets have the same kinds of light, so both frames run one compiled kernel
warm = [pp.DirectionalLights([(0.5, -1, 0.2)], [(0.15, 0.1, 0.05)]),
        pp.PointLights([(3, 4, 0), (-3, 2, -4)], [(1.0, 0.7, 0.4), (0.4, 0.3, 0.2)])]
cold = [pp.DirectionalLights([(-0.3, -1, -0.5)], [(0.5, 0.6, 0.9)]),
        pp.PointLights([(0, 1.5, -3), (2, 1, 1)], [(0.2, 0.6, 1.0), (0.1, 0.1, 0.2)])]

fig, axes = plt.subplots(1, 2, figsize=(9, 3))
for ax, (title, lights) in zip(axes, [("warm point lights", warm), ("cold sun and fill", cold)]):
    img = shader.shade(g, materials, lights, ambient_light=0.05, model="blinn-phong")
    ax.imshow(pp.linear_to_srgb(np.clip(img, 0, 1)))
    ax.set_title(title)
    ax.axis("off")
fig.tight_layout()
plt.show()
