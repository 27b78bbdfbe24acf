"""
Precision modes and their errors
================================

The same frame in the three precision modes, each with its error image against
:func:`pyphongcl.reference.shade`, the NumPy float64 twin of the kernels. The error images are
scaled to the largest error of the fast mode, so the three are comparable; the numbers are the
largest absolute error in any channel and the a-priori bound the shader reports for the scene
(``shader.last_error_bound``).
"""

import matplotlib.pyplot as plt
import numpy as np

import pyphongcl as pp

shader = pp.Shader()
gbuf, materials, lights, camera = pp.scene.demo_scene(192, 120, lights=8)
kw = dict(ambient_light=0.1, model="blinn-phong")
ref = pp.reference.shade(gbuf, materials, lights, **kw)

modes = ["fast", "float32", "float64"]
images, errors, bounds = {}, {}, {}
for mode in modes:
    images[mode] = shader.shade(gbuf, materials, lights, precision=mode, **kw)
    errors[mode] = np.abs(images[mode].astype(np.float64) - ref).max(axis=-1)
    bounds[mode] = shader.last_error_bound

fig, axes = plt.subplots(2, 3, figsize=(9, 4.2))
for col, mode in enumerate(modes):
    axes[0, col].imshow(pp.linear_to_srgb(np.clip(images[mode], 0, 1)))
    axes[0, col].set_title(mode)
    im = axes[1, col].imshow(np.log10(errors[mode] + 1e-16), cmap="magma", vmin=-16, vmax=-4)
    axes[1, col].set_title(f"max {errors[mode].max():.1e} (bound {bounds[mode]:.1e})",
                           fontsize=8)
for ax in axes.flat:
    ax.axis("off")
fig.tight_layout()
fig.colorbar(im, ax=axes[1, :], shrink=0.8, label="log10 error")
plt.show()

# %%
# ``precision="auto"`` shades in fast with the error bound computed with the frame (each
# pixel's own, from the terms it sums) and re-shades only the tiles whose bound exceeds the
# tolerance (half an 8-bit level, 2.0e-3, by default) in float32, then float64. The a-priori
# bounds above assume the worst pixel the inputs allow (in Blinn-Phong a condition of 16 on
# the exponent term); the frame's bound is the largest pixel's own:
shader.shade(gbuf, materials, lights, precision="auto", **kw)
print(shader.last_precision, shader.last_error_bound)
_, bound = shader.shade(gbuf, materials, lights, precision="fast", error_bound=True, **kw)
print("fast: frame bound", float(bound.max()))
