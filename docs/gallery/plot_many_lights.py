"""
Many lights and tiled culling
=============================

A thousand small ranged lights over the demo's floor. With ``culling="auto"`` the shader
builds, per 16×16 tile, the list of lights whose reach touches the tile's pixels and shades
each tile with its list only. :meth:`pyphongcl.Shader.light_counts` returns those per-tile
counts, and :func:`pyphongcl.culling.heatmap` draws them: black is no light, white the most.
"""

import matplotlib.pyplot as plt
import numpy as np

import pyphongcl as pp

shader = pp.Shader()
gbuf, materials, _, camera = pp.scene.demo_scene(256, 160)
dev = shader.upload(gbuf)

rng = np.random.default_rng(1)
lights = pp.PointLights(rng.uniform((-6, 0.2, -12), (6, 2, 2), (1000, 3)),
                        rng.uniform(0, 0.15, (1000, 3)),
                        range=1.5, falloff="linear", falloff_start=0.5)
img = shader.shade(dev, materials, lights, ambient_light=0.05, model="blinn-phong",
                   precision="fast", culling=True, tile=16)
print(shader.last_culling_stats)

counts = shader.light_counts(dev, lights, tile=16)
heat = pp.culling.heatmap(counts, 16, dev.height, dev.width)

fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3))
a.imshow(pp.linear_to_srgb(np.clip(img, 0, 1)))
a.set_title("1000 ranged lights, culled")
b.imshow(heat)
b.set_title(f"lights per tile (max {counts.max()})")
for ax in (a, b):
    ax.axis("off")
fig.tight_layout()
plt.show()
