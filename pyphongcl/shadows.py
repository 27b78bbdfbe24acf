"""Shadow maps: a depth image per light and the light's view-projection, as data.

    maps = shader.shadow_maps(scene, sun, size=2048)        # the OpenCL rasteriser, depth only
    sun = pp.DirectionalLights(direction, intensity, shadow_maps=maps)   # one map per light
    sun = sun.with_shadow_maps(maps)                         # the same, on an existing set
    m = pp.ShadowMap(depth, matrix, bias=1e-5, normal_offset=1.0, pcf=3)   # your own

Lights with maps are shaded in a loop of their own (kernels/shadow.h), their diffuse and
specular times the visibility in [0, 1]; a frame without them runs exactly the kernels it ran
before shadows existed.

Conventions (what a map made elsewhere, e.g. by a deferred renderer, must follow)
-------------------------------------------------------------------------------
- `matrix`: (4, 4) per face, float, *world* coordinates to clip coordinates for column vectors,
  clip = M @ (x, y, z, 1), M indexed [row, column] as NumPy prints it (OpenGL/GLM store the
  transpose in memory: np.array(glm_values).reshape(4, 4).T). NDC = clip.xyz / clip.w.
- Depth range [0, 1] (Direct3D / Vulkan / Metal): NDC z = 0 at the near plane, 1 at the far
  plane. An OpenGL projection (NDC z in [-1, 1]) pairs with its depth texture (window depth
  (z + 1) / 2) through `from_opengl(matrix)`.
- `depth`: (H, W) for one face or (F, H, W), float32, the NDC z of the nearest occluder; row 0
  is the top row (NDC y = +1), column 0 the left (NDC x = -1); texel (i, j) has its centre at
  NDC ((i + 0.5) / W * 2 - 1, 1 - (j + 0.5) / H * 2). 1 (or anything larger, +inf included)
  means no occluder. (OpenGL's glReadPixels returns the bottom row first: pass depth[::-1].)
- Faces: a spot light has one (perspective), a directional light one (orthographic), a point
  light six (a cube's 90 degree perspective faces); any number is accepted. A point is looked
  up in the face whose frustum (w > 0, |x| <= w, |y| <= w, 0 <= z <= w) holds it farthest from
  the edges; a point in no face's frustum is lit (visibility 1).
- The test: the receiver is moved along its unit normal by normal_offset texels (of the chosen
  face, at the receiver's distance) times (1 + (pcf - 1) / 2) times sin(theta), theta the
  angle between the normal and the light; its depth z (NDC, minus `bias`) is compared with the
  pcf x pcf texels around it (from floor(s + 0.5 - pcf / 2), s the texel coordinate, clamped
  to the face): lit where z <= depth; visibility = lit taps / pcf^2. kernels/shadow.h and
  pyphongcl.reference.shadow_visibility implement it.

Maps made here (`shader.shadow_maps`, pyphongcl/passes/shadow_depth.py): directional lights get an
orthographic map fitted to the scene's vertices (their extent across the light, padded so that
the filter never leaves the map, and their depth range); spot lights a perspective map of the
cone (plus the same padding) from the light, near = far * NEAR_RATIO, far the farthest vertex
(or the range, if nearer); point lights six faces the same way. The depth stays on the device;
`ShadowMap.depth` reads it back on first use.
"""

from __future__ import annotations

from typing import Any, Optional, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_float_array
from .layout import SHADOW_BLOCK, shadow_face_texels

#: defaults of ShadowMap (measured on a sphere over a plane at grazing light: tests/test_shadows.py)
DEFAULT_BIAS = 2.0 ** -16
DEFAULT_NORMAL_OFFSET = 1.0
DEFAULT_PCF = 3
MAX_PCF = 15
#: the near plane of perspective maps made here, as a fraction of their far plane
NEAR_RATIO = 1e-3
#: texels of padding around a fitted map, beyond the filter's reach
PAD_TEXELS = 2
#: largest side of a map face (texel coordinates stay exact in float32)
MAX_SIDE = 16384


