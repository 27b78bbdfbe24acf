"""The NumPy float64 twin of kernels/phong.cl: small, batched over pixels and lights, and the
yardstick of every kernel test.

    I = Ia*ka + sum_k Ik * (kd * max(N.L_k, 0) + ks * S_k),    S_k = 0 where N.L_k <= 0
    Phong:       S = max(R.V, 0)^n with R = 2 (N.L) N - L (the explicit reflection vector;
                 the kernel uses the identity R.V = 2 (N.L)(N.V) - L.V)
    Blinn-Phong: S = max(N.H, 0)^n with H = normalize(L + V) (the kernel uses
                 N.H = (N.L + N.V) / sqrt(2 + 2 L.V))
    Both as S = (1 - c)^n = exp(n log1p(-c)) with the complement c = |R - V|^2 / 2 (or
    |N - H|^2 / 2): accurate to n = 1e6 and beyond (the kernels' HIGH_N variants do the same).

Conventions shared with the kernel (documented in the README):
- bases R.V and N.H are clamped to [0, 1] before the power; 0^0 = 1;
- a zero normal or a light exactly at the shaded point (L = 0) give no diffuse and no
  specular from that light, a zero view vector (or the camera at the point) and L = -V in
  Blinn-Phong no specular (exact 0), never NaN;
- materials=None is the default material pp.Material() for every pixel, whatever its id;
- energy_conserving: kd/pi * N.L and ks * c(n) * S * N.L (pyphongcl.materials).

Ranged point lights and spot lights (pyphongcl.lights has the formulas and their sources):
I_k becomes att(d) * spot * I_k, exactly 0 where d^2 > r^2 (the kernel makes the same test on
d^2, so a light at exactly its range is judged alike when d^2 and r^2 are exact).

Shadowed lights (a light set with shadow_maps, pyphongcl.shadows): each light's diffuse and
specular times shadow_visibility (below: kernels/shadow.h's test in float64, from each
ShadowMap's own depth, matrices and filter settings).

Independence from the host's packing: the materials are read from each Material's own
attributes and the lights from each light set's own attributes (positions, intensities, range,
falloff, cone angles in degrees), never from the packed material table or the merged / packed
light arrays the kernel is given. A packing mistake therefore shows up as a kernel-vs-reference
difference instead of being mirrored in both.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Union

import numpy as np
from numpy.typing import ArrayLike

from .gbuffer import GBuffer
from .lights import FALLOFFS, DirectionalLights, PointLights, SpotLights, light_sets
from .materials import Material, collect_materials, specular_normalisation
from ._validate import rgb

if TYPE_CHECKING:   # a name for the annotations only
    from .shadows import ShadowMap

_LightSet = Union[PointLights, SpotLights, DirectionalLights]
#: what `lights` takes (as Shader.shade): None, one light set, or a list or tuple of them
LightSets = Union[_LightSet, list[_LightSet], tuple[_LightSet, ...], None]

#: lights evaluated together: bounds memory to pixels * LIGHT_BATCH float64 temporaries
LIGHT_BATCH = 32


def _normalise(v):
    """v / |v| along the last axis; zero vectors stay zero. Scaled first by the largest
    component, so lengths of 1e-200 or 1e200 neither underflow nor overflow."""
    v = np.asarray(v, dtype=np.float64)
    m = np.max(np.abs(v), axis=-1, keepdims=True)
    safe = np.where(m > 0, m, 1.0)
    u = v / safe
    length = np.linalg.norm(u, axis=-1, keepdims=True)
    out = np.where(length > 0, u / np.where(length > 0, length, 1.0), 0.0)
    assert np.all(np.isfinite(out))
    return out


def _pixel_materials(gbuf, materials, model):
    """Per-pixel ka, kd, ks (P, 3), n (P,) and c(n) (P,) for the flattened valid pixels, from
    each Material's own attributes (or the G-buffer's per-pixel channels)."""
    mats = collect_materials(materials) or [Material()]
    npx = gbuf.height * gbuf.width
    ids = (np.zeros(npx, dtype=np.int64) if gbuf.material_id is None
           else gbuf.material_id.reshape(-1).astype(np.int64))
    needs_table = any(getattr(gbuf, c) is None for c in ("ambient", "diffuse", "specular",
                                                         "shininess"))
    if needs_table and materials is not None and not collect_materials(materials):
        raise ValueError("materials: an empty list, but the G-buffer's pixels read their "
                         "material from it; pass None for the default material")
    if materials is None:   # the default material, whatever the ids
        ids = np.minimum(ids, 0)
    if needs_table and ids.max(initial=0) >= len(mats):
        raise ValueError(f"materials: {len(mats)} material(s) given, but material_id goes "
                         f"up to {ids.max()}")
    safe = np.clip(ids, 0, len(mats) - 1)

    def channel(name, per_material):
        """The G-buffer's per-pixel channel `name` if it has one, else per_material (M, c)
        indexed by each pixel's material id."""
        arr = getattr(gbuf, name)
        if arr is not None:
            return np.asarray(arr, np.float64).reshape(npx, -1)
        return np.asarray(per_material, np.float64).reshape(len(mats), -1)[safe]

    ka = channel("ambient", [m.ambient for m in mats])
    kd = channel("diffuse", [m.diffuse for m in mats])
    ks = channel("specular", [m.specular for m in mats])
    n = channel("shininess", [m.shininess for m in mats])[:, 0]
    return ka, kd, ks, n, specular_normalisation(n, model)


