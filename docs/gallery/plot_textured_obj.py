"""
A textured OBJ
==============

The script writes an OBJ with texture coordinates and normals, an MTL whose ``map_Kd`` names a
checker texture, and the texture itself; :func:`pyphongcl.load_scene` reads all three and
:meth:`pyphongcl.Shader.rasterize` samples the texture on the device (bilinear, repeat wrap)
into the per-pixel diffuse colour that shading uses.
"""

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import pyphongcl as pp

d = Path(tempfile.mkdtemp())
checker = ((np.indices((64, 64)) // 8).sum(axis=0) % 2).astype(np.float32)
texture = np.stack([0.9 * checker + 0.1, 0.5 * checker + 0.2, 0.2 + 0 * checker], axis=-1)
pp.write_image(d / "checker.png", texture)          # 8-bit sRGB, decoded again on loading

(d / "quad.mtl").write_text("newmtl checker\nKa 0 0 0\nKd 1 1 1\nKs 0.3 0.3 0.3\nNs 32\n"
                            "map_Kd checker.png\n")
(d / "quad.obj").write_text(
    "mtllib quad.mtl\n"
    "v -2 0 -2\nv 2 0 -2\nv 2 0 2\nv -2 0 2\n"
    "vt 0 0\nvt 2 0\nvt 2 2\nvt 0 2\n"                 # the checker twice across: repeat wrap
    "vn 0 1 0\n"
    "usemtl checker\n"
    "f 1/1/1 4/4/1 3/3/1\nf 1/1/1 3/3/1 2/2/1\n")

scene = pp.load_scene(d / "quad.obj")
print(len(scene.materials), "material(s), textured:", [t is not None for t in scene.textures])
cam = pp.Camera(position=(0, 2.5, 4), look_at=(0, 0, 0), up=(0, 1, 0), fov_y=50.0,
                width=240, height=150)
shader = pp.Shader()
dev = shader.rasterize(scene, cam)
lights = pp.PointLights([(1, 2, 1), (-1.5, 1.5, -0.5)], [(0.9, 0.9, 0.9), (0.4, 0.4, 0.6)])
img = shader.shade(dev, scene.materials, lights, ambient_light=0.1, model="blinn-phong")

plt.figure(figsize=(5, 3.2))
plt.imshow(pp.linear_to_srgb(np.clip(img, 0, 1)))
plt.axis("off")
plt.title("map_Kd sampled by the rasteriser")
plt.show()