class ShadowMap:
    """A light's shadow map: `depth` (H, W) or (F, H, W) NDC depths of the nearest occluder,
    `matrix` (4, 4) or (F, 4, 4) world-to-clip per face (module docstring: the conventions),
    `bias` (subtracted from the receiver's NDC depth), `normal_offset` (texels the receiver
    moves along its normal, scaled by the filter's reach and sin(theta)), `pcf` (the filter's
    kernel size n: n x n taps; 1 is a hard shadow). The arrays are copied (depth to float32,
    matrix to float64) and read-only."""

    def __init__(self, depth: Union[ArrayLike, DeviceDepth], matrix: ArrayLike,
                 bias: float = DEFAULT_BIAS, normal_offset: float = DEFAULT_NORMAL_OFFSET,
                 pcf: int = DEFAULT_PCF) -> None:
        m = as_float_array("ShadowMap.matrix", matrix)
        if m.shape == (4, 4):
            m = m[None]
        if m.ndim != 3 or m.shape[1:] != (4, 4) or m.shape[0] < 1:
            raise ValueError(f"ShadowMap.matrix: expected shape (4, 4) or (F, 4, 4), got "
                             f"{m.shape}")
        if not np.all(np.isfinite(m)):
            raise ValueError("ShadowMap.matrix: NaN or Inf")
        self.matrix: NDArray[np.float64] = np.array(m, np.float64)
        self.matrix.setflags(write=False)
        self._device: Optional[DeviceDepth] = None
        self._depth: Optional[NDArray[np.float32]]
        self.height: int
        self.width: int
        if isinstance(depth, DeviceDepth):
            if depth.faces != len(m):
                raise ValueError(f"ShadowMap: {depth.faces} depth faces for {len(m)} matrices")
            self._device, self._depth = depth, None
            self.height, self.width = depth.height, depth.width
        else:
            d = as_float_array("ShadowMap.depth", depth)
            if d.ndim == 2:
                d = d[None]
            if d.ndim != 3 or d.shape[0] != len(m):
                raise ValueError(f"ShadowMap.depth: expected shape (H, W) or ({len(m)}, H, W) "
                                 f"for {len(m)} face(s), got {d.shape}")
            if np.any(np.isnan(d)):
                raise ValueError("ShadowMap.depth: NaN (use 1 or +inf for no occluder)")
            self._depth = np.array(d, np.float32)
            self._depth.setflags(write=False)
            self.height, self.width = d.shape[1:]
        if not (1 <= self.height <= MAX_SIDE and 1 <= self.width <= MAX_SIDE):
            raise ValueError(f"ShadowMap.depth: {self.width}x{self.height} texels per face; "
                             f"1 to {MAX_SIDE} per side")
        self.faces: int = len(m)
        if isinstance(pcf, bool) or int(pcf) != pcf or not 1 <= pcf <= MAX_PCF:
            raise ValueError(f"ShadowMap.pcf: expected an integer kernel size 1..{MAX_PCF}, "
                             f"got {pcf!r}")
        self.pcf: int = int(pcf)
        for name, v in (("bias", bias), ("normal_offset", normal_offset)):
            if isinstance(v, bool) or not np.isfinite(float(v)):
                raise ValueError(f"ShadowMap.{name}: expected a finite number, got {v!r}")
        if not normal_offset >= 0:
            raise ValueError(f"ShadowMap.normal_offset: expected >= 0 texels, got "
                             f"{normal_offset!r}")
        self.bias: float = float(bias)
        self.normal_offset: float = float(normal_offset)

    @property
    def depth(self) -> NDArray[np.float32]:
        """(F, H, W) float32 depths (read back from the device on first use; read-only)."""
        if self._depth is None:
            # no host depth means a device one (__init__ sets one of the two)
            assert self._device is not None
            self._depth = self._device.read()
        return self._depth

    @property
    def texel_size(self) -> NDArray[np.float64]:
        """(F,) world size of one texel at clip w = 1 per face: max(2 / (W |M[0, :3]|),
        2 / (H |M[1, :3]|)); at a point, times its clip w (1 for orthographic faces)."""
        return texel_sizes(self.matrix, self.width, self.height)

    def with_filter(self, bias: Optional[float] = None, normal_offset: Optional[float] = None,
                    pcf: Optional[int] = None) -> ShadowMap:
        """A ShadowMap over the same depth (not copied) with other filter settings."""
        out = object.__new__(ShadowMap)
        out.__dict__.update(self.__dict__)
        if pcf is not None:
            if isinstance(pcf, bool) or int(pcf) != pcf or not 1 <= pcf <= MAX_PCF:
                raise ValueError(f"ShadowMap.pcf: expected an integer kernel size "
                                 f"1..{MAX_PCF}, got {pcf!r}")
            out.pcf = int(pcf)
        if bias is not None:
            if isinstance(bias, bool) or not np.isfinite(float(bias)):
                raise ValueError(f"ShadowMap.bias: expected a finite number, got {bias!r}")
            out.bias = float(bias)
        if normal_offset is not None:
            if not normal_offset >= 0:
                raise ValueError(f"ShadowMap.normal_offset: expected >= 0 texels, got "
                                 f"{normal_offset!r}")
            out.normal_offset = float(normal_offset)
        return out

    def __repr__(self) -> str:
        where = "device" if self._device is not None and self._depth is None else "host"
        return (f"ShadowMap({self.faces} face(s) of {self.width}x{self.height}, pcf={self.pcf}, "
                f"bias={self.bias:g}, normal_offset={self.normal_offset:g}, {where})")