def attenuation(d: ArrayLike, range: ArrayLike, falloff: str = "none",
                falloff_start: ArrayLike = 0.0,
                min_distance: ArrayLike | None = None) -> np.ndarray:
    """Distance attenuation att(d) of one falloff model (float64, broadcasting); 0 where
    d > range. See pyphongcl.lights for the formulas."""
    d = np.asarray(d, np.float64)
    r = np.asarray(range, np.float64)
    inside = d * d <= r * r
    if falloff == "none":
        att = np.ones_like(d)
    elif falloff == "linear":
        s = np.asarray(falloff_start, np.float64)
        att = np.clip((r - d) / (r - s), 0.0, 1.0)
    elif falloff == "inverse-square":
        dmin = 0.01 * r if min_distance is None else np.asarray(min_distance, np.float64)
        win = np.clip(1.0 - (d / r) ** 4, 0.0, 1.0) ** 2
        att = win / np.maximum(d * d, dmin * dmin)
    else:
        raise ValueError(f"falloff: expected one of {FALLOFFS}, got {falloff!r}")
    return np.where(inside, att, 0.0)


def spot_factor(cos_t: ArrayLike, cos_inner: ArrayLike, cos_outer: ArrayLike) -> np.ndarray:
    """Smooth cone falloff: t = saturate((cos_t - cos_outer) / (cos_inner - cos_outer)),
    t^2 (3 - 2t); a hard edge (cos_inner == cos_outer) gives 1 where cos_t > cos_outer."""
    cos_t, ci, co = (np.asarray(x, np.float64) for x in (cos_t, cos_inner, cos_outer))
    diff = ci - co
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(diff > 0, np.clip((cos_t - co) / np.where(diff > 0, diff, 1.0), 0, 1),
                     np.where(cos_t > co, 1.0, 0.0))
    return t * t * (3.0 - 2.0 * t)


