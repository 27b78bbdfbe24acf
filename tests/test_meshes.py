"""load_scene / scene_from_trimesh: files written here (OBJ + MTL by hand, STL, PLY and GLB
through trimesh's exporters), checked against positions, normals and materials computed
independently of pyphongcl.meshes (np.linalg.inv for the normal matrix, the glTF formulas
written out by hand)."""

from __future__ import annotations

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from trimesh.visual import TextureVisuals  # noqa: E402
from trimesh.visual.material import MultiMaterial, PBRMaterial, SimpleMaterial  # noqa: E402

import pyphongcl as pp  # noqa: E402
from pyphongcl import meshes  # noqa: E402
from pyphongcl.meshes import (  # noqa: E402
    DEFAULT_MATERIAL, MeshScene, load_scene, scene_from_trimesh)


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def geometric_normals(tris):
    return unit(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]))


def find_triangle(scene, corners, atol=1e-9):
    """Index of the scene triangle with the same corner set as `corners` (any order)."""
    corners = np.asarray(corners, np.float64)
    hits = []
    for i, tri in enumerate(scene.triangles):
        d = np.linalg.norm(tri[:, None, :] - corners[None, :, :], axis=-1)
        if np.all(d.min(axis=1) <= atol) and np.all(d.min(axis=0) <= atol):
            hits.append(i)
    assert len(hits) == 1, f"expected one triangle at {corners.tolist()}, found {hits}"
    return hits[0]


def corner_normal(scene, face, point, atol=1e-9):
    """The normal of `face` at its corner `point`."""
    d = np.linalg.norm(scene.triangles[face] - np.asarray(point, np.float64), axis=-1)
    k = int(np.argmin(d))
    assert d[k] <= atol
    return scene.normals[face, k]


def material_of(scene, face):
    i = scene.material_ids[face]
    return scene.materials[i], scene.material_names[i]


def check_invariants(scene):
    assert isinstance(scene, MeshScene)
    assert scene.triangles.dtype == np.float64 and scene.normals.shape == scene.triangles.shape
    assert scene.material_ids.dtype == np.int32
    assert np.all(np.isfinite(scene.normals))
    np.testing.assert_allclose(np.linalg.norm(scene.normals, axis=-1), 1.0, atol=1e-12)
    assert len(scene.material_names) == len(scene.materials)


# --------------------------------------------------------------------------------- OBJ / MTL

MTL = """\
newmtl red
Ka 0.011111 0.022222 0.033333
Kd 0.123456 0.234567 0.345678
Ks 0.5 0.25 0.125
Ns 37.5
newmtl blue
Ka 0
Kd 0.1 0.2 0.9
"""

