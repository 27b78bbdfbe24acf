"""EXR G-buffers in and out: read_gbuffer on plain, Blender-like multilayer and multi-part files
(channels found by name, mixed half/float), write_gbuffer round trips, write_image's PNG
encodings and EXR AOVs, and the errors for bad files. Test files are made here with
OpenImageIO in tmp_path."""

from __future__ import annotations

import numpy as np
import OpenImageIO as oiio
import pytest

import pyphongcl as pp
from pyphongcl.io import read_gbuffer, read_image, write_gbuffer, write_image

H, W = 6, 9


def _exr(path, channels, attrs=None, seed=0):
    """Write a single-part EXR. channels: {name: (H, W) array or (array, "half"|"float")},
    written in a shuffled order with their own pixel types."""
    items = list(channels.items())
    np.random.default_rng(seed).shuffle(items)
    names, planes, fmts = [], [], []
    for name, value in items:
        arr, fmt = value if isinstance(value, tuple) else (value, "float")
        names.append(name)
        planes.append(np.asarray(arr, np.float32))
        fmts.append(fmt)
    spec = oiio.ImageSpec(W, H, len(names), "float")
    spec.channelnames = tuple(names)
    spec.channelformats = tuple(oiio.TypeDesc(f) for f in fmts)
    for name, (typ, val) in (attrs or {}).items():
        spec.attribute(name, oiio.TypeDesc(typ), val)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec), out.geterror()
    assert out.write_image(np.ascontiguousarray(np.stack(planes, -1))), out.geterror()
    out.close()
    return path


def _multipart(path, parts):
    """parts: list of (part name, {channel: (H, W) array}); all float32."""
    specs, data = [], []
    for pname, chans in parts:
        spec = oiio.ImageSpec(W, H, len(chans), "float")
        spec.channelnames = tuple(chans)
        spec.attribute("name", pname)
        specs.append(spec)
        data.append(np.ascontiguousarray(np.stack([np.asarray(a, np.float32)
                                                   for a in chans.values()], -1)))
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), tuple(specs)), out.geterror()
    for i, (spec, px) in enumerate(zip(specs, data)):
        if i:
            assert out.open(str(path), spec, "AppendSubimage"), out.geterror()
        assert out.write_image(px), out.geterror()
    out.close()
    return path