def to_blocked(depth):
    """(F, H, W) depths as the device stores them: per face SHADOW_BLOCK x SHADOW_BLOCK
    blocks (each contiguous), blocks row by row; partial blocks padded with 1 (no occluder).
    Flat float32, F * shadow_face_texels(W, H) texels."""
    d = np.asarray(depth, np.float32)
    f, h, w = d.shape
    b = SHADOW_BLOCK
    hb, wb = -(-h // b), -(-w // b)
    pad = np.ones((f, hb * b, wb * b), np.float32)
    pad[:, :h, :w] = d
    return np.ascontiguousarray(pad.reshape(f, hb, b, wb, b).transpose(0, 1, 3, 2, 4)).ravel()


def from_blocked(flat, faces, height, width):
    """The inverse of to_blocked: (faces, height, width) float32, row-major."""
    b = SHADOW_BLOCK
    hb, wb = -(-height // b), -(-width // b)
    d = np.asarray(flat, np.float32).reshape(faces, hb, wb, b, b).transpose(0, 1, 3, 2, 4)
    return np.ascontiguousarray(d.reshape(faces, hb * b, wb * b)[:, :height, :width])


class DeviceDepth:
    """Depth faces in a device buffer (made by pyphongcl/passes/shadow_depth.py): `buffer` holds
    faces * shadow_face_texels(width, height) float32 texels from texel `texel0` on, face
    after face, each blocked (to_blocked); `events` complete when they are written. Several
    maps of one call share one buffer."""

    def __init__(self, context, queue, buffer, texel0, faces, height, width, events, keep=None):
        self.context, self.queue, self.buffer = context, queue, buffer
        self.texel0, self.faces, self.height, self.width = int(texel0), faces, height, width
        self.events = list(events)
        #: the pass's other buffers (records, lists), held until the events complete
        self.keep = keep

    def settle(self):
        """Drop the pass's buffers once the depth is written (back to the pool)."""
        if self.keep is not None:
            import pyopencl as cl

            done = cl.command_execution_status.COMPLETE
            if all(e.command_execution_status == done for e in self.events):
                self.keep = None

    def read(self) -> NDArray[np.float32]:
        import pyopencl as cl

        flat = np.empty(self.faces * shadow_face_texels(self.width, self.height), np.float32)
        cl.enqueue_copy(self.queue, flat, self.buffer, src_offset=4 * self.texel0,
                        wait_for=self.events, is_blocking=True)
        self.keep = None
        out = from_blocked(flat, self.faces, self.height, self.width)
        out.setflags(write=False)
        return out


def texel_sizes(matrix: ArrayLike, width: int, height: int) -> NDArray[np.float64]:
    """(F,) world size of a texel at clip w = 1 for each face of `matrix` (F, 4, 4)."""
    m = np.asarray(matrix, np.float64).reshape(-1, 4, 4)
    with np.errstate(divide="ignore"):
        tx = 2.0 / (width * np.linalg.norm(m[:, 0, :3], axis=1))
        ty = 2.0 / (height * np.linalg.norm(m[:, 1, :3], axis=1))
    return np.maximum(tx, ty)


def check_maps(kind, maps, count):
    """`maps` as a tuple of `count` ShadowMaps (a TypeError / ValueError naming `kind`)."""
    if isinstance(maps, ShadowMap):
        maps = [maps]
    try:
        maps = tuple(maps)
    except TypeError:
        raise TypeError(f"{kind}.shadow_maps: expected a list of ShadowMap (one per light), "
                        f"got {type(maps).__name__}") from None
    for i, m in enumerate(maps):
        if not isinstance(m, ShadowMap):
            raise TypeError(f"{kind}.shadow_maps[{i}]: expected a ShadowMap, got "
                            f"{type(m).__name__}")
    if len(maps) != count:
        raise ValueError(f"{kind}.shadow_maps: {len(maps)} map(s) for {count} light(s); one "
                         "per light")
    return maps


# -- matrices (float64, clip = M @ (x, y, z, 1)) --------------------------------------------------
def look_at(eye: ArrayLike, target: ArrayLike,
            up: ArrayLike = (0.0, 1.0, 0.0)) -> NDArray[np.float64]:
    """World-to-view (4, 4): the view looks down -z, y up (right-handed, as OpenGL)."""
    eye, target, up = (np.asarray(v, np.float64) for v in (eye, target, up))
    f = target - eye
    f = f / np.linalg.norm(f)
    return _view(eye, f, up)


def _basis(forward, up=None):
    """Unit (right, up, forward) with forward given; up: the world axis least aligned with it
    where not given (or parallel)."""
    f = np.asarray(forward, np.float64)
    f = f / np.linalg.norm(f)
    if up is not None:
        u = np.asarray(up, np.float64)
        r = np.cross(f, u)
        if np.linalg.norm(r) > 1e-9 * np.linalg.norm(u):
            r = r / np.linalg.norm(r)
            return r, np.cross(r, f), f
    axis = np.eye(3)[int(np.argmin(np.abs(f)))]
    r = np.cross(f, axis)
    r = r / np.linalg.norm(r)
    return r, np.cross(r, f), f


def _view(eye, forward, up):
    r, u, f = _basis(forward, up)
    v = np.eye(4)
    v[0, :3], v[1, :3], v[2, :3] = r, u, -f
    v[:3, 3] = -v[:3, :3] @ np.asarray(eye, np.float64)
    return v


def orthographic(left: float, right: float, bottom: float, top: float, near: float,
                 far: float) -> NDArray[np.float64]:
    """View-to-clip (4, 4), depth [0, 1] (near at view z = -near, far at -far)."""
    p = np.zeros((4, 4))
    p[0, 0], p[0, 3] = 2.0 / (right - left), -(right + left) / (right - left)
    p[1, 1], p[1, 3] = 2.0 / (top - bottom), -(top + bottom) / (top - bottom)
    p[2, 2], p[2, 3] = -1.0 / (far - near), -near / (far - near)
    p[3, 3] = 1.0
    return p


def perspective(fov_y: float, aspect: float, near: float, far: float) -> NDArray[np.float64]:
    """View-to-clip (4, 4): vertical field of view fov_y degrees, depth [0, 1]
    (z_ndc = far (d - near) / (d (far - near)) at view depth d)."""
    t = np.tan(np.radians(fov_y) / 2.0)
    p = np.zeros((4, 4))
    p[0, 0], p[1, 1] = 1.0 / (t * aspect), 1.0 / t
    p[2, 2], p[2, 3] = -far / (far - near), -far * near / (far - near)
    p[3, 2] = -1.0
    return p


def from_opengl(matrix: ArrayLike) -> NDArray[np.float64]:
    """An OpenGL world-to-clip matrix (NDC z in [-1, 1]) remapped to this module's depth
    range [0, 1], the depth an OpenGL depth texture holds ((z + 1) / 2)."""
    remap = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 0.5, 0.5], [0, 0, 0, 1.0]])
    m = np.asarray(matrix, np.float64)
    return remap @ m


