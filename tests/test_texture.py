"""Base-colour textures on the host: reading them (read_texture in pyphongcl/meshes/textures.py,
load_scene with MTL map_Kd and glTF baseColorTexture), the sRGB decoding, the per-material
tables and the MeshScene checks. The device side (sampling in the raster resolve) is in
tests/test_raster.py (`-k texture`). The files are written here, with OpenImageIO (PNG, EXR)
and by hand (OBJ, MTL, glTF/GLB): trimesh's exporters need Pillow, which is not a dependency."""

from __future__ import annotations

import base64
import json
import re
import struct

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")
oiio = pytest.importorskip("OpenImageIO")

import pyphongcl as pp  # noqa: E402
from pyphongcl import _cl, layout  # noqa: E402
from pyphongcl.meshes import MeshScene, Texture, read_texture, srgb_to_linear  # noqa: E402

#: the quad [0, 1]^2 at z = 0 with texture coordinates (s, t) = (x, y), two triangles
QUAD = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float64)
QUAD_FACES = np.array([[0, 1, 2], [0, 2, 3]])


def write_image(path, pixels, fmt="uint8"):
    """(H, W, C) pixels to `path` with OpenImageIO (row 0 at the top)."""
    pixels = np.ascontiguousarray(pixels)
    out = oiio.ImageOutput.create(str(path))
    assert out is not None, oiio.geterror()
    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], fmt)
    assert out.open(str(path), spec), out.geterror()
    assert out.write_image(pixels), out.geterror()
    out.close()
    return path


def random_rgb8(rng, h, w):
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)


def decoded(rgb8):
    """The float32 linear texels the loader must make of 8-bit sRGB texels (IEC 61966-2-1)."""
    c = rgb8.astype(np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def write_quad_obj(folder, map_kd="map_Kd tex.png", kd="Kd 0.5 0.75 1.0", with_vt=True,
                   name="quad"):
    """quad.obj + quad.mtl in `folder` (material "tex": the MTL lines given); returns the OBJ
    path."""
    lines = ["mtllib quad.mtl"] + [f"v {x:g} {y:g} {z:g}" for x, y, z in QUAD]
    if with_vt:
        lines += [f"vt {x:g} {y:g}" for x, y, _ in QUAD]
    lines.append("usemtl tex")
    for f in QUAD_FACES + 1:
        lines.append("f " + " ".join(f"{i}/{i}" if with_vt else f"{i}" for i in f))
    (folder / f"{name}.obj").write_text("\n".join(lines) + "\n")
    (folder / "quad.mtl").write_text("\n".join(["newmtl tex", kd, map_kd, "Ks 0 0 0"]) + "\n")
    return folder / f"{name}.obj"


def write_quad_gltf(path, images, materials=None, prims=None, embed="glb"):
    """A glTF file of the quad: `images` a list of PNG file paths; `materials` glTF material
    dicts (default: one, base colour texture 0, factor (0.5, 0.75, 1, 1), metallic 0);
    `prims`: the material index of each primitive (primitive k: the quad moved by 2 k along
    x; default [0]).
    embed: "glb" (images in the binary chunk), "data" (.gltf, data URIs) or "file" (.gltf, the
    image files by relative URI). Texture coordinates in glTF's convention (t down)."""
    if materials is None:
        materials = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0},
                                               "baseColorFactor": [0.5, 0.75, 1.0, 1.0],
                                               "metallicFactor": 0.0}}]
    prims = [0] if prims is None else prims
    n = len(prims)
    uv = np.stack([QUAD[:, 0], 1.0 - QUAD[:, 1]], axis=1).astype(np.float32)
    idx = QUAD_FACES.astype(np.uint16).ravel()
    blob = bytearray(uv.tobytes() + idx.tobytes() + b"\0\0")
    views = [dict(buffer=0, byteOffset=0, byteLength=32), dict(buffer=0, byteOffset=32,
                                                               byteLength=12)]
    accessors = [dict(bufferView=0, componentType=5126, count=4, type="VEC2"),
                 dict(bufferView=1, componentType=5123, count=6, type="SCALAR")]
    for k in range(n):   # primitive k: the quad moved by 2 k along x
        pos = (QUAD + (2.0 * k, 0.0, 0.0)).astype(np.float32)
        views.append(dict(buffer=0, byteOffset=len(blob), byteLength=48))
        accessors.append(dict(bufferView=len(views) - 1, componentType=5126, count=4,
                              type="VEC3", min=pos.min(axis=0).tolist(),
                              max=pos.max(axis=0).tolist()))
        blob += pos.tobytes()
    header_images = []
    for p in images:
        data = open(p, "rb").read()
        if embed == "glb":
            views.append(dict(buffer=0, byteOffset=len(blob), byteLength=len(data)))
            header_images.append(dict(bufferView=len(views) - 1, mimeType="image/png"))
            blob += data + b"\0" * (-len(data) % 4)
        elif embed == "data":
            header_images.append(dict(uri="data:image/png;base64,"
                                      + base64.b64encode(data).decode()))
        else:
            header_images.append(dict(uri=p.name))
    buffer = dict(byteLength=len(blob))
    if embed != "glb":
        buffer["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    header = dict(
        asset=dict(version="2.0"), scene=0, scenes=[dict(nodes=[0])], nodes=[dict(mesh=0)],
        meshes=[dict(name="quad", primitives=[
            dict(attributes=dict(POSITION=2 + k, TEXCOORD_0=0), indices=1, material=m)
            for k, m in enumerate(prims)])],
        materials=materials, textures=[dict(source=i) for i in range(len(images))],
        images=header_images, buffers=[buffer], bufferViews=views, accessors=accessors)
    if embed == "glb":
        js = json.dumps(header).encode()
        js += b" " * (-len(js) % 4)
        body = struct.pack("<II", len(js), 0x4E4F534A) + js
        body += struct.pack("<II", len(blob), 0x004E4942) + bytes(blob)
        path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
    else:
        path.write_text(json.dumps(header))
    return path