def shadow_visibility(shadow_map: ShadowMap, points: ArrayLike, normals: ArrayLike,
                      to_light: ArrayLike) -> np.ndarray:
    """(P,) visibility in [0, 1] of world `points` (P, 3) with unit `normals` for a light
    whose unit vectors toward it are `to_light` (P, 3), from `shadow_map` (a ShadowMap): the
    test of pyphongcl.shadows (face farthest inside, normal offset, bias, n x n PCF), float64."""
    m = shadow_map
    P = np.asarray(points, np.float64).reshape(-1, 3)
    N = np.asarray(normals, np.float64).reshape(-1, 3)
    L = np.asarray(to_light, np.float64).reshape(-1, 3)
    ph = np.concatenate([P, np.ones((len(P), 1))], axis=1)
    texel = m.texel_size
    best_m = np.full(len(P), -1.0)
    best_w = np.ones(len(P))
    clip = np.zeros((len(P), 4))
    clip[:, 3] = 1.0
    mn = np.zeros((len(P), 4))
    tex = np.zeros(len(P))
    face = np.zeros(len(P), np.int64)
    for f in range(m.faces):
        c = ph @ m.matrix[f].T
        x, y, z, w = c.T
        marg = w - np.maximum(np.abs(x), np.abs(y))
        better = (w > 0) & (marg >= 0) & (z >= 0) & (z <= w) & (marg * best_w > best_m * w)
        best_m = np.where(better, marg, best_m)
        best_w = np.where(better, w, best_w)
        clip[better] = c[better]
        mn[better] = N[better] @ m.matrix[f][:, :3].T
        tex[better] = texel[f]
        face[better] = f
    have = best_m >= 0
    cos = np.minimum(np.einsum("pc,pc->p", N, L), 1.0)
    sin = np.sqrt(np.maximum(1.0 - cos * cos, 0.0))
    n = m.pcf
    delta = m.normal_offset * (1.0 + (n - 1) * 0.5) * tex * clip[:, 3] * sin
    c2 = clip + delta[:, None] * mn
    w2 = np.where(c2[:, 3] > 0, c2[:, 3], 1.0)
    s = (c2[:, 0] / w2 + 1.0) * (0.5 * m.width)
    r = (1.0 - c2[:, 1] / w2) * (0.5 * m.height)
    zr = c2[:, 2] / w2 - m.bias
    s = np.clip(np.nan_to_num(s, nan=-4.0), -4.0, m.width + 4.0)
    r = np.clip(np.nan_to_num(r, nan=-4.0), -4.0, m.height + 4.0)
    i0 = np.floor(s + 0.5 - 0.5 * n).astype(np.int64)
    j0 = np.floor(r + 0.5 - 0.5 * n).astype(np.int64)
    depth = m.depth
    lit = np.zeros(len(P))
    for dj in range(n):
        j = np.clip(j0 + dj, 0, m.height - 1)
        for di in range(n):
            i = np.clip(i0 + di, 0, m.width - 1)
            lit += zr <= depth[face, j, i]
    return np.where(have, lit / (n * n), 1.0)


def _visibility(ls, k, P, N, L):
    """(p, k) visibility of the lights k (a slice) of the set `ls` (None: no shadow maps),
    L (p, k, 3) the unit vectors toward them."""
    if not getattr(ls, "shadowed", False):
        return None
    maps = ls.shadow_maps[k]
    return np.stack([shadow_visibility(mp, P, N, L[:, j]) for j, mp in enumerate(maps)], axis=1)


def shade(gbuffer: GBuffer, materials: Material | Sequence[Material] | None = None,
          lights: LightSets = None, ambient_light: ArrayLike = (0.0, 0.0, 0.0),
          model: str = "phong", background: ArrayLike = (0.0, 0.0, 0.0),
          energy_conserving: bool = False) -> np.ndarray:
    """Float64 reference image (H, W, 3) for the same arguments as Shader.shade."""
    return shade_with_condition(gbuffer, materials, lights, ambient_light, model, background,
                                energy_conserving)[0]