#: cube faces (forward, up) in the usual order +x, -x, +y, -y, +z, -z
CUBE_FACES = (((1, 0, 0), (0, -1, 0)), ((-1, 0, 0), (0, -1, 0)), ((0, 1, 0), (0, 0, 1)),
              ((0, -1, 0), (0, 0, -1)), ((0, 0, 1), (0, -1, 0)), ((0, 0, -1), (0, -1, 0)))


def _pad_factor(size, pcf):
    """Scale of a fitted map's half-extent so that PAD_TEXELS + pcf/2 texels lie outside the
    fitted region on each side."""
    pad = PAD_TEXELS + (pcf - 1) / 2.0 + 1.0
    return size / max(size - 2.0 * pad, 1.0)


def fit_directional(direction: ArrayLike, points: ArrayLike, size: int,
                    pcf: int = DEFAULT_PCF) -> NDArray[np.float64]:
    """(4, 4) orthographic world-to-clip of a directional light travelling along `direction`
    that holds every point of `points` (N, 3), padded for the filter."""
    r, u, f = _basis(direction)
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    x, y, d = pts @ r, pts @ u, pts @ f
    k = _pad_factor(size, pcf)
    cx, hx = 0.5 * (x.max() + x.min()), 0.5 * (x.max() - x.min()) * k
    cy, hy = 0.5 * (y.max() + y.min()), 0.5 * (y.max() - y.min()) * k
    span = max(hx, hy, 1e-30)
    hx, hy = max(hx, 1e-6 * span), max(hy, 1e-6 * span)
    dpad = 1e-3 * max(d.max() - d.min(), 1e-6 * span)
    d0, d1 = d.min() - dpad, d.max() + dpad
    m = np.zeros((4, 4))
    m[0, :3], m[0, 3] = r / hx, -cx / hx
    m[1, :3], m[1, 3] = u / hy, -cy / hy
    m[2, :3], m[2, 3] = f / (d1 - d0), -d0 / (d1 - d0)
    m[3, 3] = 1.0
    return m