# -- sRGB and read_texture ------------------------------------------------------------------------
def test_srgb_to_linear_known_values():
    x = np.array([0.0, 0.04045, 0.5, 1.0])
    np.testing.assert_allclose(srgb_to_linear(x), [0.0, 0.04045 / 12.92, 0.21404114, 1.0],
                               rtol=1e-7)
    # continuous (within rounding) at the knee, monotone
    knee = srgb_to_linear(np.array([0.04045, np.nextafter(0.04045, 1.0)]))
    assert knee[1] >= knee[0] and knee[1] - knee[0] < 1e-7


def test_read_texture_8_and_16_bit_png_decoded_exr_linear(tmp_path):
    rng = np.random.default_rng(1)
    rgb8 = random_rgb8(rng, 3, 5)
    t8 = read_texture(write_image(tmp_path / "a.png", rgb8))
    assert t8.image.shape == (3, 5, 3) and t8.image.dtype == np.float32
    assert np.array_equal(t8.image, decoded(rgb8))
    assert not t8.image.flags.writeable

    rgb16 = rng.integers(0, 65536, (4, 2, 3), dtype=np.uint16)
    t16 = read_texture(write_image(tmp_path / "b.png", rgb16, "uint16"))
    want = srgb_to_linear(rgb16 / 65535.0).astype(np.float32)
    np.testing.assert_allclose(t16.image, want, rtol=2e-7, atol=1e-9)
    assert len(np.unique(t16.image)) > 12   # the low bits survive (8 bits would merge some)

    rgba = rng.uniform(0, 4, (2, 3, 4)).astype(np.float32)
    rgba[0, 0, 1] = -0.25
    with pytest.warns(RuntimeWarning, match="1 negative or non-finite"):
        tx = read_texture(write_image(tmp_path / "c.exr", rgba, "float"))
    want = np.maximum(rgba[:, :, :3], 0)
    assert np.array_equal(tx.image, want)   # linear, R, G, B by name, alpha dropped

    grey = rng.integers(0, 256, (2, 2, 1), dtype=np.uint8)
    tg = read_texture(write_image(tmp_path / "g.png", grey))
    assert np.array_equal(tg.image, np.repeat(decoded(grey), 3, axis=2))
    assert np.array_equal(read_texture(tmp_path / "a.png", srgb=False).image,
                          (rgb8 / 255.0).astype(np.float32))

    with pytest.raises(FileNotFoundError):
        read_texture(tmp_path / "missing.png")
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="bad.png"):
        read_texture(tmp_path / "bad.png")


