"""trimesh, imported on first use: `import pyphongcl` stays light."""


def _trimesh():
    import trimesh  # imported on first use: `import pyphongcl` stays light

    return trimesh
