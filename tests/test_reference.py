"""The NumPy reference itself, on closed forms (not only against the kernel)."""

from __future__ import annotations

import numpy as np
import pytest

import pyphongcl as pp


def one_pixel(normal=(0, 0, 1), position=(0, 0, 0), camera=(0, 0, 5), **kw):
    return pp.GBuffer(position=np.array([[position]], float), normal=np.array([[normal]], float),
                      camera_position=camera, **kw)


MAT = pp.Material(ambient=(0.1, 0.2, 0.3), diffuse=(0.5, 0.25, 0.125),
                  specular=(0.25, 0.5, 1.0), shininess=20.0)


def test_light_along_the_normal_gives_kd_times_intensity_plus_specular():
    # light and viewer on the normal: N.L = 1 and R = N = V, so S = 1
    lights = pp.PointLights([(0, 0, 3)], [(1.0, 2.0, 0.5)])
    img = pp.reference.shade(one_pixel(), [MAT], lights)
    np.testing.assert_allclose(img[0, 0], (MAT.diffuse + MAT.specular) * (1.0, 2.0, 0.5),
                               rtol=1e-14)


def test_light_along_the_normal_viewer_off_mirror():
    # viewer at 90 degrees to the mirror direction: R.V = 0, S = 0, only kd * I remains
    lights = pp.DirectionalLights([(0, 0, -1)], [(2.0, 2.0, 2.0)])
    img = pp.reference.shade(one_pixel(camera=(5, 0, 0)), [MAT], lights)
    np.testing.assert_allclose(img[0, 0], MAT.diffuse * 2.0, rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
def test_mirror_direction_gives_ks_times_intensity(model):
    # L at 60 degrees from N, V its mirror image: R = V (Phong) and H = N (Blinn): S = 1
    theta = np.radians(60)
    L = np.array([np.sin(theta), 0, np.cos(theta)])
    V = np.array([-np.sin(theta), 0, np.cos(theta)])
    lights = pp.DirectionalLights([-L], [(1, 1, 1)])
    img = pp.reference.shade(one_pixel(camera=V * 7), [MAT], lights, model=model)
    np.testing.assert_allclose(img[0, 0], MAT.diffuse * np.cos(theta) + MAT.specular,
                               rtol=1e-12)


@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
@pytest.mark.parametrize("z", [0.0, -0.3, -1.0])
def test_light_behind_the_surface_gives_nothing(model, z):
    # N.L <= 0: no diffuse and no specular, even when the viewer sits on the mirror direction
    lights = pp.DirectionalLights([(0.3, 0, -z if z else 0.0) if z else (1.0, 0, 0)],
                                  [(1, 1, 1)])
    mat = pp.Material(ambient=(0, 0, 0), diffuse=(1, 1, 1), specular=(1, 1, 1), shininess=0)
    img = pp.reference.shade(one_pixel(camera=(-5, 0, 0.01)), [mat], lights, model=model)
    assert np.all(img == 0.0)


def test_phong_exponent_closed_form():
    # L on the normal, V at angle a from it: R = N, S = cos(a)^n
    a, n = np.radians(25), 13.5
    V = np.array([np.sin(a), 0, np.cos(a)])
    mat = pp.Material(diffuse=(0, 0, 0), specular=(1, 1, 1), shininess=n)
    img = pp.reference.shade(one_pixel(camera=4 * V), [mat],
                             pp.DirectionalLights([(0, 0, -1)], [(1, 1, 1)]))
    np.testing.assert_allclose(img[0, 0], np.cos(a) ** n, rtol=1e-12)


def test_blinn_exponent_closed_form():
    # L on the normal, V at angle a: H is at a/2 from N, S = cos(a/2)^n
    a, n = np.radians(50), 7.0
    V = np.array([np.sin(a), 0, np.cos(a)])
    mat = pp.Material(diffuse=(0, 0, 0), specular=(1, 1, 1), shininess=n)
    img = pp.reference.shade(one_pixel(camera=3 * V), [mat],
                             pp.DirectionalLights([(0, 0, -1)], [(1, 1, 1)]),
                             model="blinn-phong")
    np.testing.assert_allclose(img[0, 0], np.cos(a / 2) ** n, rtol=1e-12)


def test_ambient_background_and_unnormalised_normal():
    g = pp.GBuffer(position=np.zeros((1, 2, 3)), normal=np.array([[[0, 0, 1e-3], [0, 0, 9.0]]]),
                   camera_position=(0, 0, 1), material_id=np.array([[0, -1]]))
    lights = pp.DirectionalLights([(0, 0, -1)], [(1, 1, 1)])
    img = pp.reference.shade(g, [MAT], lights, ambient_light=(2, 2, 2), background=(7, 8, 9))
    np.testing.assert_allclose(img[0, 0], 2 * MAT.ambient + MAT.diffuse + MAT.specular)
    np.testing.assert_array_equal(img[0, 1], (7, 8, 9))


def test_zero_normal_and_light_at_the_point_are_unlit():
    g = pp.GBuffer(position=np.zeros((1, 2, 3)), normal=np.array([[[0, 0, 0], [0, 0, 1]]]),
                   camera_position=(0, 0, 1))
    lights = pp.PointLights([(0, 0, 0)], [(1, 1, 1)])  # exactly at both shaded points
    img = pp.reference.shade(g, [MAT], lights, ambient_light=(1, 1, 1))
    np.testing.assert_allclose(img[0], [MAT.ambient, MAT.ambient])


def test_many_lights_sum_linearly():
    rng = np.random.default_rng(0)
    g = pp.GBuffer(position=rng.normal(size=(3, 4, 3)), normal=rng.normal(size=(3, 4, 3)),
                   camera_position=(0, 0, 9))
    a = pp.PointLights(rng.normal(size=(5, 3)) * 4, rng.uniform(size=(5, 3)))
    b = pp.DirectionalLights(rng.normal(size=(3, 3)), rng.uniform(size=(3, 3)))
    mat = pp.Material(ambient=(0, 0, 0), diffuse=(0.3, 0.4, 0.5), specular=(1, 1, 1),
                      shininess=9.5)
    both = pp.reference.shade(g, [mat], [a, b])
    np.testing.assert_allclose(both, pp.reference.shade(g, [mat], a)
                               + pp.reference.shade(g, [mat], b), rtol=1e-12)


@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
def test_normalisation_factors(model):
    n = np.array([0.0, 1.0, 32.0, 1000.0])
    c = pp.specular_normalisation(n, model)
    if model == "phong":
        np.testing.assert_allclose(c, (n + 2) / (2 * np.pi))
    else:
        # exact factor tends to the (n + 8)/(8 pi) approximation from below for large n
        approx = (n + 8) / (8 * np.pi)
        assert np.all(approx >= c * 0.999)
        np.testing.assert_allclose(c[-1], approx[-1], rtol=0.01)


def _albedo(model, n, theta_l, mat, samples=256):
    """Reflected/incident flux for a directional light at theta_l, integrating the outgoing
    radiance times cos(theta_v) over the hemisphere of view directions (midpoint rule in
    cos(theta_v) and phi, which is uniform in solid angle)."""
    mu = (np.arange(samples) + 0.5) / samples          # cos(theta_v)
    phi = (np.arange(2 * samples) + 0.5) / (2 * samples) * 2 * np.pi
    M, PH = np.meshgrid(mu, phi, indexing="ij")
    s = np.sqrt(1 - M ** 2)
    V = np.stack([s * np.cos(PH), s * np.sin(PH), M], axis=-1)
    h, w = V.shape[:2]
    g = pp.GBuffer(position=np.zeros((h, w, 3)), normal=np.broadcast_to([0, 0, 1.0], (h, w, 3)),
                   view=V)
    L = np.array([np.sin(theta_l), 0, np.cos(theta_l)])
    img = pp.reference.shade(g, [mat], pp.DirectionalLights([-L], [(1, 1, 1)]), model=model,
                             energy_conserving=True)
    d_omega = (1.0 / samples) * (2 * np.pi / (2 * samples))
    reflected = np.sum(img[..., 0] * M) * d_omega
    return reflected / np.cos(theta_l)  # incident irradiance is I * cos(theta_l)


@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
@pytest.mark.parametrize("n", [1.0, 10.0, 100.0])
@pytest.mark.parametrize("theta_deg", [0.0, 45.0, 80.0])
def test_white_energy_conserving_surface_reflects_at_most_what_it_receives(model, n,
                                                                          theta_deg):
    theta = np.radians(theta_deg)
    diffuse = pp.Material(diffuse=(1, 1, 1), specular=(0, 0, 0), shininess=n)
    specular = pp.Material(diffuse=(0, 0, 0), specular=(1, 1, 1), shininess=n)
    a_d = _albedo(model, n, theta, diffuse)
    a_s = _albedo(model, n, theta, specular)
    # Lambert: exactly 1 (up to quadrature error); a normalised lobe: <= 1, and close to 1
    # at normal incidence where the normalisation is derived
    assert a_d == pytest.approx(1.0, abs=2e-3)
    assert a_s <= 1.0 + 2e-3
    if theta_deg == 0.0:
        assert a_s == pytest.approx(1.0, abs=0.02)
    mixed = pp.Material(diffuse=(0.5, 0.5, 0.5), specular=(0.5, 0.5, 0.5), shininess=n)
    assert _albedo(model, n, theta, mixed) <= 1.0 + 2e-3


# ---- ranged lights: closed forms of every falloff model and the spot cone ------------------
@pytest.mark.parametrize("falloff,d,expect", [
    ("none", 2.0, 1.0), ("none", 4.0, 1.0), ("none", 4.0 + 1e-9, 0.0),
    ("linear", 0.5, 1.0), ("linear", 1.0, 1.0), ("linear", 2.5, 0.5), ("linear", 4.0, 0.0),
    ("linear", 5.0, 0.0),
    ("inverse-square", 2.0, (1 - (2 / 4) ** 4) ** 2 / 4.0),
    ("inverse-square", 0.01, (1 - (0.01 / 4) ** 4) ** 2 / 0.04 ** 2),   # d < d_min = r / 100
    ("inverse-square", 4.0, 0.0), ("inverse-square", 6.0, 0.0)])
def test_attenuation_closed_forms(falloff, d, expect):
    start = 1.0 if falloff == "linear" else 0.0
    att = pp.reference.attenuation(d, 4.0, falloff, start)
    np.testing.assert_allclose(att, expect, rtol=1e-14, atol=0)


@pytest.mark.parametrize("falloff", ["none", "linear", "inverse-square"])
def test_ranged_light_along_the_normal(falloff):
    # light 2 above the pixel, range 4: I -> att(2) * I on diffuse and specular alike
    kw = dict(falloff_start=1.0) if falloff == "linear" else {}
    lights = pp.PointLights([(0, 0, 2)], [(1.0, 2.0, 0.5)], range=4.0, falloff=falloff, **kw)
    img = pp.reference.shade(one_pixel(camera=(0, 0, 5)), [MAT], lights)
    att = {"none": 1.0, "linear": 2 / 3, "inverse-square": (1 - (2 / 4) ** 4) ** 2 / 4}[falloff]
    np.testing.assert_allclose(img[0, 0], MAT.ambient * 0 + (MAT.diffuse + MAT.specular)
                               * np.array([1.0, 2.0, 0.5]) * att, rtol=1e-13)
    far = pp.PointLights([(0, 0, 4.5)], [(1, 1, 1)], range=4.0, falloff=falloff, **kw)
    assert np.all(pp.reference.shade(one_pixel(), [MAT], far) == 0)   # beyond the range


def test_spot_cone_closed_forms():
    # spot straight down on the pixel from height 1, then moved sideways: cos_t = cos(angle)
    def spot_at(angle_deg, inner=20.0, outer=40.0):
        a = np.radians(angle_deg)
        pos = (np.tan(a), 0.0, 1.0)
        L = pp.SpotLights([pos], [(0, 0, -1)], [(1, 1, 1)], inner, outer)
        mat = pp.Material(ambient=(0, 0, 0), diffuse=(1, 1, 1), specular=(0, 0, 0))
        img = pp.reference.shade(one_pixel(), [mat], L)[0, 0, 0]
        return img / np.cos(a)                                    # divide out N.L

    np.testing.assert_allclose(spot_at(0), 1.0, rtol=1e-14)
    np.testing.assert_allclose(spot_at(20), 1.0, rtol=1e-12)
    assert spot_at(40.001) == 0 and spot_at(60) == 0
    t = (np.cos(np.radians(30)) - np.cos(np.radians(40))) / (np.cos(np.radians(20))
                                                            - np.cos(np.radians(40)))
    np.testing.assert_allclose(spot_at(30), t * t * (3 - 2 * t), rtol=1e-12)
    assert spot_at(29.9, 30, 30) == pytest.approx(1.0, rel=1e-14)   # hard edge
    assert spot_at(30.1, 30, 30) == 0.0
    np.testing.assert_allclose(pp.reference.spot_factor(0.5, 0.9, 0.1), 0.5, rtol=1e-14)


# ---- independence from the host's packing ---------------------------------------------------
# reference.py must compute from the Material and light-set objects themselves: if it reused
# the packing the kernel is fed (material table, merged / ranged light rows), a packing mistake
# would be mirrored in both and every kernel-vs-reference test would still pass.

def test_reference_does_not_use_the_host_packing():
    import ast
    import inspect

    ref = pp.reference
    packing = {"material_table", "collect_lights", "RangedLights", "_ranged_rows", "_sets",
               "TABLE_FIELDS"}
    assert not packing & set(vars(ref)), sorted(packing & set(vars(ref)))
    used = set()
    for node in ast.walk(ast.parse(inspect.getsource(ref))):
        if isinstance(node, ast.Name):
            used.add(node.id)
        elif isinstance(node, ast.Attribute):
            used.add(node.attr)
        elif isinstance(node, ast.alias):
            used.add(node.name.split(".")[-1])
    assert not packing & used, sorted(packing & used)


def test_spot_and_ranged_linear_lights_by_hand():
    """Four pixels on the plane z = 0 (normal +z) at x = 0, 1, 2 tan(20 deg), -1, lit by two
    spot lights and two ranged linear-falloff point lights with different per-light
    parameters, plus a directional light; kd = 1, ks = 0, so each light adds
    I * att(d) * spot * N.L with N.L = (height of the light) / d. Every term is written out
    here, nothing goes through pyphongcl's packing."""
    c = lambda deg: np.cos(np.radians(deg))                 # noqa: E731
    smooth = lambda t: t * t * (3 - 2 * t)                  # noqa: E731
    a = 2 * np.tan(np.radians(20))                          # pixel 2 is 20 deg off spot 0's axis
    xs = [0.0, 1.0, a, -1.0]
    g = pp.GBuffer(position=np.array([[(x, 0.0, 0.0) for x in xs]]),
                   normal=np.broadcast_to([0.0, 0.0, 1.0], (1, 4, 3)), camera_position=(0, 0, 5))
    mat = pp.Material(ambient=(0, 0, 0), diffuse=(1, 1, 1), specular=(0, 0, 0))
    I_s0, I_s1 = np.array([1.0, 0.5, 0.25]), np.array([0.2, 0.4, 0.8])
    I_r0, I_r1 = np.array([2.0, 1.0, 0.5]), np.array([0.0, 1.0, 3.0])
    I_d = np.array([0.125, 0.0625, 0.25])
    # spot 0: at (0, 0, 2) pointing down, cone 10..30 deg, unranged (reaches to infinity);
    # spot 1: at (-1, 0, 1), axis given unnormalised, hard edge at 30 deg, range 1.5, linear
    #         falloff from 0.5 (one set each), or unranged (in one set with spot 0)
    spot0 = pp.SpotLights([(0, 0, 2)], [(0, 0, -1)], [I_s0], 10.0, 30.0)
    spot1 = pp.SpotLights([(-1, 0, 1)], [(0, 0, -3)], [I_s1], 30.0, 30.0, range=1.5,
                          falloff="linear", falloff_start=0.5)
    spots = pp.SpotLights([(0, 0, 2), (-1, 0, 1)], [(0, 0, -1), (0, 0, -3)], [I_s0, I_s1],
                          inner_angle=[10.0, 30.0], outer_angle=[30.0, 30.0])
    # ranged point 0: at (1, 0, 1), range 2, linear from 0.5; point 1: at (0, 0, 1), range 1.5,
    # linear from 0
    ranged = pp.PointLights([(1, 0, 1), (0, 0, 1)], [I_r0, I_r1], range=[2.0, 1.5],
                            falloff="linear", falloff_start=[0.5, 0.0])
    sun = pp.DirectionalLights([(0, 0, -1)], [I_d])         # N.L = 1 everywhere

    def lin(d, r, s):
        return max(0.0, min(1.0, (r - d) / (r - s)))

    # spot 0, pixel at x: d = sqrt(x^2 + 4), N.L = cos_t = 2 / d
    t_x1 = (2 / np.sqrt(5) - c(30)) / (c(10) - c(30))      # x = +-1: 26.57 deg, in the smooth band
    t_x2 = (c(20) - c(30)) / (c(10) - c(30))               # x = a: exactly 20 deg
    s0 = [I_s0 * 1.0,                                      # on the axis: spot 1, N.L 1
          I_s0 * smooth(t_x1) * 2 / np.sqrt(5),
          I_s0 * smooth(t_x2) * c(20),
          I_s0 * smooth(t_x1) * 2 / np.sqrt(5)]
    # spot 1: only pixel 3 (right below it, d = 1) is inside its cone: pixels 0, 1, 2 are 45,
    # 63 and 60 deg off its axis (pixel 0 at d = sqrt 2 < 1.5: the hard edge alone cuts it off);
    # ranged, pixel 3 gets att = (1.5 - 1) / (1.5 - 0.5); unranged, all of I_s1
    s1 = [0 * I_s1, 0 * I_s1, 0 * I_s1, I_s1 * lin(1.0, 1.5, 0.5) * 1.0]
    s1_unranged = [0 * I_s1, 0 * I_s1, 0 * I_s1, I_s1 * 1.0]
    # ranged point 0 at (1, 0, 1): d = sqrt((x - 1)^2 + 1), N.L = 1 / d; pixel 3: d = sqrt 5 > 2
    d_a0 = np.hypot(1 - a, 1.0)
    r0 = [I_r0 * (2 - np.sqrt(2)) / 1.5 / np.sqrt(2),
          I_r0 * (2 - 1) / 1.5 * 1.0,
          I_r0 * (2 - d_a0) / 1.5 / d_a0,
          0 * I_r0]
    # ranged point 1 at (0, 0, 1): d = sqrt(x^2 + 1) < 1.5 for all four pixels
    d_a1 = np.hypot(a, 1.0)
    r1 = [I_r1 * (1.5 - 1) / 1.5 * 1.0,
          I_r1 * (1.5 - np.sqrt(2)) / 1.5 / np.sqrt(2),
          I_r1 * (1.5 - d_a1) / 1.5 / d_a1,
          I_r1 * (1.5 - np.sqrt(2)) / 1.5 / np.sqrt(2)]
    assert 0 < smooth(t_x1) < smooth(t_x2) < 1

    for lights, s1_terms in [([ranged, sun, spot0, spot1], s1),
                             ([spot1, sun, ranged, spot0], s1),
                             ([ranged, spots, sun], s1_unranged)]:
        want = np.array([s0[i] + s1_terms[i] + r0[i] + r1[i] + I_d for i in range(4)])
        for model in ("phong", "blinn-phong"):
            img = pp.reference.shade(g, [mat], lights, model=model)
            np.testing.assert_allclose(img[0], want, rtol=1e-13, atol=1e-15)


def test_materials_by_hand():
    """Three materials with distinct channels, picked per pixel by material_id (and one
    background pixel); a directional light on the normal and each pixel's viewer at angle
    a_i from it (Phong: R = N, S = cos(a_i)^n): I = Ia ka + I (kd + ks cos(a_i)^n)."""
    mats = [pp.Material(ambient=(0.1, 0.2, 0.3), diffuse=(0.4, 0.5, 0.6),
                        specular=(0.7, 0.8, 0.9), shininess=3.0),
            pp.Material(ambient=(0.05, 0.0, 0.5), diffuse=(0.0, 1.0, 0.25),
                        specular=(1.0, 0.0, 0.5), shininess=40.0),
            pp.Material(ambient=(0.3, 0.3, 0.0), diffuse=(0.9, 0.1, 0.0),
                        specular=(0.2, 0.4, 0.6), shininess=0.5)]
    ids = [2, 0, 1, 2, -1]
    angles = np.radians([10.0, 35.0, 20.0, 60.0, 0.0])
    view = np.stack([np.sin(angles), np.zeros(5), np.cos(angles)], axis=-1)[None]
    g = pp.GBuffer(position=np.zeros((1, 5, 3)), normal=np.broadcast_to([0, 0, 2.0], (1, 5, 3)),
                   view=view, material_id=np.array([ids]))
    Ia, I = np.array([0.5, 1.0, 2.0]), np.array([1.0, 0.75, 0.5])
    sun = pp.DirectionalLights([(0, 0, -1)], [I])
    for ec in (False, True):
        img = pp.reference.shade(g, mats, sun, ambient_light=Ia, background=(7, 8, 9),
                                 energy_conserving=ec)
        for px, (j, a) in enumerate(zip(ids, angles)):
            if j < 0:
                np.testing.assert_array_equal(img[0, px], (7, 8, 9))
                continue
            m = mats[j]
            if ec:   # kd / pi * N.L and ks (n + 2) / (2 pi) S N.L, N.L = 1
                want = (Ia * m.ambient + I * (m.diffuse / np.pi + m.specular
                        * (m.shininess + 2) / (2 * np.pi) * np.cos(a) ** m.shininess))
            else:
                want = Ia * m.ambient + I * (m.diffuse + m.specular * np.cos(a) ** m.shininess)
            np.testing.assert_allclose(img[0, px], want, rtol=1e-13)
    with pytest.raises(ValueError, match="material_id"):
        pp.reference.shade(g, mats[:2], sun)                 # id 2 beyond the materials given
    # no materials: the default Material() for every pixel
    d = pp.Material()
    img = pp.reference.shade(pp.GBuffer(position=np.zeros((1, 1, 3)),
                                        normal=np.array([[[0, 0, 1.0]]]), view=view[:, :1]),
                             None, sun, ambient_light=Ia)
    np.testing.assert_allclose(img[0, 0], Ia * d.ambient + I * (d.diffuse + d.specular
                               * np.cos(angles[0]) ** d.shininess), rtol=1e-13)