def test_texture_validation():
    assert Texture(np.zeros((2, 3))).image.shape == (2, 3, 3)
    for bad, match in ((np.zeros((2, 3, 4)), "H, W, 3"), (np.zeros((0, 3, 3)), "H, W, 3"),
                       (np.full((1, 1, 3), np.nan), "NaN"), (-np.ones((1, 1, 3)), "negative")):
        with pytest.raises(ValueError, match=match):
            Texture(bad)


# -- loading --------------------------------------------------------------------------------------
def test_obj_map_kd_loaded_with_uvs(tmp_path):
    rgb8 = random_rgb8(np.random.default_rng(2), 4, 4)
    write_image(tmp_path / "tex.png", rgb8)
    scene = pp.load_scene(write_quad_obj(tmp_path))
    assert scene.has_textures and len(scene.textures) == len(scene.materials) == 1
    assert np.array_equal(scene.textures[0].image, decoded(rgb8))
    np.testing.assert_array_equal(scene.materials[0].diffuse, [0.5, 0.75, 1.0])   # Kd exact
    # the corners' texture coordinates are trimesh's visual.uv = (x, y) of this quad
    np.testing.assert_array_equal(scene.uvs, scene.triangles[:, :, :2])


def test_obj_map_kd_options_folders_and_missing_files(tmp_path):
    rgb8 = random_rgb8(np.random.default_rng(3), 2, 2)
    (tmp_path / "maps").mkdir()
    write_image(tmp_path / "maps" / "my tex.png", rgb8)
    with pytest.warns(RuntimeWarning, match=r"options -s -o -clamp are ignored"):
        scene = pp.load_scene(write_quad_obj(
            tmp_path, map_kd=r"map_Kd -s 2 2 1 -o 0.5 0.5 -clamp on maps\my tex.png", kd=""))
    assert np.array_equal(scene.textures[0].image, decoded(rgb8))
    # no Kd with a texture: the texture alone
    np.testing.assert_array_equal(scene.materials[0].diffuse, [1.0, 1.0, 1.0])

    with pytest.warns(RuntimeWarning, match=r"map_Kd file 'nowhere.png' not found"):
        scene = pp.load_scene(write_quad_obj(tmp_path, map_kd="map_Kd nowhere.png"))
    assert not scene.has_textures and scene.uvs is None and scene.textures == [None]
    np.testing.assert_array_equal(scene.materials[0].diffuse, [0.5, 0.75, 1.0])

    (tmp_path / "broken.png").write_bytes(b"\x89PNG broken")
    with pytest.warns(RuntimeWarning, match="cannot read its texture"):
        scene = pp.load_scene(write_quad_obj(tmp_path, map_kd="map_Kd broken.png"))
    assert not scene.has_textures


def test_obj_without_texture_coordinates_keeps_constant_diffuse(tmp_path):
    write_image(tmp_path / "tex.png", random_rgb8(np.random.default_rng(4), 2, 2))
    with pytest.warns(RuntimeWarning, match="no texture coordinates"):
        scene = pp.load_scene(write_quad_obj(tmp_path, with_vt=False))
    assert scene.has_textures and np.all(np.isnan(scene.uvs))


