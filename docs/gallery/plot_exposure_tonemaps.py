"""
Exposure and tone maps
======================

A bright frame (strong lights: values well above 1) through the three tone maps of
:func:`pyphongcl.tone_map` / :func:`pyphongcl.write_image` at two exposures. ``"clamp"`` clips
at 1, ``"reinhard"`` is x/(1 + x) per channel, ``"aces"`` Narkowicz's fit of the ACES filmic
curve; exposure multiplies the colour by 2^stops first.
"""

import matplotlib.pyplot as plt
import numpy as np

import pyphongcl as pp

gbuf, materials, _, camera = pp.scene.demo_scene(160, 100)
bright = pp.scene.demo_lights(8, total_intensity=9.0)      # four times the demo's
img = pp.Shader().shade(gbuf, materials, bright, ambient_light=0.2, model="blinn-phong")
print(f"largest value {img.max():.2f}")

fig, axes = plt.subplots(2, len(pp.TONEMAPS), figsize=(9, 4))
for row, stops in enumerate([0.0, -1.5]):
    for col, curve in enumerate(pp.TONEMAPS):
        mapped = pp.tone_map(img, exposure=stops, tonemap=curve)
        axes[row, col].imshow(pp.linear_to_srgb(np.clip(mapped, 0, 1)))
        axes[row, col].set_title(f"{curve}, exposure {stops:+g}", fontsize=9)
        axes[row, col].axis("off")
fig.tight_layout()
plt.show()
