"""The passes pyphongcl.Shader runs, each on the program layer (pyphongcl/_cl.py):

    upload.py   GBuffer -> DeviceGBuffer (planar layout, checks)          kernels/gbuffer.cl
    raster.py   MeshScene + Camera -> DeviceGBuffer (a visibility buffer)  kernels/raster.cl
    culling.py  per-tile ranged-light lists (cpu target)                   kernels/cull.cl
    shading.py  materials and lights packed by name, the variant, launches  kernels/phong.cl
"""