def test_untextured_files_have_no_texture_data(tmp_path):
    scene = pp.load_scene(write_quad_obj(tmp_path, map_kd=""))   # vt, but no map_Kd
    assert not scene.has_textures and scene.uvs is None and scene.textures == [None]
    box = tmp_path / "box.glb"
    trimesh.creation.box().export(box)
    scene = pp.load_scene(box)
    assert not scene.has_textures and scene.uvs is None


@pytest.mark.parametrize("embed", ["glb", "data", "file"])
def test_gltf_base_color_texture_and_factor(tmp_path, embed):
    rgb8 = random_rgb8(np.random.default_rng(5), 3, 4)
    png = write_image(tmp_path / "base.png", rgb8)
    path = tmp_path / ("quad.glb" if embed == "glb" else "quad.gltf")
    scene = pp.load_scene(write_quad_gltf(path, [png], embed=embed))
    assert scene.has_textures
    assert np.array_equal(scene.textures[0].image, decoded(rgb8))
    # the factor multiplies the texture: diffuse = base * (1 - metallic), trimesh's 8-bit base
    b8 = np.round(np.array([0.5, 0.75, 1.0]) * 255) / 255
    np.testing.assert_allclose(scene.materials[0].diffuse, b8, rtol=1e-12)
    # trimesh flips glTF's t: (s, t) = (x, y) again
    np.testing.assert_allclose(scene.uvs, scene.triangles[:, :, :2], atol=1e-7)


def test_gltf_materials_that_look_alike_get_their_own_textures(tmp_path):
    """Two unnamed materials with the same factors and different images, one primitive each:
    trimesh keeps no material index, and load_scene binds its material objects to the file's
    materials through the primitives' order (checked against their vertex counts)."""
    rng = np.random.default_rng(6)
    a, b = random_rgb8(rng, 2, 2), random_rgb8(rng, 3, 1)
    pngs = [write_image(tmp_path / "a.png", a), write_image(tmp_path / "b.png", b)]
    mats = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": i}, "metallicFactor": 0.0}}
            for i in range(2)]
    scene = pp.load_scene(write_quad_gltf(tmp_path / "two.glb", pngs, mats, prims=[1, 0, 1]))
    assert len(scene.materials) == 2 and len(scene.triangles) == 6
    want = [decoded(b), decoded(a), decoded(b)]
    for tri, m in zip(scene.triangles, scene.material_ids):
        k = int(tri[:, 0].min() // 2)   # the primitive
        assert np.array_equal(scene.textures[m].image, want[k])


def test_gltf_texcoord_set_and_sampler_warned(tmp_path):
    png = write_image(tmp_path / "a.png", random_rgb8(np.random.default_rng(7), 2, 2))
    mats = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0, "texCoord": 1}}}]
    with pytest.warns(RuntimeWarning, match="TEXCOORD_1"):
        scene = pp.load_scene(write_quad_gltf(tmp_path / "t1.glb", [png], mats))
    assert not scene.has_textures
    path = write_quad_gltf(tmp_path / "clamp.gltf", [png], embed="file")
    header = json.loads(path.read_text())
    header["samplers"] = [{"wrapS": 33071, "wrapT": 33071}]
    header["textures"][0]["sampler"] = 0
    path.write_text(json.dumps(header))
    with pytest.warns(RuntimeWarning, match="does not repeat"):
        scene = pp.load_scene(path)
    assert scene.has_textures


def test_mirroring_node_transform_keeps_uvs_with_their_corners(tmp_path):
    png = write_image(tmp_path / "a.png", random_rgb8(np.random.default_rng(8), 2, 2))
    path = write_quad_gltf(tmp_path / "m.gltf", [png], embed="file")
    header = json.loads(path.read_text())
    header["nodes"][0]["scale"] = [-1.0, 1.0, 1.0]
    path.write_text(json.dumps(header))
    scene = pp.load_scene(path)
    # the winding was reversed; each corner still carries its own coordinates: s = -x, t = y
    np.testing.assert_allclose(scene.uvs[..., 0], -scene.triangles[..., 0], atol=1e-7)
    np.testing.assert_allclose(scene.uvs[..., 1], scene.triangles[..., 1], atol=1e-7)


