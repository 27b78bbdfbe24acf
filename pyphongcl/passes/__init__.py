"""The passes pyphongcl.Shader runs, each on the program layer (pyphongcl/_cl.py):

    upload.py   GBuffer -> DeviceGBuffer (planar layout, checks)          kernels/gbuffer.cl
    raster.py   MeshScene + Camera -> DeviceGBuffer (a visibility buffer)  kernels/raster/visibility.cl
                (raster_scene.py, raster_atomics.py, raster_gbuffer.py beside it)
    shadow_depth.py  MeshScene + light matrices -> shadow maps            kernels/raster/shadow_depth.cl
    shadow_lights.py shadowed lights packed for the shading kernel        kernels/shadow.h
    culling.py  per-tile ranged-light lists (cpu target)                   kernels/cull.cl
    shading.py  materials and lights packed by name, the variant, launches  kernels/phong.cl
"""
