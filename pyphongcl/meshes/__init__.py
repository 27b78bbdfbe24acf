"""Triangle scenes: the MeshScene the rasteriser consumes, and load_scene (trimesh) that fills it.

A MeshScene is a flat world-space triangle soup: every triangle carries its own three corner
positions and corner normals, and a material id into `materials`. Node transforms are applied
at load time, so the rasteriser needs no scene graph.

One concern a module:

    mesh_scene         MeshScene, the triangle soup, and its checks
    loader             load_scene / scene_from_trimesh: a file or trimesh object -> MeshScene
    instancing         every geometry node at its world transform: corners, normals, uvs
    smoothing          crease-angle normals (auto smooth) for meshes that store none
    trimesh_materials  trimesh's materials as pp.Material (MTL values, per-face colours)
    pbr                the glTF metallic-roughness -> Blinn-Phong mapping (pbr_to_phong)
    textures           Texture, read_texture: base-colour images as linear RGB
    texture_finder     each material's base-colour image: an MTL map_Kd or a glTF image
    obj_mtl            an OBJ's material library: its map_Kd statements and their files
    gltf_images        a glTF/GLB file's base-colour images, bound to trimesh's materials
    trimesh_import     trimesh, imported on first use

Every name is importable from pyphongcl.meshes, as before the split.
"""

from ..color import srgb_to_linear  # noqa: F401 (importable here before the split)
from ..materials import Material  # noqa: F401 (importable here before the split)
from .loader import load_scene, scene_from_trimesh
from .mesh_scene import MeshScene
from .pbr import PBR_AMBIENT_FRACTION, PBR_DIELECTRIC_F0, PBR_SHININESS_RANGE, pbr_to_phong
from .smoothing import DEFAULT_SMOOTH_ANGLE
from .textures import Texture, read_texture
from .trimesh_materials import DEFAULT_MATERIAL, DEFAULT_MATERIAL_NAME

__all__ = ["DEFAULT_MATERIAL", "DEFAULT_MATERIAL_NAME", "DEFAULT_SMOOTH_ANGLE", "MeshScene",
           "PBR_AMBIENT_FRACTION",
           "PBR_DIELECTRIC_F0", "PBR_SHININESS_RANGE", "Texture", "load_scene", "pbr_to_phong",
           "read_texture", "scene_from_trimesh"]