def test_scene_from_trimesh_uses_an_8_bit_image_trimesh_loaded():
    """Without a file (a trimesh object made in code) only trimesh's own image can be had:
    an object with PIL's `convert` (Pillow is not installed here: a stand-in)."""
    rgb8 = random_rgb8(np.random.default_rng(9), 2, 3)

    class Image:
        def convert(self, mode):
            assert mode == "RGB"
            return rgb8

    mesh = trimesh.Trimesh(QUAD, QUAD_FACES, process=False)
    mat = trimesh.visual.material.SimpleMaterial(diffuse=(255, 255, 255, 255))
    mat.image = Image()
    mesh.visual = trimesh.visual.TextureVisuals(uv=QUAD[:, :2], material=mat)
    scene = pp.meshes.scene_from_trimesh(mesh)
    assert np.array_equal(scene.textures[0].image, decoded(rgb8))


def test_meshscene_texture_checks():
    tri = QUAD[QUAD_FACES]
    nrm = np.tile((0.0, 0.0, 1.0), (2, 3, 1))
    tex = Texture(np.ones((1, 1, 3)))
    mats = [pp.Material()]
    s = MeshScene(tri, nrm, [0, 0], mats, uvs=tri[:, :, :2], textures=[tex])
    assert s.has_textures
    assert MeshScene(tri, nrm, [0, 0], mats).textures == [None]
    with pytest.raises(ValueError, match="need texture coordinates"):
        MeshScene(tri, nrm, [0, 0], mats, textures=[tex])
    with pytest.raises(ValueError, match="one entry"):
        MeshScene(tri, nrm, [0, 0], mats, uvs=tri[:, :, :2], textures=[tex, None])
    with pytest.raises(TypeError, match="Texture or None"):
        MeshScene(tri, nrm, [0, 0], mats, uvs=tri[:, :, :2], textures=[np.ones((1, 1, 3))])
    with pytest.raises(ValueError, match=r"shape \(2, 3, 2\)"):
        MeshScene(tri, nrm, [0, 0], mats, uvs=tri[:, :2, :2], textures=[tex])
    with pytest.raises(ValueError, match="infinite"):
        MeshScene(tri, nrm, [0, 0], mats, uvs=np.full((2, 3, 2), np.inf), textures=[tex])


# -- layout ---------------------------------------------------------------------------------------
def test_texture_tables_pack_by_name():
    f = layout.TEXTURE_F.pack(2, kd=[[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    np.testing.assert_array_equal(f[layout.TEXTURE_F.rows("kd")], [[0.1, 0.4], [0.2, 0.5],
                                                                    [0.3, 0.6]])
    i = layout.TEXTURE_I.pack(2, offset=[0, 16], width=[4, 0], height=[4, 0])
    assert i[layout.TEXTURE_I.offset["offset"], 1] == 16
    header = (_cl.kernel_dir() / "layout.h").read_text()
    for name in ("TXF_KD", "TXI_OFFSET", "TXI_WIDTH", "TXI_HEIGHT", "TEXEL_CHANNELS"):
        assert f"#define {name} " in header


def test_texture_kernel_indexes_packed_arrays_by_name():
    """kernels/texture.h reads the TEXTURE_F/_I tables and the texels only by layout.h names
    (tests/test_layout.py's rule, for the file it does not list)."""
    code = re.sub(r"/\*.*?\*/|//[^\n]*", " ", (_cl.kernel_dir() / "texture.h").read_text(),
                  flags=re.S)
    assert "TXF_KD" in code and "TXI_OFFSET" in code and "TEXEL_CHANNELS" in code
    bare = re.findall(r"\b(tex_f|tex_i|texels)\[\s*\d", code)
    bare += re.findall(r"\b(tex_f|tex_i)\[\s*\(?\s*\d", code)
    assert not bare, bare
    assert '#include "texture.h"' in (_cl.kernel_dir() / "raster.cl").read_text()