def shade_with_condition(gbuffer: GBuffer,
                         materials: Material | Sequence[Material] | None = None,
                         lights: LightSets = None, ambient_light: ArrayLike = (0.0, 0.0, 0.0),
                         model: str = "phong", background: ArrayLike = (0.0, 0.0, 0.0),
                         energy_conserving: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(image, weighted): the reference image and the same sum with every specular term
    multiplied by its base's condition number kappa >= 1, for error bounds in float32.

    Blinn-Phong builds H = (L + V) / |L + V|; an absolute error e in L or V (float32 inputs
    and arithmetic) moves H by about e / |L + V|, so near L = -V the base N.H, and S = base^n
    with it, carries a relative error n e / |L + V|: kappa = max(1, 1 / |L + V|). Phong's
    R.V has no such division: kappa = 1 (weighted equals image)."""
    if not isinstance(gbuffer, GBuffer):
        raise TypeError(f"gbuffer: expected a GBuffer, got {type(gbuffer).__name__}")
    gbuffer.check_materials(materials)
    if model not in ("phong", "blinn-phong"):
        raise ValueError(f"model: expected 'phong' or 'blinn-phong', got {model!r}")
    gbuf = gbuffer.to_host()
    h, w = gbuf.height, gbuf.width
    npx = h * w
    ia = rgb("ambient_light", ambient_light)
    bg = rgb("background", background)

    valid = gbuf.valid_mask().reshape(npx)
    P_ = np.asarray(gbuf.position, np.float64).reshape(npx, 3)[valid]
    N_ = _normalise(np.asarray(gbuf.normal, np.float64).reshape(npx, 3)[valid])
    if gbuf.view is not None:
        V_ = _normalise(np.asarray(gbuf.view, np.float64).reshape(npx, 3)[valid])
    else:
        V_ = _normalise(gbuf.camera_position[None, :] - P_)
    ka, kd, ks, n, c_n = _pixel_materials(gbuf, materials, model)
    Ia = (np.broadcast_to(ia, (npx, 3)) if gbuf.ambient_light is None
          else np.asarray(gbuf.ambient_light, np.float64).reshape(npx, 3))

    sets = light_sets(lights)
    ls: Any   # the three loops below go over sets of different types under this one name
    # the kernel's three loops, in its order: unranged point lights, ranged point lights and
    # spot lights (in the order given), directional lights
    point_sets = [s for s in sets if isinstance(s, PointLights) and s.range is None]
    ranged_sets = [s for s in sets if isinstance(s, SpotLights)
                   or (isinstance(s, PointLights) and s.range is not None)]
    dir_sets = [s for s in sets if isinstance(s, DirectionalLights)]
    diffuse_sum = np.zeros((npx, 3))
    specular_sum = np.zeros((npx, 3))
    weighted_sum = np.zeros((npx, 3))
    n_ = n[valid]

    def accumulate(L, intensity, att=None):
        """L: (p, k, 3) unit vectors toward the lights (0 where undefined); intensity (k, 3);
        att: (p, k) attenuation (distance falloff times spot cone) or None."""
        ndl = np.einsum("pkc,pc->pk", L, N_)
        lit = ndl > 0
        # the complement 1 - base, without cancellation: 1 - R.V = |R - V|^2 / 2 and
        # 1 - N.H = |N - H|^2 / 2 for unit vectors (exact identities); its error is about
        # theta * eps instead of eps, which matters for large n (error ~ n * eps otherwise)
        if model == "phong":
            R = 2.0 * ndl[..., None] * N_[:, None, :] - L
            comp = 0.5 * np.sum((R - V_[:, None, :]) ** 2, axis=-1)
        else:
            H = _normalise(L + V_[:, None, :])
            comp = 0.5 * np.sum((N_[:, None, :] - H) ** 2, axis=-1)
            comp = np.where(np.linalg.norm(L + V_[:, None, :], axis=-1) > 0, comp, 1.0)
        kappa = 1.0
        if model != "phong":
            kappa = 1.0 / np.maximum(np.linalg.norm(L + V_[:, None, :], axis=-1), 1e-300)
            kappa = np.maximum(kappa, 1.0)
        # no view direction (V = 0: camera at the point, or a zero view vector): no specular
        comp = np.where(np.any(V_ != 0, axis=-1)[:, None], comp, 1.0)
        comp = np.minimum(comp, 1.0)           # base = 1 - comp clamped to [0, 1]
        nn = np.broadcast_to(n_[:, None], comp.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            pw = np.exp(nn * np.log1p(-comp))  # base^n; 0^0 = 1 below
        pw = np.where(comp >= 1.0, np.where(nn == 0, 1.0, 0.0), pw)
        S = np.where(lit, pw, 0.0)
        dif = np.where(lit, ndl, 0.0)
        if energy_conserving:
            S = S * dif
        assert np.all(np.isfinite(S)) and np.all((S >= 0) & (S <= 1.0))
        if att is not None:
            dif = dif * att
            S = S * att
        d = dif @ intensity
        s = S @ intensity
        return d, s, (S * kappa) @ intensity

    dsum = np.zeros((P_.shape[0], 3))
    ssum = np.zeros((P_.shape[0], 3))
    wsum = np.zeros((P_.shape[0], 3))

    def add(d, s, ws):
        """Add one batch's diffuse, specular and condition-weighted sums (in place)."""
        nonlocal dsum, ssum, wsum
        dsum += d
        ssum += s
        wsum += ws

    for ls in point_sets:
        for start in range(0, len(ls.position), LIGHT_BATCH):
            k = slice(start, start + LIGHT_BATCH)
            L = _normalise(ls.position[k][None, :, :] - P_[:, None, :])  # 0 where light at P
            add(*accumulate(L, ls.intensity[k], _visibility(ls, k, P_, N_, L)))
    for ls in ranged_sets:
        spot = isinstance(ls, SpotLights)
        if spot:
            cos_inner = np.cos(np.radians(ls.inner_angle))
            cos_outer = np.cos(np.radians(ls.outer_angle))
        for start in range(0, len(ls.position), LIGHT_BATCH):
            k = slice(start, start + LIGHT_BATCH)
            delta = ls.position[k][None, :, :] - P_[:, None, :]
            dist = np.sqrt(np.einsum("pkc,pkc->pk", delta, delta))
            L = _normalise(delta)
            if ls.range is None:   # an unranged spot light reaches to infinity
                att = np.ones_like(dist)
            else:
                att = attenuation(dist, ls.range[k], ls.falloff,
                                  0.0 if ls.falloff_start is None else ls.falloff_start[k],
                                  None if ls.min_distance is None else ls.min_distance[k])
            if spot:
                cos_t = -np.einsum("pkc,kc->pk", L, ls.direction[k])
                att = att * spot_factor(cos_t, cos_inner[k], cos_outer[k])
            vis = _visibility(ls, k, P_, N_, L)
            add(*accumulate(L, ls.intensity[k], att if vis is None else att * vis))
    for ls in dir_sets:
        to_light = ls.to_light
        for start in range(0, len(to_light), LIGHT_BATCH):
            k = slice(start, start + LIGHT_BATCH)
            L = np.broadcast_to(to_light[k][None, :, :], (P_.shape[0], len(to_light[k]), 3))
            add(*accumulate(L, ls.intensity[k], _visibility(ls, k, P_, N_, L)))
    diffuse_sum[valid] = dsum
    specular_sum[valid] = ssum
    weighted_sum[valid] = wsum

    kd_eff = kd / np.pi if energy_conserving else kd
    ks_eff = ks * c_n[:, None] if energy_conserving else ks
    image = Ia * ka + kd_eff * diffuse_sum + ks_eff * specular_sum
    weighted = Ia * ka + kd_eff * diffuse_sum + ks_eff * weighted_sum
    image[~valid] = bg
    weighted[~valid] = bg
    assert image.shape == (npx, 3) and np.all(weighted >= image - 1e-12 * np.abs(image))
    return image.reshape(h, w, 3), weighted.reshape(h, w, 3)
