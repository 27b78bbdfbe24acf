"""
Blinn-Phong against Phong highlights
====================================

One shiny sphere under one light, shaded with ``model="phong"`` (S = max(R·V, 0)^n) and
``model="blinn-phong"`` (S = max(N·H, 0)^n) at three exponents. For the same n, Blinn-Phong's
highlight is wider (N·H falls off more slowly than R·V); it matches Phong's at about four times
the exponent.
"""

import matplotlib.pyplot as plt
import numpy as np

import pyphongcl as pp

# a unit sphere seen from +z, as a G-buffer made with NumPy
size = 96
y, x = np.mgrid[1:-1:size * 1j, -1:1:size * 1j]
r2 = x * x + y * y
inside = r2 < 1
z = np.sqrt(np.clip(1 - r2, 0, 1))
normal = np.stack([x, y, z], axis=-1)
gbuf = pp.GBuffer(position=normal, normal=normal, camera_position=(0, 0, 4),
                  material_id=np.where(inside, 0, -1))
light = pp.PointLights([(3, 3, 4)], [(1.0, 1.0, 1.0)])
shader = pp.Shader()

exponents = [8, 32, 128]
fig, axes = plt.subplots(2, 3, figsize=(7, 4.8))
for col, n in enumerate(exponents):
    mat = [pp.Material(ambient=(0.15, 0.2, 0.6), diffuse=(0.15, 0.2, 0.6), specular=0.8,
                       shininess=n)]
    for row, model in enumerate(["phong", "blinn-phong"]):
        img = shader.shade(gbuf, mat, light, ambient_light=0.1, model=model)
        axes[row, col].imshow(pp.linear_to_srgb(np.clip(img, 0, 1)))
        axes[row, col].set_title(f"{model}, n = {n}", fontsize=9)
        axes[row, col].axis("off")
fig.tight_layout()
plt.show()