OBJ_TWO_MATERIALS = """\
mtllib scene.mtl
v 0 0 0
v 1 0 0
v 0 1 0
v 1 1 0
v 2 0 0
v 2 1 0
vn 0 0 1
vn 0.6 0 0.8
vn 0 0.6 0.8
vn 0 0 1
usemtl red
f 1//1 2//2 3//3
usemtl blue
f 2//2 4//4 3//3
f 2//2 5//1 4//4
"""


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_obj_multi_material_exact_values(tmp_path):
    write(tmp_path, "scene.mtl", MTL)
    scene = load_scene(write(tmp_path, "scene.obj", OBJ_TWO_MATERIALS))
    check_invariants(scene)
    assert scene.triangle_count == 3
    assert sorted(scene.material_names) == ["blue", "red"]

    f_red = find_triangle(scene, [(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    f_blue = [find_triangle(scene, [(1, 0, 0), (1, 1, 0), (0, 1, 0)]),
              find_triangle(scene, [(1, 0, 0), (2, 0, 0), (1, 1, 0)])]
    red, red_name = material_of(scene, f_red)
    assert red_name == "red"
    assert [material_of(scene, f)[1] for f in f_blue] == ["blue", "blue"]
    # the exact MTL floats, not trimesh's 8-bit copies
    assert red.diffuse.tolist() == [0.123456, 0.234567, 0.345678]
    assert red.ambient.tolist() == [0.011111, 0.022222, 0.033333]
    assert red.specular.tolist() == [0.5, 0.25, 0.125]
    assert red.shininess == 37.5
    assert round(0.123456 * 255) / 255 != 0.123456  # 8 bits could not have given that
    # keys missing from the MTL take DEFAULT_MATERIAL's values, not trimesh's 0.4 grey / Ns 1
    blue = material_of(scene, f_blue[0])[0]
    assert blue.diffuse.tolist() == [0.1, 0.2, 0.9]
    assert blue.ambient.tolist() == [0, 0, 0]  # `Ka 0`: trimesh's 8-bit copy is 102/255
    assert blue.specular.tolist() == DEFAULT_MATERIAL.specular.tolist()
    assert blue.shininess == DEFAULT_MATERIAL.shininess
    # smooth normals from vn, at the right corners
    np.testing.assert_allclose(corner_normal(scene, f_red, (1, 0, 0)), [0.6, 0, 0.8])
    np.testing.assert_allclose(corner_normal(scene, f_red, (0, 1, 0)), [0, 0.6, 0.8])
    np.testing.assert_allclose(corner_normal(scene, f_blue[1], (2, 0, 0)), [0, 0, 1])


def test_obj_faces_without_material_and_flat_normals(tmp_path):
    write(tmp_path, "m.mtl", "newmtl shiny\nKd 0.25 0.5 0.75\nKs 1 1 1\nNs 100\n")
    obj = ("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nv 5 5 5\n"
           "f 1 3 2\n"            # clockwise seen from +z: normal -z
           "usemtl shiny\nf 1 2 4\n"
           "usemtl nosuchmaterial\nf 2 3 4\n"
           "f 5 5 5\n")           # degenerate: kept, finite normal
    scene = load_scene(write(tmp_path, "m.obj", obj))
    check_invariants(scene)
    assert scene.triangle_count == 4
    f0 = find_triangle(scene, [(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    np.testing.assert_allclose(scene.normals[f0], [[0, 0, -1]] * 3)
    f1 = find_triangle(scene, [(0, 0, 0), (1, 0, 0), (0, 0, 1)])
    np.testing.assert_allclose(scene.normals[f1], [[0, -1, 0]] * 3)
    f2 = find_triangle(scene, [(1, 0, 0), (0, 1, 0), (0, 0, 1)])
    np.testing.assert_allclose(scene.normals[f2], [unit([1, 1, 1])] * 3)
    fd = find_triangle(scene, [(5, 5, 5)] * 3)
    np.testing.assert_array_equal(scene.normals[fd], [[0, 0, 1]] * 3)
    shiny, name = material_of(scene, f1)
    assert name == "shiny" and shiny.diffuse.tolist() == [0.25, 0.5, 0.75]
    assert shiny.specular.tolist() == [1, 1, 1] and shiny.shininess == 100
    for f in (f0, f2, fd):  # no usemtl, unknown material: the default material
        m, n = material_of(scene, f)
        assert n == "default"
        assert m.diffuse.tolist() == [0.8, 0.8, 0.8] and m.specular.tolist() == [0, 0, 0]


# --------------------------------------------------------------------------------- STL / PLY


def test_stl_box_face_normals(tmp_path):
    box = trimesh.creation.box(extents=(2.0, 4.0, 6.0))
    path = tmp_path / "box.stl"
    box.export(path)
    scene = load_scene(path)
    check_invariants(scene)
    assert scene.triangle_count == 12
    np.testing.assert_allclose(np.abs(scene.triangles.reshape(-1, 3)).max(axis=0), [1, 2, 3],
                               rtol=1e-6)
    centroid = scene.triangles.mean(axis=1)
    for f in range(12):
        n = scene.normals[f]
        assert np.all(n == n[0])  # flat: the same normal on all corners
        axis = int(np.argmax(np.abs(n[0])))
        expect = np.zeros(3)
        expect[axis] = np.sign(centroid[f, axis])  # outward, along the face's axis
        np.testing.assert_allclose(n[0], expect, atol=1e-7)
    assert scene.material_names == ["default"]


def tetra(normals=None):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float64)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return trimesh.Trimesh(v, f, vertex_normals=normals, process=False)


VN = unit([[-1, -1, -1], [1, -0.2, -0.2], [-0.2, 1, -0.2], [-0.2, -0.2, 1]])


def test_ply_with_and_without_vertex_normals(tmp_path):
    tetra(VN).export(tmp_path / "smooth.ply")
    tetra().export(tmp_path / "flat.ply")
    smooth, flat = load_scene(tmp_path / "smooth.ply"), load_scene(tmp_path / "flat.ply")
    for s in (smooth, flat):
        check_invariants(s)
        assert s.triangle_count == 4
    v = tetra().vertices
    face = find_triangle(smooth, v[[1, 2, 3]])
    for k in (1, 2, 3):
        np.testing.assert_allclose(corner_normal(smooth, face, v[k]), VN[k], atol=1e-6)
    face = find_triangle(flat, v[[1, 2, 3]])
    np.testing.assert_allclose(flat.normals[face], [unit([1, 1, 1])] * 3, atol=1e-12)


def test_ply_face_colours_become_materials(tmp_path):
    mesh = tetra()
    mesh.visual.face_colors = [[255, 0, 0, 255], [0, 255, 0, 255], [255, 0, 0, 255],
                               [0, 0, 51, 255]]
    mesh.export(tmp_path / "c.ply")
    scene = load_scene(tmp_path / "c.ply")
    assert len(scene.materials) == 3
    v = mesh.vertices
    for face, rgb in (([0, 2, 1], [1, 0, 0]), ([0, 1, 3], [0, 1, 0]), ([0, 3, 2], [1, 0, 0]),
                      ([1, 2, 3], [0, 0, 0.2])):
        m, _ = material_of(scene, find_triangle(scene, v[face]))
        np.testing.assert_allclose(m.diffuse, rgb)


# --------------------------------------------------------------------------------- glTF


def rotation_z(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def affine(a, t=(0, 0, 0)):
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = a, t
    return m


def expected_instance(mesh, matrix):
    """World corners, unit corner normals and unit face normals by the textbook rule:
    A v + t, and inv(A)^T n for vertex and (model-space) face normals alike."""
    a, t = matrix[:3, :3], matrix[:3, 3]
    corners = mesh.vertices[mesh.faces]
    inv = np.linalg.inv(a)
    tris = corners @ a.T + t
    nrm = unit(mesh.vertex_normals[mesh.faces] @ inv)  # (inv(A)^T n) row-wise
    front = unit(geometric_normals(corners) @ inv)
    return tris, nrm, front


def test_glb_scene_transforms_normals_and_pbr(tmp_path):
    gold = PBRMaterial(name="gold", baseColorFactor=[0.8, 0.4, 0.2, 1.0], metallicFactor=0.25,
                       roughnessFactor=0.5)
    a_mesh = tetra(VN)
    a_mesh.visual = TextureVisuals(material=gold)
    b_mesh = tetra(VN)
    b_mesh.apply_translation([3.0, 0.0, 0.0])
    b_mesh.visual = TextureVisuals(material=gold)  # the same material: one entry
    plain = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], process=False)

    parent = affine(rotation_z(90.0) * 2.0, (1.0, 2.0, 3.0))  # rotate, scale 2, move
    child = affine(np.eye(3), (0.0, 0.0, 1.0))
    mirror = affine(np.diag([2.0, -1.0, 3.0]), (0.0, 5.0, 0.0))  # non-uniform and mirroring
    s = trimesh.Scene()
    s.graph.update(frame_from=s.graph.base_frame, frame_to="parent", matrix=parent)
    s.add_geometry(a_mesh, geom_name="a", node_name="child", parent_node_name="parent",
                   transform=child)
    s.add_geometry(b_mesh, geom_name="b", node_name="mirrored", transform=mirror)
    s.add_geometry(plain, geom_name="plain", node_name="plain", transform=affine(np.eye(3)))
    path = tmp_path / "scene.glb"
    s.export(path)  # NORMAL for a and b (they hold vertex normals), none for plain

    scene = load_scene(path)
    check_invariants(scene)
    assert scene.triangle_count == 9
    assert sorted(scene.material_names) == ["default", "gold"]

    for mesh, matrix in ((a_mesh, parent @ child), (b_mesh, mirror)):
        tris, nrm, front = expected_instance(mesh, matrix)
        for tri, n, fr in zip(tris, nrm, front):
            f = find_triangle(scene, tri, atol=1e-5)
            for corner, normal in zip(tri, n):
                np.testing.assert_allclose(corner_normal(scene, f, corner, atol=1e-5), normal,
                                           atol=1e-6)
            # the front side survives the transform (a mirror reverses the corner order)
            g = geometric_normals(scene.triangles[f:f + 1])[0]
            np.testing.assert_allclose(g, fr, atol=1e-6)
            assert material_of(scene, f)[1] == "gold"
    fp = find_triangle(scene, [(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    np.testing.assert_allclose(scene.normals[fp], [[0, 0, 1]] * 3)  # no NORMAL: flat
    assert material_of(scene, fp)[1] == "default"

    first = expected_instance(a_mesh, parent @ child)[0][0]
    m, _ = material_of(scene, find_triangle(scene, first, atol=1e-5))
    base = np.array([204, 102, 51]) / 255.0  # glTF colours pass through 8 bits in trimesh
    np.testing.assert_allclose(m.diffuse, base * 0.75, rtol=1e-12)
    np.testing.assert_allclose(m.specular, 0.04 * 0.75 + base * 0.25, rtol=1e-12)
    assert m.shininess == pytest.approx(2.0 / 0.5 ** 4 - 2.0)  # 30
    assert m.ambient.tolist() == [0, 0, 0]


def test_pbr_defaults_and_shininess_clamp():
    # glTF defaults: metallic = roughness = 1 -> no diffuse, specular = base colour, n = 1
    tri = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], process=False)
    tri.visual = TextureVisuals(material=PBRMaterial(baseColorFactor=[1.0, 0.0, 0.0, 1.0]))
    m = scene_from_trimesh(tri).materials[0]
    assert m.diffuse.tolist() == [0, 0, 0] and m.specular.tolist() == [1, 0, 0]
    assert m.shininess == 1.0
    ka, kd, ks, n = meshes.pbr_to_phong((0.5, 0.5, 0.5), metallic=0.0, roughness=0.0)
    assert n == 1e4 and kd.tolist() == [0.5] * 3 and ks.tolist() == [0.04] * 3
    assert meshes.pbr_to_phong((1, 1, 1), 0.0, 0.05)[3] == 1e4  # 2/0.05^4 - 2 > 1e4: clamped
    assert meshes.pbr_to_phong((1, 1, 1), 0.0, 0.9)[3] == pytest.approx(2 / 0.9 ** 4 - 2)


# --------------------------------------------------------------------------------- objects


def test_in_memory_scene_multimaterial_and_instancing():
    red = SimpleMaterial(name="red", diffuse=[255, 0, 0, 255], ambient=[0, 0, 0, 255],
                         specular=[51, 51, 51, 255], glossiness=8.0)
    green = PBRMaterial(name="green", baseColorFactor=[0, 1.0, 0, 1], metallicFactor=0.0,
                        roughnessFactor=1.0)
    mesh = tetra()
    mesh.visual = TextureVisuals(material=MultiMaterial([red, green]),
                                 face_materials=[0, 1, 1, 0])
    s = trimesh.Scene()
    s.add_geometry(mesh, geom_name="t", node_name="n1")
    s.add_geometry(mesh, geom_name="t", node_name="n2",
                   transform=affine(np.eye(3), (10, 0, 0)))
    scene = load_scene(s)  # load_scene accepts a Scene object too
    check_invariants(scene)
    assert scene.triangle_count == 8 and sorted(scene.material_names) == ["green", "red"]
    v = mesh.vertices
    for shift in (0.0, 10.0):
        for face, want in zip(mesh.faces, ["red", "green", "green", "red"]):
            f = find_triangle(scene, v[face] + [shift, 0, 0])
            mat, name = material_of(scene, f)
            assert name == want
    r = scene.materials[scene.material_names.index("red")]
    assert r.diffuse.tolist() == [1, 0, 0] and r.specular.tolist() == [0.2] * 3
    assert r.shininess == 8.0  # no MTL values: the 8-bit colours / 255 and the glossiness
    g = scene.materials[scene.material_names.index("green")]
    assert g.diffuse.tolist() == [0, 1, 0] and g.specular.tolist() == [0.04] * 3
    single = load_scene(tetra())
    assert single.triangle_count == 4 and single.material_names == ["default"]


def test_default_material_is_not_shared():
    a = scene_from_trimesh(tetra())
    a.materials[0].diffuse[:] = 0.0
    assert DEFAULT_MATERIAL.diffuse.tolist() == [0.8] * 3
    assert scene_from_trimesh(tetra()).materials[0].diffuse.tolist() == [0.8] * 3
    assert isinstance(a.materials[0], pp.Material)


# --------------------------------------------------------------------------------- errors


def test_missing_file(tmp_path):
    path = tmp_path / "nothere.obj"
    with pytest.raises(FileNotFoundError, match="nothere.obj"):
        load_scene(path)


@pytest.mark.parametrize("name, data, what", [
    ("x.foo", b"whatever", "not supported"),
    ("x.glb", b"garbage!", "cannot read"),
    ("x.stl", b"\x00\x01 not a mesh", "no triangles"),
    ("x.obj", b"", "no triangles"),
    ("x.obj", b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "NaN"),
])
def test_bad_files(tmp_path, name, data, what):
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(ValueError, match=what) as info:
        load_scene(path)
    assert str(path) in str(info.value)


def test_bad_material_and_empty_objects(tmp_path):
    write(tmp_path, "neg.mtl", "newmtl bad\nKd -0.5 0 0\n")
    path = write(tmp_path, "neg.obj", "mtllib neg.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\n"
                                      "usemtl bad\nf 1 2 3\n")
    with pytest.raises(ValueError, match="material 'bad'") as info:
        load_scene(path)
    assert str(path) in str(info.value)
    with pytest.raises(ValueError, match="no triangles"):
        scene_from_trimesh(trimesh.Scene())
    with pytest.raises(TypeError):
        scene_from_trimesh("not a mesh")
    with pytest.raises(TypeError):
        load_scene(42)


# --------------------------------------------------------------------------------- smoothing


def test_icosphere_shades_smooth_without_scipy(capfd):
    """A mesh without vertex normals (trimesh.creation, made in code) gets crease-angle
    normals: the icosphere's corners carry the true sphere normal to within its tessellation
    (faceted, the face normals were up to 7.5 degrees off), and nothing prints (trimesh's
    vertex_normals would import scipy)."""
    sphere = trimesh.creation.icosphere(4)
    assert "vertex_normals" not in sphere._cache
    scene = load_scene(sphere)
    check_invariants(scene)
    true = unit(scene.triangles)
    angle = np.degrees(np.arccos(np.clip(np.sum(scene.normals * true, -1), -1, 1)))
    assert angle.max() < 0.5
    flat = load_scene(sphere, smooth_angle=None)
    flat_angle = np.degrees(np.arccos(np.clip(np.sum(flat.normals * true, -1), -1, 1)))
    assert flat_angle.max() > 1.0     # the flat normals are far from the sphere's
    assert "vertex_normals" not in sphere._cache
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_cube_keeps_hard_edges_and_angle_is_configurable(tmp_path):
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    box.export(tmp_path / "box.stl")        # STL: one vertex per corner per face, no normals
    for scene in (load_scene(box), load_scene(tmp_path / "box.stl"),
                  load_scene(tmp_path / "box.stl", smooth_angle=89.0)):
        check_invariants(scene)
        g = geometric_normals(scene.triangles)
        np.testing.assert_allclose(scene.normals, np.repeat(g[:, None], 3, 1), atol=1e-12)
    # past 90 degrees the cube's edges smooth: each corner is the mean of its three sides
    round_box = load_scene(tmp_path / "box.stl", smooth_angle=91.0)
    np.testing.assert_allclose(round_box.normals, unit(round_box.triangles), atol=1e-12)
    for bad, exc in ((-1, ValueError), (181, ValueError), ("30", TypeError)):
        with pytest.raises(exc, match="smooth_angle"):
            load_scene(box, smooth_angle=bad)


def test_obj_without_vn_shades_smooth(tmp_path):
    """An OBJ without `vn` (as the README's example writes): a finely divided cylinder wall
    gets smooth normals, its caps (90 degrees away) stay flat."""
    cyl = trimesh.creation.cylinder(radius=1.0, height=2.0, sections=64)
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in cyl.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in cyl.faces]
    scene = load_scene(write(tmp_path, "cyl.obj", "\n".join(lines) + "\n"))
    check_invariants(scene)
    p, n = scene.triangles.reshape(-1, 3), scene.normals.reshape(-1, 3)
    g = np.repeat(geometric_normals(scene.triangles), 3, 0)
    wall = np.abs(g[:, 2]) < 0.5
    radial = unit(p[wall] * [1, 1, 0])
    np.testing.assert_allclose(n[wall], radial, atol=1e-12)
    np.testing.assert_allclose(n[~wall], g[~wall], atol=1e-12)


def test_scene_without_materials_warns_naming_default():
    s = trimesh.Scene()
    s.add_geometry(trimesh.creation.box(), geom_name="a")
    s.add_geometry(trimesh.creation.icosphere(1).apply_translation([3, 0, 0]), geom_name="b")
    with pytest.warns(RuntimeWarning, match=r"no materials in the scene.*2 geometries.*"
                                            r"'default'"):
        scene = scene_from_trimesh(s)
    assert scene.material_names == ["default"]
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_scene(trimesh.creation.box())      # one mesh: nothing to tell apart, no warning
        s2 = trimesh.Scene()
        gold = PBRMaterial(name="gold", baseColorFactor=[0.8, 0.4, 0.2, 1.0])
        s2.add_geometry(trimesh.creation.box(), geom_name="a")
        b = trimesh.creation.box().apply_translation([3, 0, 0])
        b.visual = TextureVisuals(material=gold)
        s2.add_geometry(b, geom_name="b")
        assert sorted(scene_from_trimesh(s2).material_names) == ["default", "gold"]


def test_crease_normals_batches_agree_and_ignore_degenerate_faces(monkeypatch):
    from pyphongcl.meshes import smoothing

    sphere = trimesh.creation.icosphere(2)
    corners = np.asarray(sphere.vertices)[sphere.faces]
    corners = np.concatenate([corners, [[corners[0, 0]] * 3]])   # a zero-area face at a corner
    whole = smoothing.crease_normals(corners)
    monkeypatch.setattr(smoothing, "_PAIR_BATCH", 5)
    np.testing.assert_array_equal(smoothing.crease_normals(corners), whole)
    np.testing.assert_array_equal(whole[-1], 0.0)   # the caller puts the face normal there
    np.testing.assert_allclose(np.linalg.norm(whole[:-1], axis=-1), 1.0, atol=1e-12)
