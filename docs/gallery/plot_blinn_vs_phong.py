"""
Blinn-Phong against Phong highlights
====================================

Three shiny spheres under one light, shininess n = 8, 32 and 128 from left to right, shaded
with ``model="phong"`` (S = max(R·V, 0)^n) and ``model="blinn-phong"`` (S = max(N·H, 0)^n).
For the same n, Blinn-Phong's highlight is wider (N·H falls off more slowly than R·V); it
matches Phong's at about four times the exponent.
"""

import matplotlib.pyplot as plt
import numpy as np

import pyphongcl as pp

# three unit spheres side by side, seen from far along +z, as a G-buffer made with NumPy
exponents = [8, 32, 128]
size = 96
y, x = np.mgrid[1:-1:size * 1j, -1:1:size * 1j]
x = np.concatenate([x] * len(exponents), axis=1)
y = np.concatenate([y] * len(exponents), axis=1)
r2 = x * x + y * y
normal = np.stack([x, y, np.sqrt(np.clip(1 - r2, 0, 1))], axis=-1)
column = np.arange(normal.shape[1]) // size                 # which sphere: 0, 1, 2
centre = np.stack([3.0 * column - 3.0, 0 * column, 0 * column], axis=-1)
position = normal + centre[None, :, :]
ids = np.where(r2 < 1, column[None, :], -1)
gbuf = pp.GBuffer(position=position, normal=normal, view=np.broadcast_to((0, 0, 1), normal.shape),
                  material_id=ids)
blue = (0.15, 0.2, 0.6)
materials = [pp.Material(ambient=blue, diffuse=blue, specular=0.8, shininess=n)
             for n in exponents]
light = pp.DirectionalLights([(-1, -1, -1.3)], [(1.0, 1.0, 1.0)])
shader = pp.Shader()

fig, axes = plt.subplots(2, 1, figsize=(7, 4.8))
for ax, model in zip(axes, ["phong", "blinn-phong"]):
    img = shader.shade(gbuf, materials, light, ambient_light=0.1, model=model)
    ax.imshow(pp.linear_to_srgb(np.clip(img, 0, 1)))
    ax.set_title(f"{model}, n = " + ", ".join(map(str, exponents)), fontsize=9)
    ax.axis("off")
fig.tight_layout()
plt.show()
