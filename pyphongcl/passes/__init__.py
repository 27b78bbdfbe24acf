"""The passes pyphongcl.Shader runs, each on the program layer (pyphongcl/_cl.py); kernels
under kernels/:

    upload.py         GBuffer -> DeviceGBuffer (planar layout, checks)     gbuffer.cl, gbuffer16.cl
    raster.py         MeshScene + Camera -> DeviceGBuffer (visibility)     raster/visibility.cl
      raster_visibility.py  the visibility launches, the resolve to host arrays
      raster_scene.py    the scene's device copy, the camera block         raster/convert.cl
      raster_atomics.py  the atomic path a device takes, self-checked
      raster_gbuffer.py  RasterGBuffer, the pass's result
    shadow_depth.py   MeshScene + light matrices -> shadow maps            raster/shadow_depth.cl
    shadow_lights.py  shadowed lights packed for the shading kernel        shadow.h
    tile_lists.py     per-tile ranged-light lists (cpu target)             cull.cl
    shading.py        materials and lights packed by name, the variant     phong.cl
    plan.py           one frame's decisions and pass sequence (FramePlan)
    memo.py           the last frame's packing and uploads, reused while unchanged
"""
