"""
Shadow maps
===========

A ball on a floor under a sun and a spot light, each with a shadow map made on the device
(:meth:`pyphongcl.Shader.shadow_maps`), beside the same frame without shadows and the sun's
depth map.
"""

import tempfile

import matplotlib.pyplot as plt
import numpy as np
import trimesh

import pyphongcl as pp

path = f"{tempfile.mkdtemp()}/room.obj"
trimesh.util.concatenate([trimesh.creation.box((8, 0.2, 8)),
                          trimesh.creation.icosphere(radius=1).apply_translation((0, 1, 0))]
                         ).export(path)
scene = pp.load_scene(path)
cam = pp.Camera(position=(0, 3, 6), look_at=(0, 0.8, 0), up=(0, 1, 0), fov_y=45.0,
                width=240, height=150)

shader = pp.Shader()
dev = shader.rasterize(scene, cam)
sun = pp.DirectionalLights([(0.5, -1.0, 0.3)], [(0.8, 0.75, 0.7)])
lamp = pp.SpotLights([(-2, 4, 1)], [(0.45, -1, -0.2)], [(0.9, 0.9, 1.0)],
                     inner_angle=20, outer_angle=30)
maps = shader.shadow_maps(scene, [sun, lamp], size=512)
shadowed = [sun.with_shadow_maps(maps[0]), lamp.with_shadow_maps(maps[1])]

kw = dict(ambient_light=0.1, model="blinn-phong", precision="fast")
plain = shader.shade(dev, scene.materials, [sun, lamp], **kw)
lit = shader.shade(dev, scene.materials, shadowed, **kw)

fig, axes = plt.subplots(1, 3, figsize=(10, 2.6))
axes[0].imshow(pp.linear_to_srgb(np.clip(plain, 0, 1)))
axes[0].set_title("no shadow maps")
axes[1].imshow(pp.linear_to_srgb(np.clip(lit, 0, 1)))
axes[1].set_title("sun and spot with shadow maps")
axes[2].imshow(maps[0][0].depth[0], cmap="gray")
axes[2].set_title("the sun's depth map")
for ax in axes:
    ax.axis("off")
fig.tight_layout()
plt.show()