def _far(position, points, range_=None):
    dist = np.linalg.norm(np.asarray(points, np.float64).reshape(-1, 3) - position, axis=1)
    far = float(dist.max()) * 1.001
    if range_ is not None and np.isfinite(range_):
        far = min(far, float(range_))
    return max(far, 1e-30)


def fit_spot(position: ArrayLike, direction: ArrayLike, outer_angle: float, points: ArrayLike,
             size: int, pcf: int = DEFAULT_PCF,
             range_: Optional[float] = None) -> NDArray[np.float64]:
    """(4, 4) perspective world-to-clip of a spot light: its cone (outer half-angle in degrees)
    padded for the filter, far at the farthest point (or the range), near = far * NEAR_RATIO."""
    far = _far(position, points, range_)
    t = np.tan(np.radians(float(outer_angle))) * _pad_factor(size, pcf)
    fov = 2.0 * np.degrees(np.arctan(max(t, 1e-6)))
    return perspective(fov, 1.0, far * NEAR_RATIO, far) @ _view(position, direction, None)


def fit_point(position: ArrayLike, points: ArrayLike, size: int, pcf: int = DEFAULT_PCF,
              range_: Optional[float] = None) -> NDArray[np.float64]:
    """(6, 4, 4): the cube faces (CUBE_FACES order) of a point light, each a perspective map a
    little wider than 90 degrees (the filter's padding), near = far * NEAR_RATIO."""
    far = _far(position, points, range_)
    t = _pad_factor(size, pcf)
    fov = 2.0 * np.degrees(np.arctan(t))
    proj = perspective(fov, 1.0, far * NEAR_RATIO, far)
    return np.stack([proj @ _view(position, f, u) for f, u in CUBE_FACES])