def _scene(seed=1):
    """Float32 truth: positions, unit-ish normals, colours, a background mask."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-3, 3, (H, W, 3)).astype(np.float32)
    nrm = rng.normal(size=(H, W, 3)).astype(np.float32)
    kd = rng.uniform(0, 1, (H, W, 3)).astype(np.float32)
    bg = np.zeros((H, W), bool)
    bg[0, :3] = True
    bg[-1, -2:] = True
    pos[bg] = 0
    nrm[bg] = 0
    depth = np.where(bg, 1e10, rng.uniform(1, 9, (H, W))).astype(np.float32)
    return pos, nrm, kd, depth, bg


def _halfround(a):
    return np.asarray(a, np.float32).astype(np.float16).astype(np.float32)


def _vec(prefix, arr, comps="XYZ", fmt="float"):
    return {f"{prefix}.{c}": (arr[..., i], fmt) for i, c in enumerate(comps)}


def _blender(path, pos, nrm, kd, depth, *, layer="ViewLayer", diffuse="DiffCol",
             index="IndexMA", index_comp="X", ids=None, extra=None):
    pre = f"{layer}." if layer else ""
    ch = {}
    ch.update(_vec(pre + "Position", pos))
    ch.update(_vec(pre + "Normal", nrm))
    if diffuse:
        ch.update(_vec(pre + diffuse, kd, "RGB", "half"))
    ch[f"{pre}Depth.Z"] = depth
    if index:
        ch[f"{pre}{index}.{index_comp}"] = ids if ids is not None else np.zeros((H, W))
    for c in "RGBA":  # the beauty pass and a few passes read_gbuffer ignores
        ch[f"{pre}Combined.{c}"] = (np.full((H, W), 0.5), "half")
    ch[f"{pre}Mist.Z"] = np.full((H, W), 0.25)
    for c in "XYZW":
        ch[f"{pre}Vector.{c}"] = np.zeros((H, W))
    ch.update(extra or {})
    return _exr(path, ch)


# --- plain names ---------------------------------------------------------------------------------
def test_plain_names_scrambled_mixed_half_float(tmp_path):
    pos, nrm, kd, depth, bg = _scene()
    rng = np.random.default_rng(5)
    ks = rng.uniform(0, 1, (H, W, 3)).astype(np.float32)
    n = rng.uniform(1, 200, (H, W)).astype(np.float32)
    ch = {}
    ch.update(_vec("P", pos, "xyz", "float"))         # lower-case components
    ch.update(_vec("N", nrm, "XYZ", "half"))
    ch.update(_vec("albedo", kd, "RGB", "half"))
    ch.update(_vec("specular", ks, "rgb", "float"))
    ch["shininess"] = (n, "float")
    ch["Z"] = (depth, "float")
    # pixels that are background only by depth (non-zero P and N there)
    depth_bg = depth.copy()
    depth_bg[2, 4] = 1e10
    depth_bg[3, 1] = np.inf
    ch["Z"] = depth_bg
    path = _exr(tmp_path / "plain.exr", ch, seed=3)
    # the file really is scrambled and mixed: check what OIIO reports
    inp = oiio.ImageInput.open(str(path))
    spec = inp.spec()
    inp.close()
    assert {str(f) for f in spec.channelformats} == {"half", "float"}
    assert list(spec.channelnames) != list(ch)

    g = read_gbuffer(path, camera_position=(0, 0, 5))
    assert isinstance(g, pp.GBuffer) and g.shape == (H, W)
    want_bg = bg.copy()
    want_bg[2, 4] = want_bg[3, 1] = True
    np.testing.assert_array_equal(g.material_id, np.where(want_bg, -1, 0))
    fg = ~want_bg
    np.testing.assert_array_equal(g.position[fg], pos[fg])
    np.testing.assert_array_equal(g.normal[fg], _halfround(nrm)[fg])
    np.testing.assert_array_equal(g.diffuse[fg], _halfround(kd)[fg])
    np.testing.assert_array_equal(g.specular[fg], ks[fg])
    np.testing.assert_array_equal(g.shininess[fg], n[fg])
    np.testing.assert_array_equal(g.camera_position, [0, 0, 5])
    assert g.view is None and g.ambient is None and g.ambient_light is None
    # '' names the layer without a prefix
    g2 = read_gbuffer(path, "", camera_position=(0, 0, 5))
    np.testing.assert_array_equal(g2.position[fg], pos[fg])


def test_component_and_pass_spellings(tmp_path):
    pos, nrm, kd, depth, bg = _scene(2)
    ch = {}
    ch.update(_vec("Position", pos, "RGB"))
    ch.update(_vec("normal", nrm, "xyz"))
    ch.update(_vec("diffuse", kd, "XYZ"))
    ch.update(_vec("V", nrm * 2 + 1, "XYZ"))
    ch["depth.V"] = depth
    ch["roughness"] = np.full((H, W), 0.5)
    g = read_gbuffer(_exr(tmp_path / "s.exr", ch))
    fg = ~bg
    np.testing.assert_array_equal(g.position[fg], pos[fg])
    np.testing.assert_array_equal(g.normal[fg], nrm[fg])
    np.testing.assert_array_equal(g.diffuse[fg], kd[fg])
    np.testing.assert_array_equal(g.view[fg], (nrm * 2 + 1)[fg])
    assert g.camera_position is None  # the view pass stands in for the camera
    # roughness 0.5 -> alpha 0.25 -> n = 2 / 0.0625 - 2 = 30
    np.testing.assert_allclose(g.shininess[fg], 30.0)
    np.testing.assert_array_equal(g.material_id, np.where(bg, -1, 0))


# --- Blender-like multilayer files ---------------------------------------------------------------
@pytest.mark.parametrize("diffuse,index,comp", [("DiffCol", "IndexMA", "X"),
                                                ("Diffuse Color", "Material Index", "X"),
                                                ("DiffCol", "IndexMA", "V")])
def test_blender_multilayer(tmp_path, diffuse, index, comp):
    pos, nrm, kd, depth, bg = _scene(3)
    ids = np.random.default_rng(0).integers(0, 4, (H, W)).astype(np.float32)
    ids[bg] = 0  # Blender's background index is 0: depth and zero P/N mark it
    path = _blender(tmp_path / "bl.exr", pos, nrm, kd, depth, diffuse=diffuse, index=index,
                    index_comp=comp, ids=ids)
    cam = np.array([1.0, -2.0, 7.5])
    g = read_gbuffer(path, camera_position=cam)                 # material="auto"
    fg = ~bg
    # auto reads the index pass too (issue 21: it used to put every pixel on material 0)
    np.testing.assert_array_equal(g.material_id, np.where(bg, -1, ids.astype(np.int32)))
    assert g.single_material is None
    np.testing.assert_array_equal(g.position[fg], pos[fg])
    np.testing.assert_array_equal(g.normal[fg], nrm[fg])
    np.testing.assert_array_equal(g.diffuse[fg], _halfround(kd)[fg])
    np.testing.assert_array_equal(g.camera_position, cam)

    gi = read_gbuffer(path, "ViewLayer", material="index", camera_position=cam)
    np.testing.assert_array_equal(gi.material_id, np.where(bg, -1, ids.astype(np.int32)))
    assert gi.diffuse is None and gi.shininess is None  # materials come from the Material list
    np.testing.assert_array_equal(gi.position[fg], pos[fg])


def test_auto_uses_the_index_pass_and_matches_index_mode(tmp_path):
    """A Blender file with IndexMA and 3 materials: material="auto" shades exactly as
    "index" does where the diffuse pass holds each material's kd (before: every pixel on
    material 0, off by up to 0.76)."""
    pos, nrm, _, depth, bg = _scene(8)
    nrm[~bg] /= np.linalg.norm(nrm[~bg], axis=-1, keepdims=True)
    ids = np.random.default_rng(1).integers(0, 3, (H, W)).astype(np.float32)
    ids[bg] = 0
    mats = [pp.Material(diffuse=(0.5, 0.5, 0.5), specular=(0.2, 0.2, 0.2), shininess=8),
            pp.Material(diffuse=(0.25, 0.5, 0.75), specular=(1, 1, 1), shininess=64),
            pp.Material(diffuse=(0.75, 0.25, 0.5), specular=(0, 0, 0), shininess=2)]
    kd = np.array([m.diffuse for m in mats])[ids.astype(int)]
    path = _blender(tmp_path / "three.exr", pos, nrm, kd, depth, ids=ids)
    lights = [pp.PointLights([[0, 0, 10], [3, -2, 4]], [[1, 1, 1], [0.5, 0.4, 0.3]])]
    auto = read_gbuffer(path, camera_position=(0, 0, 10))
    index = read_gbuffer(path, material="index", camera_position=(0, 0, 10))
    want = pp.reference.shade(index, mats, lights)
    got = pp.reference.shade(auto, mats, lights)
    # kd comes from the half-float pass in auto mode: equal to half precision
    np.testing.assert_allclose(got, want, atol=2e-3)
    assert np.abs(want[~bg]).max() > 0.1


def test_auto_without_an_index_pass_refuses_several_materials(tmp_path):
    pos, nrm, kd, depth, bg = _scene(9)
    path = _blender(tmp_path / "noindex.exr", pos, nrm, kd, depth, index=None)
    g = read_gbuffer(path, camera_position=(0, 0, 10))
    assert "no material index pass" in g.single_material
    np.testing.assert_array_equal(g.material_id, np.where(bg, -1, 0))
    g.check_materials(None)
    g.check_materials(pp.Material())
    g.check_materials([pp.Material()])
    with pytest.raises(ValueError, match=r"^material: .*noindex\.exr.*no material index "
                                         r"pass.*3 materials"):
        g.check_materials([pp.Material()] * 3)
    # the commands' path checks it before shading
    from pyphongcl import frame
    opts = frame.shading({})
    with pytest.raises(ValueError, match="^material: "):
        frame.shade_with_options(None, g, [pp.Material()] * 2, [], opts)


def test_channels_map_any_naming(tmp_path):
    """A Mitsuba-like aov file: user-chosen names pp, nn, alb, dd, mi; R, G, B beauty."""
    pos, nrm, kd, depth, bg = _scene(10)
    ids = np.random.default_rng(2).integers(0, 3, (H, W)).astype(np.float32)
    ch = {"R": np.zeros((H, W)), "G": np.zeros((H, W)), "B": np.zeros((H, W))}
    ch.update(_vec("pp", pos))
    ch.update(_vec("nn", nrm))
    ch.update(_vec("alb", kd, "RGB"))
    ch["dd.Y"] = depth
    ch["mi"] = ids
    ch.update(_vec("eye", np.ones_like(pos)))
    path = _exr(tmp_path / "mitsuba.exr", ch)
    with pytest.raises(ValueError, match="no layer has both"):
        read_gbuffer(path, camera_position=(0, 0, 5))
    g = read_gbuffer(path, camera_position=(0, 0, 5),
                     channels={"position": "pp", "normal": "NN", "diffuse": "alb",
                               "depth": "dd", "material_index": "mi"})
    fg = ~bg
    np.testing.assert_array_equal(g.position[fg], pos[fg])
    np.testing.assert_array_equal(g.normal[fg], nrm[fg])
    np.testing.assert_array_equal(g.diffuse[fg], kd[fg])
    np.testing.assert_array_equal(g.material_id, np.where(bg, -1, ids.astype(np.int32)))
    # full names, in order; a view pass by name
    g = read_gbuffer(path, channels={"position": ("pp.X", "pp.Y", "pp.Z"),
                                     "normal": ["nn.X", "nn.Y", "nn.Z"], "view": "eye"})
    assert g.camera_position is None and g.single_material is not None
    np.testing.assert_array_equal(g.view[fg], 1.0)
    # a mapped channel the file lacks is named
    with pytest.raises(ValueError, match=r"channels\['diffuse'\]: no channel 'albedo'"):
        read_gbuffer(path, camera_position=(0, 0, 5),
                     channels={"position": "pp", "normal": "nn", "diffuse": "albedo"})
    with pytest.raises(ValueError, match=r"channels\['normal'\]: no channel 'nn.W'"):
        read_gbuffer(path, camera_position=(0, 0, 5),
                     channels={"position": "pp", "normal": ("nn.X", "nn.Y", "nn.W")})
    with pytest.raises(ValueError, match="channels: unknown field 'albedo'"):
        read_gbuffer(path, channels={"albedo": "alb"})
    with pytest.raises(TypeError, match=r"channels\['position'\]: expected"):
        read_gbuffer(path, channels={"position": ("pp.X", "pp.Y")})
    with pytest.raises(TypeError, match="channels: expected a dict"):
        read_gbuffer(path, channels=["pp"])


def test_blender_background_by_depth_or_zero_passes(tmp_path):
    pos, nrm, kd, depth, bg = _scene(4)
    depth2 = depth.copy()
    depth2[1, 1] = 1e10      # far, with P and N left non-zero: background by depth alone
    pos2, nrm2 = pos.copy(), nrm.copy()
    pos2[4, 4] = nrm2[4, 4] = 0     # zero P and N with a finite depth: background too
    g = read_gbuffer(_blender(tmp_path / "b.exr", pos2, nrm2, kd, depth2),
                     camera_position=(0, 0, 0))
    want = bg.copy()
    want[1, 1] = want[4, 4] = True
    np.testing.assert_array_equal(g.valid_mask(), ~want)


def test_reference_shades_a_blender_file(tmp_path):
    pos, nrm, kd, depth, bg = _scene(6)
    nrm[~bg] /= np.linalg.norm(nrm[~bg], axis=-1, keepdims=True)
    path = _blender(tmp_path / "shade.exr", pos, nrm, kd, depth)
    g = read_gbuffer(path, camera_position=(0, 0, 10))
    lights = [pp.PointLights([[0, 0, 10]], [[1, 1, 1]])]
    img = pp.reference.shade(g, [pp.Material(diffuse=(0, 0, 0), specular=(0, 0, 0))], lights,
                             background=(0.1, 0.2, 0.3))
    np.testing.assert_array_equal(img[bg], np.tile([0.1, 0.2, 0.3], (bg.sum(), 1)))
    # Lambert only (ks = 0, no ambient, no attenuation): kd from the pass times max(N.L, 0)
    fg = ~bg
    L = np.array([0, 0, 10]) - pos[fg].astype(np.float64)
    L /= np.linalg.norm(L, axis=-1, keepdims=True)
    ndl = np.maximum(np.sum(nrm[fg] * L, -1), 0)
    assert img[fg].max() > 0
    np.testing.assert_allclose(img[fg], _halfround(kd)[fg] * ndl[:, None], rtol=1e-5,
                               atol=1e-6)


def test_layers_select_and_ambiguous(tmp_path):
    pos, nrm, kd, depth, bg = _scene(7)
    ch = {}
    ch.update(_vec("ViewLayer.Position", pos))
    ch.update(_vec("ViewLayer.Normal", nrm))
    ch.update(_vec("Other.Position", pos + 1))
    ch.update(_vec("Other.Normal", -nrm))
    ch["Other.Depth.Z"] = depth
    path = _exr(tmp_path / "two.exr", ch)
    with pytest.raises(ValueError) as err:
        read_gbuffer(path, camera_position=(0, 0, 0))
    msg = str(err.value)
    assert "two.exr" in msg and "'ViewLayer'" in msg and "'Other'" in msg and "layer=" in msg
    g = read_gbuffer(path, "Other", camera_position=(0, 0, 0))
    fg = ~bg
    np.testing.assert_array_equal(g.position[fg], (pos + 1)[fg])
    np.testing.assert_array_equal(g.normal[fg], -nrm[fg])
    np.testing.assert_array_equal(g.material_id, np.where(bg, -1, 0))
    g2 = read_gbuffer(path, "ViewLayer", camera_position=(0, 0, 0))
    np.testing.assert_array_equal(g2.position[fg], pos[fg])
    g3 = read_gbuffer(path, "viewlayer", camera_position=(0, 0, 0))   # names fold case
    np.testing.assert_array_equal(g3.position[fg], pos[fg])
    with pytest.raises(ValueError, match="no layer 'Nope'.*ViewLayer"):
        read_gbuffer(path, "Nope", camera_position=(0, 0, 0))


def test_multipart_one_part_per_pass(tmp_path):
    pos, nrm, kd, depth, bg = _scene(8)
    path = _multipart(tmp_path / "mp.exr", [
        ("ViewLayer.Combined", {c: np.ones((H, W)) for c in "RGBA"}),
        ("ViewLayer.Normal", {c: nrm[..., i] for i, c in enumerate("XYZ")}),
        ("ViewLayer.Depth", {"Z": depth}),
        ("ViewLayer.Position", {c: pos[..., i] for i, c in enumerate("XYZ")}),
        ("ViewLayer.DiffCol", {c: kd[..., i] for i, c in enumerate("RGB")}),
    ])
    g = read_gbuffer(path, camera_position=(0, 0, 1))
    fg = ~bg
    np.testing.assert_array_equal(g.position[fg], pos[fg])
    np.testing.assert_array_equal(g.normal[fg], nrm[fg])
    np.testing.assert_array_equal(g.diffuse[fg], kd[fg])
    np.testing.assert_array_equal(g.material_id, np.where(bg, -1, 0))


def test_multipart_one_part_per_layer(tmp_path):
    pos, nrm, kd, depth, bg = _scene(9)
    path = _multipart(tmp_path / "ml.exr", [
        ("Left", {"Position.X": pos[..., 0], "Position.Y": pos[..., 1],
                  "Position.Z": pos[..., 2], "Normal.X": nrm[..., 0], "Normal.Y": nrm[..., 1],
                  "Normal.Z": nrm[..., 2]}),
        # channels already carrying the part name are not prefixed twice
        ("Right", {"Right.Position.X": -pos[..., 0], "Right.Position.Y": pos[..., 1],
                   "Right.Position.Z": pos[..., 2], "Right.Normal.X": nrm[..., 0],
                   "Right.Normal.Y": nrm[..., 1], "Right.Normal.Z": nrm[..., 2]}),
    ])
    with pytest.raises(ValueError, match="'Left'.*'Right'|'Right'.*'Left'"):
        read_gbuffer(path, camera_position=(0, 0, 1))
    fg = ~bg
    g = read_gbuffer(path, "Right", camera_position=(0, 0, 1))
    np.testing.assert_array_equal(g.position[fg][:, 0], -pos[fg][:, 0])
    g = read_gbuffer(path, "Left", camera_position=(0, 0, 1))
    np.testing.assert_array_equal(g.position[fg], pos[fg])


# --- camera --------------------------------------------------------------------------------------
def _rot(ax, ay, az):
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _world_to_camera(cam, rot):
    """Column-vector 4x4 world->camera for a camera at `cam` with orientation `rot`."""
    m = np.eye(4)
    m[:3, :3] = rot.T
    m[:3, 3] = -rot.T @ cam
    return m


def _plain(pos, nrm, depth=None):
    ch = {}
    ch.update(_vec("P", pos))
    ch.update(_vec("N", nrm))
    if depth is not None:
        ch["Z"] = depth
    return ch


def test_camera_required(tmp_path):
    pos, nrm, kd, depth, bg = _scene(10)
    path = _exr(tmp_path / "nocam.exr", _plain(pos, nrm))
    with pytest.raises(ValueError, match=r"nocam\.exr.*camera_position="):
        read_gbuffer(path)


@pytest.mark.parametrize("convention", ["imath_rows", "columns"])
def test_camera_from_world_to_camera(tmp_path, convention):
    pos, nrm, kd, depth, bg = _scene(11)
    cam = np.array([2.5, -1.25, 6.0])
    m = _world_to_camera(cam, _rot(0.3, -0.7, 1.1))
    stored = m.T if convention == "imath_rows" else m  # Imath: p * M, translation in row 3
    attrs = {"worldToCamera": ("matrix", tuple(float(v) for v in stored.reshape(-1)))}
    path = _exr(tmp_path / "w2c.exr", _plain(pos, nrm), attrs)
    g = read_gbuffer(path)
    np.testing.assert_allclose(g.camera_position, cam, rtol=1e-5, atol=1e-5)
    # an explicit camera_position wins
    np.testing.assert_array_equal(read_gbuffer(path, camera_position=(1, 2, 3)).camera_position,
                                  [1, 2, 3])


def test_camera_from_world_to_ndc(tmp_path):
    pos, nrm, kd, depth, bg = _scene(12)
    cam = np.array([-3.0, 0.5, 4.0])
    view = _world_to_camera(cam, _rot(-0.2, 0.4, 0.1))
    n, f, t = 0.1, 100.0, 0.05
    proj = np.array([[n / t, 0, 0, 0], [0, n / t, 0, 0],
                     [0, 0, -(f + n) / (f - n), -2 * f * n / (f - n)], [0, 0, -1, 0]])
    ndc = np.array([[0.5, 0, 0, 0.5], [0, 0.5, 0, 0.5], [0, 0, 1, 0], [0, 0, 0, 1]]) @ proj
    m = (ndc @ view).T  # Imath row vectors
    path = _exr(tmp_path / "w2ndc.exr", _plain(pos, nrm),
                {"worldToNDC": ("matrix", tuple(float(v) for v in m.reshape(-1)))})
    np.testing.assert_allclose(read_gbuffer(path).camera_position, cam, rtol=1e-4, atol=1e-4)


def test_view_pass_or_camera_argument(tmp_path):
    pos, nrm, kd, depth, bg = _scene(13)
    v = np.random.default_rng(1).normal(size=(H, W, 3)).astype(np.float32)
    ch = _plain(pos, nrm)
    ch.update(_vec("View", v))
    path = _exr(tmp_path / "view.exr", ch)
    g = read_gbuffer(path)
    np.testing.assert_array_equal(g.view[~bg], v[~bg])
    g = read_gbuffer(path, camera_position=(0, 1, 2))
    assert g.view is None
    np.testing.assert_array_equal(g.camera_position, [0, 1, 2])


# --- write_gbuffer round trips -------------------------------------------------------------------
def _assert_same_gbuffer(a, b):
    assert a.shape == b.shape
    np.testing.assert_array_equal(a.valid_mask(), b.valid_mask())
    m = a.valid_mask()
    for name in ("position", "normal", "view", "ambient", "diffuse", "specular", "shininess",
                 "ambient_light"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(np.asarray(x, np.float32)[m],
                                          np.asarray(y, np.float32)[m], err_msg=name)
    np.testing.assert_array_equal(a.material_id, b.material_id)
    if a.camera_position is None:
        assert b.camera_position is None
    else:
        np.testing.assert_array_equal(np.float32(a.camera_position), b.camera_position)


def test_write_gbuffer_round_trip_full(tmp_path):
    rng = np.random.default_rng(20)
    pos, nrm, kd, depth, bg = _scene(20)
    ids = rng.integers(0, 5, (H, W)).astype(np.int32)
    ids[bg] = -1
    g = pp.GBuffer(position=pos.astype(np.float64), normal=nrm, camera_position=(0.1, 0.2, 9.3),
                   material_id=ids, ambient=rng.uniform(0, 0.2, (H, W, 3)), diffuse=kd,
                   specular=rng.uniform(0, 1, (H, W, 3)), shininess=rng.uniform(0, 90, (H, W)),
                   ambient_light=rng.uniform(0, 0.4, (H, W, 3)))
    path = write_gbuffer(tmp_path / "g.exr", g)
    back = read_gbuffer(path)
    _assert_same_gbuffer(g, back)
    # material="index" keeps the ids but leaves the per-pixel material passes out
    gi = read_gbuffer(path, material="index")
    np.testing.assert_array_equal(gi.material_id, ids)
    assert gi.diffuse is None and gi.specular is None and gi.shininess is None
    assert not list(tmp_path.glob(".*tmp*")), "temporary file left behind"


def test_write_gbuffer_round_trip_view_no_ids(tmp_path):
    pos, nrm, kd, depth, bg = _scene(21)
    pos[bg] = 1  # no background here: nothing to detect
    v = nrm + 2
    g = pp.GBuffer(position=pos, normal=nrm + 0.5, view=v)
    back = read_gbuffer(write_gbuffer(tmp_path / "v.exr", g))
    assert back.material_id is not None and (back.material_id == 0).all()
    np.testing.assert_array_equal(back.view, v)
    np.testing.assert_array_equal(back.position, pos)
    assert back.camera_position is None


def test_write_gbuffer_rejects_non_exr(tmp_path):
    pos, nrm, *_ = _scene()
    with pytest.raises(ValueError, match="EXR"):
        write_gbuffer(tmp_path / "g.png", pp.GBuffer(pos, nrm, camera_position=(0, 0, 1)))


# --- write_image: PNG encodings, EXR AOVs --------------------------------------------------------
def test_png_srgb_and_linear(tmp_path):
    img = np.zeros((2, 3, 3))
    img[0, 0] = 0.2
    img[0, 1] = 0.5
    img[0, 2] = 1.5   # clamped
    img[1, 0] = 0.001  # linear toe of the sRGB curve
    s = read_image(write_image(tmp_path / "s.png", img)) * 255
    lin = read_image(write_image(tmp_path / "l.png", img, encoding="linear")) * 255
    np.testing.assert_allclose(s[0, :3, 0], [124, 188, 255], atol=1e-3)
    np.testing.assert_allclose(s[1, 0, 0], round(12.92 * 0.001 * 255), atol=1e-3)
    np.testing.assert_allclose(lin[0, :3, 0], [51, 128, 255], atol=1e-3)
    np.testing.assert_allclose(lin[1, 0, 0], 0, atol=1e-3)
    with pytest.raises(ValueError, match="encoding"):
        write_image(tmp_path / "x.png", img, encoding="gamma")


def _png_chunks(path):
    import struct
    data, i, out = path.read_bytes(), 8, {}
    while i < len(data):
        (n,) = struct.unpack(">I", data[i:i + 4])
        out[data[i + 4:i + 8].decode()] = data[i + 8:i + 8 + n]
        i += 12 + n
    return out


def test_png_colour_tags(tmp_path):
    """An sRGB PNG says so (sRGB chunk, gAMA 1/2.2); a linear one says gAMA 1.0, no sRGB."""
    img = np.full((2, 3, 3), 0.5)
    s = _png_chunks(write_image(tmp_path / "s.png", img))
    assert s["sRGB"] == bytes([3]) and int.from_bytes(s["gAMA"], "big") == 45455
    lin = _png_chunks(write_image(tmp_path / "l.png", img, encoding="linear"))
    assert "sRGB" not in lin and int.from_bytes(lin["gAMA"], "big") == 100000
    rgba = _png_chunks(write_image(tmp_path / "a.png", img, alpha=np.ones((2, 3))))
    assert "sRGB" in rgba


def test_exr_aovs(tmp_path):
    rng = np.random.default_rng(30)
    img = rng.uniform(0, 4, (H, W, 3))
    aovs = {"depth": rng.uniform(1, 1e4, (H, W)), "albedo": rng.uniform(0, 1, (H, W, 3)),
            "uv": rng.uniform(0, 1, (H, W, 2)), "beauty2": rng.uniform(0, 1, (H, W, 4)),
            "ViewLayer.IndexMA": rng.integers(0, 9, (H, W, 1))}
    path = write_image(tmp_path / "a.exr", img, half=True, aovs=aovs)
    inp = oiio.ImageInput.open(str(path))
    spec = inp.spec()
    px = inp.read_image(0, 0, 0, spec.nchannels, "float")
    inp.close()
    names = list(spec.channelnames)
    want = {"R", "G", "B", "depth.V", "albedo.R", "albedo.G", "albedo.B", "uv.X", "uv.Y",
            "beauty2.R", "beauty2.G", "beauty2.B", "beauty2.A", "ViewLayer.IndexMA.V"}
    assert set(names) == want
    fmt = dict(zip(names, (str(f) for f in spec.channelformats)))
    assert fmt["R"] == fmt["G"] == fmt["B"] == "half"
    assert all(fmt[n] == "float" for n in want - {"R", "G", "B"})

    def chan(n):
        return px[..., names.index(n)]
    for i, c in enumerate("RGB"):
        np.testing.assert_array_equal(chan(c), _halfround(img[..., i]))
        np.testing.assert_array_equal(chan(f"albedo.{c}"), np.float32(aovs["albedo"][..., i]))
    np.testing.assert_array_equal(chan("depth.V"), np.float32(aovs["depth"]))
    np.testing.assert_array_equal(chan("uv.Y"), np.float32(aovs["uv"][..., 1]))
    np.testing.assert_array_equal(chan("beauty2.A"), np.float32(aovs["beauty2"][..., 3]))
    np.testing.assert_array_equal(chan("ViewLayer.IndexMA.V"), aovs["ViewLayer.IndexMA"][..., 0])
    # read_image still gives all channels; read_gbuffer would find depth.V as the depth pass
    assert read_image(path).shape == (H, W, len(want))


def test_aov_errors(tmp_path):
    img = np.zeros((H, W, 3))
    with pytest.raises(ValueError, match="EXR"):
        write_image(tmp_path / "x.png", img, aovs={"depth": np.zeros((H, W))})
    with pytest.raises(ValueError, match="depth"):
        write_image(tmp_path / "x.exr", img, aovs={"depth": np.zeros((H, W + 1))})
    with pytest.raises(ValueError, match="C in 1..4"):
        write_image(tmp_path / "x.exr", img, aovs={"many": np.zeros((H, W, 5))})
    with pytest.raises(ValueError, match="names"):
        write_image(tmp_path / "x.exr", img, aovs={"": np.zeros((H, W))})
    assert not list(tmp_path.iterdir())
    # an empty dict is no AOVs, also for PNG
    write_image(tmp_path / "ok.png", img, aovs={})


# --- write_image: alpha, half range, exposure and tone maps ------------------------------------
def _raw(path):
    """The stored values, as OpenImageIO reads them without touching alpha, as float32."""
    cfg = oiio.ImageSpec()
    cfg.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), cfg)
    try:
        fmt = "uint8" if inp.spec().format == oiio.TypeDesc("uint8") else "float"
        return np.asarray(inp.read_image(fmt), np.float32), list(inp.spec().channelnames)
    finally:
        inp.close()


def _srgb8(x):
    x = np.clip(np.asarray(x, np.float64), 0, 1)
    return np.rint(255 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055))


def test_rgba_alpha_is_stored_linearly(tmp_path):
    a = np.array([0.0, 0.2, 0.5, 1.0])
    img = np.zeros((1, 4, 4))
    img[..., :3] = 0.5
    img[..., 3] = a
    raw, names = _raw(write_image(tmp_path / "a.png", img))
    assert names == ["R", "G", "B", "A"]
    np.testing.assert_array_equal(raw[0, :, 3], [0, 51, 128, 255])   # round(a * 255), no curve
    np.testing.assert_array_equal(raw[0, :, :3], 188)                # colour: sRGB, not / alpha
    np.testing.assert_array_equal(np.rint(read_image(tmp_path / "a.png") * 255), raw)
    raw, _ = _raw(write_image(tmp_path / "l.png", img, encoding="linear"))
    np.testing.assert_array_equal(raw[0, :, 3], [0, 51, 128, 255])
    np.testing.assert_array_equal(raw[0, :, :3], 128)
    # half and float EXR: alpha as given, colour as given (no premultiplication of an RGBA image)
    for half in (False, True):
        raw, names = _raw(write_image(tmp_path / f"a{half}.exr", img, half=half))
        assert names == ["R", "G", "B", "A"]
        np.testing.assert_array_equal(raw[0], _halfround(img[0]) if half else np.float32(img[0]))


def test_half_clamps_and_warns(tmp_path):
    vals = np.array([1e5, -1e5, 70000.0, 65504.0, 1.5, np.inf, -np.inf, np.nan, 3e38])
    img = np.repeat(vals[None, :, None], 3, axis=2)
    with pytest.warns(RuntimeWarning, match=r"12 values beyond the half-float range clamped "
                                             r"to \+-65504"):
        got = read_image(write_image(tmp_path / "h.exr", img, half=True))[0, :, 0]
    want = [65504, -65504, 65504, 65504, 1.5, np.inf, -np.inf, np.nan, 65504]
    np.testing.assert_array_equal(got, np.float32(want))   # inf and NaN are written as they are
    # float32 keeps them all, without a warning
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = read_image(write_image(tmp_path / "f.exr", img))[0, :, 0]
        np.testing.assert_array_equal(got, np.float32(vals))
        write_image(tmp_path / "ok.exr", np.full((2, 2, 3), 65504.0), half=True)  # in range


def test_nonfinite_in_8bit(tmp_path):
    img = np.zeros((1, 3, 3))
    img[0, :, 0] = [np.nan, np.inf, -np.inf]
    for tonemap in ("clamp", "reinhard", "aces"):
        for encoding in ("srgb", "linear"):
            got = np.rint(read_image(write_image(tmp_path / "n.png", img, tonemap=tonemap,
                                                 encoding=encoding)) * 255)
            np.testing.assert_array_equal(got[0, :, 0], [0, 255, 0])
    got = read_image(write_image(tmp_path / "n.exr", img, tonemap="reinhard"))
    np.testing.assert_array_equal(got[0, :, 0], [np.nan, 1, 0])


def test_exposure(tmp_path):
    img = np.zeros((1, 3, 4))
    img[0, :, :3] = [[0.25, 0.125, 1.0], [4.0, 0.0, 2.0], [0.5, 0.5, 0.5]]
    img[0, :, 3] = 0.5
    raw, _ = _raw(write_image(tmp_path / "e.png", img, exposure=1))
    np.testing.assert_array_equal(raw[0, :, :3], _srgb8(img[0, :, :3] * 2))
    np.testing.assert_array_equal(raw[0, 0, :3], [188, 137, 255])
    np.testing.assert_array_equal(raw[0, :, 3], 128)                 # alpha untouched
    raw, _ = _raw(write_image(tmp_path / "e.exr", img, exposure=-2.0))
    np.testing.assert_array_equal(raw[0, :, :3], np.float32(img[0, :, :3] / 4))
    np.testing.assert_array_equal(raw[0, :, 3], 0.5)
    raw, _ = _raw(write_image(tmp_path / "e0.exr", img, exposure=np.float32(0)))
    np.testing.assert_array_equal(raw[0], np.float32(img[0]))


def test_tonemaps_in_png_and_exr(tmp_path):
    x = np.array([0.0, 0.18, 0.5, 1.0, 3.0, 16.0, 1e6])
    img = np.repeat(x[None, :, None], 3, axis=2)
    reinhard = x / (1 + x)
    aces = np.clip(x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14), 0, 1)
    for name, want in (("reinhard", reinhard), ("aces", aces)):
        png = np.rint(read_image(write_image(tmp_path / f"{name}.png", img, tonemap=name)) * 255)
        np.testing.assert_array_equal(png[0, :, 0], _srgb8(want))
        exr = read_image(write_image(tmp_path / f"{name}.exr", img, tonemap=name))
        np.testing.assert_array_equal(exr[0, :, 0], np.float32(want))
        half = read_image(write_image(tmp_path / f"{name}h.exr", img, tonemap=name, half=True))
        np.testing.assert_array_equal(half[0, :, 0], _halfround(want))
    png = np.rint(read_image(tmp_path / "reinhard.png")[0, :, 0] * 255)
    np.testing.assert_array_equal(png[[0, 3, 4]], [0, 188, 225])    # 0, 1/2, 3/4 in sRGB
    np.testing.assert_allclose(aces[3], 2.54 / 3.16)                  # 1 -> 0.80
    # "clamp": 8-bit clips, EXR keeps the linear values as they are
    png = np.rint(read_image(write_image(tmp_path / "c.png", img, tonemap="clamp")) * 255)
    np.testing.assert_array_equal(png[0, :, 0], _srgb8(x))
    exr = read_image(write_image(tmp_path / "c.exr", img))
    np.testing.assert_array_equal(exr[0, :, 0], np.float32(x))
    # exposure comes first: 2 stops on 0.25 is reinhard(1) = 0.5
    exr = read_image(write_image(tmp_path / "ex.exr", np.full((1, 1, 3), 0.25), exposure=2,
                                 tonemap="reinhard"))
    np.testing.assert_array_equal(exr, 0.5)


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"exposure": np.float64(40.0)}, ValueError, r"^exposure: .*\[-32, 32\], got 40\.0$"),
    ({"exposure": -33}, ValueError, r"exposure: .*got -33$"),
    ({"exposure": float("nan")}, ValueError, r"exposure: .*got nan$"),
    ({"exposure": np.inf}, ValueError, r"exposure: .*got inf$"),
    ({"exposure": "1"}, TypeError, r"exposure: .*got '1' \(str\)"),
    ({"exposure": True}, TypeError, r"exposure"),
    ({"tonemap": "filmic"}, ValueError, r"^tonemap: expected one of 'clamp', 'reinhard', "
                                        r"'aces', got 'filmic'$"),
    ({"tonemap": np.str_("Reinhard")}, ValueError, r"tonemap: .*got 'Reinhard'$"),
    ({"tonemap": None}, ValueError, r"tonemap: .*got None$"),
])
def test_exposure_and_tonemap_errors(tmp_path, kwargs, exc, match):
    for name in ("x.png", "x.exr"):
        with pytest.raises(exc, match=match) as info:
            write_image(tmp_path / name, np.zeros((2, 2, 3)), **kwargs)
        assert "np." not in str(info.value)
    assert not list(tmp_path.iterdir())


def test_alpha_from_coverage(tmp_path):
    pos, nrm, kd, depth, bg = _scene()
    ids = np.where(bg, -1, 0)
    gbuf = pp.GBuffer(pos, nrm, camera_position=(0, 0, 9), material_id=ids)
    mask = gbuf.valid_mask()
    img = np.where(bg[..., None], np.float32([0.05, 0.06, 0.09]), kd).astype(np.float32)
    raw, names = _raw(write_image(tmp_path / "m.png", img, alpha=mask))
    assert names == ["R", "G", "B", "A"]
    np.testing.assert_array_equal(raw[..., 3], np.where(bg, 0, 255))
    np.testing.assert_array_equal(raw[..., :3], _srgb8(img))           # straight: colour kept
    np.testing.assert_array_equal(np.rint(read_image(tmp_path / "m.png") * 255), raw)
    # EXR: premultiplied (OpenEXR's convention): the background's colour becomes 0
    for half in (False, True):
        raw, names = _raw(write_image(tmp_path / f"m{half}.exr", img, alpha=mask, half=half))
        assert names == ["R", "G", "B", "A"]
        np.testing.assert_array_equal(raw[..., 3], np.where(bg, 0, 1))
        want = np.where(bg[..., None], 0, img)
        np.testing.assert_array_equal(raw[..., :3], _halfround(want) if half else want)
    # float coverage, (H, W, 1) too; alpha is linear and not exposed or tone mapped
    cov = np.linspace(0, 1, H * W).reshape(H, W)
    cov[0, :3] = 0.5
    raw, _ = _raw(write_image(tmp_path / "f.png", img, alpha=cov[..., None], exposure=3,
                              tonemap="aces"))
    np.testing.assert_array_equal(raw[..., 3], np.rint(cov * 255))
    assert (raw[0, :3, 3] == 128).all()
    raw, _ = _raw(write_image(tmp_path / "f.exr", img, alpha=cov, tonemap="reinhard"))
    np.testing.assert_array_equal(raw[..., 3], np.float32(cov))
    np.testing.assert_array_equal(raw[..., :3],
                                  np.float32(img / (1.0 + np.float64(img)) * cov[..., None]))
    # inf or NaN colour under alpha 0 is written as 0 in an EXR
    img2 = img.copy()
    img2[bg] = np.inf
    raw, _ = _raw(write_image(tmp_path / "i.exr", img2, alpha=mask))
    assert (raw[bg][:, :3] == 0).all()


def test_alpha_errors(tmp_path):
    img = np.zeros((H, W, 3))
    with pytest.raises(ValueError, match=r"alpha: expected shape \(6, 9\).*got \(6, 8\)"):
        write_image(tmp_path / "x.png", img, alpha=np.ones((H, W - 1), bool))
    with pytest.raises(ValueError, match=r"alpha: expected shape"):
        write_image(tmp_path / "x.exr", img, alpha=np.ones((H, W, 3)))
    with pytest.raises(ValueError, match=r"alpha: .*own alpha channel"):
        write_image(tmp_path / "x.png", np.zeros((H, W, 4)), alpha=np.ones((H, W)))
    with pytest.raises(ValueError, match=r"alpha: .*\[0, 1\], got 1 outside.*2\.0"):
        write_image(tmp_path / "x.png", img, alpha=np.pad([[2.0]], ((0, H - 1), (0, W - 1))))
    with pytest.raises(ValueError, match=r"alpha: .*NaN"):
        write_image(tmp_path / "x.png", img, alpha=np.full((H, W), np.nan))
    with pytest.raises(TypeError, match=r"alpha: .*dtype"):
        write_image(tmp_path / "x.png", img, alpha=np.full((H, W), "1"))
    for name in ("x.jpg", "x.JPEG"):
        with pytest.raises(ValueError, match=r"alpha: x\.(jpg|JPEG): JPEG has no alpha"):
            write_image(tmp_path / name, img, alpha=np.ones((H, W)))
        with pytest.raises(ValueError, match=r"image: .*JPEG has no alpha"):
            write_image(tmp_path / name, np.zeros((H, W, 4)))
    assert not list(tmp_path.iterdir())
    raw, names = _raw(write_image(tmp_path / "ok.jpg", img))      # RGB JPEG is fine
    assert names == ["R", "G", "B"]


# --- bad files -----------------------------------------------------------------------------------
def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothere.exr"):
        read_gbuffer(tmp_path / "nothere.exr")


@pytest.mark.parametrize("keep", [0.5, 0.02])
def test_truncated_file(tmp_path, keep):
    pos, nrm, kd, depth, bg = _scene()
    ch = {}
    for k in range(4):  # several layers: a file big enough to cut inside the pixel data
        ch.update(_vec(f"L{k}.P", pos + k))
        ch.update(_vec(f"L{k}.N", nrm))
    raw = _exr(tmp_path / "big.exr", ch).read_bytes()
    assert read_gbuffer(tmp_path / "big.exr", "L0", camera_position=(0, 0, 0)).shape == (H, W)
    cut = tmp_path / "cut.exr"
    cut.write_bytes(raw[:max(16, int(len(raw) * keep))])
    with pytest.raises(ValueError, match=r"cut\.exr"):
        read_gbuffer(cut, "L0", camera_position=(0, 0, 0))


def test_text_and_png_are_not_exr(tmp_path):
    txt = tmp_path / "notes.exr"
    txt.write_text("this is not an image\n")
    with pytest.raises(ValueError, match=r"notes\.exr.*EXR"):
        read_gbuffer(txt, camera_position=(0, 0, 0))
    png = write_image(tmp_path / "p.png", np.zeros((2, 2, 3)))
    disguised = tmp_path / "p_png.exr"
    disguised.write_bytes(png.read_bytes())
    with pytest.raises(ValueError, match=r"p_png\.exr.*not an EXR"):
        read_gbuffer(disguised, camera_position=(0, 0, 0))


def test_missing_normal_names_file_pass_and_channels(tmp_path):
    pos, nrm, kd, depth, bg = _scene()
    ch = _vec("ViewLayer.Position", pos)
    ch.update(_vec("ViewLayer.DiffCol", kd, "RGB"))
    path = _exr(tmp_path / "nonormal.exr", ch)
    with pytest.raises(ValueError) as err:
        read_gbuffer(path, camera_position=(0, 0, 0))
    msg = str(err.value)
    assert "nonormal.exr" in msg and "Normal" in msg and "ViewLayer.Position.X" in msg
    assert "ViewLayer.DiffCol.G" in msg
    # incomplete pass: N.Z missing
    ch = _plain(pos, nrm)
    del ch["N.Z"]
    with pytest.raises(ValueError, match=r"incomplete Normal pass.*N\.X, N\.Y"):
        read_gbuffer(_exr(tmp_path / "partial.exr", ch), camera_position=(0, 0, 0))
    # nothing recognisable at all
    path = _exr(tmp_path / "rgb.exr", {c: np.zeros((H, W)) for c in "RGB"})
    with pytest.raises(ValueError, match=r"rgb\.exr.*Position.*Normal.*channels present: "):
        read_gbuffer(path, camera_position=(0, 0, 0))
    # material="index" needs an index pass
    with pytest.raises(ValueError, match="material index.*material='index'"):
        read_gbuffer(_exr(tmp_path / "noid.exr", _plain(pos, nrm)), material="index",
                     camera_position=(0, 0, 0))


def test_bad_values_and_arguments_name_the_file(tmp_path):
    pos, nrm, kd, depth, bg = _scene()
    ch = _plain(pos, nrm, depth)
    ch.update(_vec("diffuse", -kd - 0.1, "RGB"))
    path = _exr(tmp_path / "neg.exr", ch)
    with pytest.raises(ValueError, match=r"neg\.exr.*diffuse.*negative"):
        read_gbuffer(path, camera_position=(0, 0, 0))
    with pytest.raises(ValueError, match="material"):
        read_gbuffer(path, material="nope", camera_position=(0, 0, 0))


def test_unsupported_suffix_lists_every_suffix_that_works(tmp_path):
    from pyphongcl.io import EIGHT_BIT_SUFFIXES
    img = np.full((H, W, 3), 0.5)
    with pytest.raises(ValueError, match=r"^path: x\.xyz: unsupported image extension "
                                         r"'\.xyz'; write_image writes \.exr") as info:
        write_image(tmp_path / "x.xyz", img)
    for ext in (".exr",) + EIGHT_BIT_SUFFIXES:
        assert ext in str(info.value)
        # and each one the text lists is written and read back
        path = write_image(tmp_path / f"y{ext.upper()}", img)
        back = read_image(path)
        assert back.shape[:2] == (H, W)
        assert abs(float(back[..., :3].mean()) - (0.5 if ext == ".exr" else 188 / 255)) < 0.02


def test_uint8_image_is_written_as_its_bytes(tmp_path):
    """An image the device encoded (output="srgb8" / "linear8") goes to an 8-bit file as it is:
    the same file as the float image's host encoding; never through the curve again."""
    shader = pp.Shader()
    g, mats, lights, _ = pp.scene.demo_scene(64, 40, lights=4)
    img = shader.shade(g, mats, lights)
    for output, encoding in (("srgb8", "srgb"), ("linear8", "linear")):
        img8 = shader.shade(g, mats, lights, output=output)
        for alpha in (None, g.valid_mask()):
            write_image(tmp_path / "host.png", img, encoding=encoding, alpha=alpha)
            write_image(tmp_path / "dev.png", img8, encoding=encoding, alpha=alpha)
            host, dev = read_image(tmp_path / "host.png"), read_image(tmp_path / "dev.png")
            assert host.shape[2] == (3 if alpha is None else 4)
            np.testing.assert_array_equal(dev, host)
    rgba = np.concatenate([img8, np.full(img8.shape[:2] + (1,), 128, np.uint8)], axis=-1)
    write_image(tmp_path / "rgba.png", rgba)
    np.testing.assert_array_equal(np.round(read_image(tmp_path / "rgba.png") * 255), rgba)


@pytest.mark.parametrize("name, kw, match", [
    ("a.exr", {}, "image: a.exr: a uint8 image holds encoded"),
    ("a.png", {"exposure": 1.0}, "exposure: a uint8 image is encoded already"),
    ("a.png", {"tonemap": "aces"}, "tonemap: a uint8 image is encoded already"),
    ("a.png", {"aovs": {"depth": np.zeros((2, 3))}}, "aovs: a.png"),
    ("a.jpg", {"alpha": np.ones((2, 3))}, "alpha: a.jpg: JPEG has no alpha")])
def test_uint8_image_errors(tmp_path, name, kw, match):
    with pytest.raises(ValueError, match=match):
        write_image(tmp_path / name, np.zeros((2, 3, 3), np.uint8), **kw)
    assert not (tmp_path / name).exists()