def light_matrices(lights: Any, points: ArrayLike, size: int,
                   pcf: int = DEFAULT_PCF) -> list[NDArray[np.float64]]:
    """One (F, 4, 4) array per light of the set `lights` (point, spot or directional; told
    apart by their attributes: pyphongcl.lights imports this module), fitted to `points`."""
    out = []
    for k in range(len(lights)):
        if not hasattr(lights, "position"):   # directional
            out.append(fit_directional(lights.direction[k], points, size, pcf)[None])
        else:
            # an inverse-square light without a range (r = inf) fits like an unranged one
            rng = (None if lights.range is None or not np.isfinite(lights.range[k])
                   else lights.range[k])
            if hasattr(lights, "outer_angle"):   # spot
                out.append(fit_spot(lights.position[k], lights.direction[k],
                                    lights.outer_angle[k], points, size, pcf, rng)[None])
            else:
                out.append(fit_point(lights.position[k], points, size, pcf, rng))
    return out


# -- ray casting (the check of the maps; NumPy) ---------------------------------------------------
def ray_hits(origins: ArrayLike, directions: ArrayLike, triangles: ArrayLike, t_max: ArrayLike,
             chunk: int = 1 << 22, eps: float = 1e-12) -> NDArray[np.bool_]:
    """(R,) bool: does ray i (origin, direction, not necessarily unit) meet any triangle at a
    parameter t in (0, t_max[i])? Moller & Trumbore (1997), vectorised over rays x triangles in
    chunks of about `chunk` pairs; triangles whose box misses a chunk's rays' box are skipped."""
    o = np.asarray(origins, np.float64).reshape(-1, 3)
    d = np.asarray(directions, np.float64).reshape(-1, 3)
    tm = np.broadcast_to(np.asarray(t_max, np.float64), (len(o),))
    tri = np.asarray(triangles, np.float64).reshape(-1, 3, 3)
    v0 = tri[:, 0]
    e1, e2 = tri[:, 1] - v0, tri[:, 2] - v0
    tlo, thi = tri.min(axis=1), tri.max(axis=1)
    hit = np.zeros(len(o), bool)
    rays = max(1, chunk // max(len(tri), 1))
    rays = min(max(rays, 64), len(o)) if len(o) else 1
    for a in range(0, len(o), rays):
        oo, dd, tt = o[a:a + rays], d[a:a + rays], tm[a:a + rays]
        end = oo + dd * np.where(np.isfinite(tt), tt, 1e30)[:, None]
        lo, hi = np.minimum(oo, end).min(axis=0), np.maximum(oo, end).max(axis=0)
        near = np.all((thi >= lo) & (tlo <= hi), axis=1)
        idx = np.nonzero(near)[0]
        for b in range(0, len(idx), max(1, chunk // len(oo))):
            sel = idx[b:b + max(1, chunk // len(oo))]
            p = np.cross(dd[:, None, :], e2[None, sel])            # (r, t, 3)
            det = np.einsum("tc,rtc->rt", e1[sel], p)
            with np.errstate(divide="ignore", invalid="ignore"):
                inv = 1.0 / det
                s = oo[:, None, :] - v0[None, sel]
                u = np.einsum("rtc,rtc->rt", s, p) * inv
                qv = np.cross(s, e1[None, sel])
                v = np.einsum("rc,rtc->rt", dd, qv) * inv
                t = np.einsum("tc,rtc->rt", e2[sel], qv) * inv
            ok = ((np.abs(det) > eps) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
                  & (t < tt[:, None]))
            hit[a:a + rays] |= ok.any(axis=1)
    return hit


def ray_cast_visibility(triangles: ArrayLike, points: ArrayLike, normals: ArrayLike,
                        light: Any, index: int = 0,
                        offset: float = 1e-4) -> NDArray[np.float64]:
    """(P,) 1.0 where nothing of `triangles` lies between point i and light `index` of the set
    `light`, else 0.0: rays from points + offset * normals (offset in world units) toward the
    light (to its position for point and spot lights, along -direction for directional ones)."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    n = np.asarray(normals, np.float64).reshape(-1, 3)
    o = p + offset * n
    if not hasattr(light, "position"):   # directional
        d = np.broadcast_to(light.to_light[index], o.shape)
        tmax = np.full(len(o), np.inf)
    else:
        d = light.position[index] - o
        tmax = np.full(len(o), 1.0)   # parameter 1 is the light
    return np.where(ray_hits(o, d, triangles, tmax), 0.0, 1.0)
