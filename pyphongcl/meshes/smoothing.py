"""Smooth corner normals for meshes that store none: the crease-angle rule (Blender's auto
smooth, three.js's toCreasedNormals), in NumPy alone.

The rule: the normal at a corner of face f is the corner-angle-weighted sum of the unit face
normals of every face g that shares the corner's position and whose normal is within
`angle` degrees of f's (n_f . n_g >= cos(angle)), normalised. Faces meeting at a sharper edge
keep it (a cube at 30 degrees stays a cube); a finely tessellated curved surface shades
smooth (an icosphere's corners get the sphere's normal to within its tessellation).
Corners are matched by position, not by vertex index, so files that repeat a vertex per face
(STL, OBJ faces with their own texture coordinates) are smoothed too. Weighting by the
corner angle (Thürmer and Wüthrich 1998, "Computing vertex normals from polygonal facets")
makes the result independent of how a flat region is triangulated. Zero-area faces add
nothing and get a zero normal here (the caller puts the face normal there).

trimesh's own `vertex_normals` are not used: they import scipy (a ModuleNotFoundError
traceback where it is missing) and ignore creases.
"""

from __future__ import annotations

import numpy as np

#: the crease angle of load_scene (degrees): Blender's auto smooth default
DEFAULT_SMOOTH_ANGLE = 30.0

# corner pairs handled per batch: bounds the memory of a vertex shared by very many faces
_PAIR_BATCH = 1 << 22


def _unit_rows(v):
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    ok = np.isfinite(length) & (length > 0.0)
    return np.where(ok, v / np.where(ok, length, 1.0), 0.0), ok[..., 0]


def _corner_angles(corners):
    """(F, 3) interior angle of each triangle at each corner (0 for degenerate ones)."""
    out = np.zeros(corners.shape[:2])
    for k in range(3):
        a, _ = _unit_rows(corners[:, (k + 1) % 3] - corners[:, k])
        b, _ = _unit_rows(corners[:, (k + 2) % 3] - corners[:, k])
        out[:, k] = np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0))
    return out


def _group_by_position(points):
    """(order, counts): the corner indices sorted so that equal positions are adjacent, and
    the size of each run of equal positions in that order (a lexsort: np.unique(axis=0) is
    several times slower)."""
    pts = points + 0.0   # -0.0 becomes 0.0: both spellings of a coordinate are one position
    order = np.lexsort((pts[:, 2], pts[:, 1], pts[:, 0]))
    ordered = pts[order]
    new = np.concatenate([[True], np.any(ordered[1:] != ordered[:-1], axis=1)])
    starts = np.flatnonzero(new)
    counts = np.diff(np.append(starts, len(pts)))
    return order, counts


def check_smooth_angle(angle):
    """`angle` (degrees) as a float in [0, 180], or None (no smoothing); a ValueError or
    TypeError naming smooth_angle otherwise."""
    if angle is None:
        return None
    if isinstance(angle, bool) or not isinstance(angle, (int, float, np.integer, np.floating)):
        raise TypeError(f"smooth_angle: expected a number of degrees or None, got "
                        f"{type(angle).__name__}")
    angle = float(angle)
    if not 0.0 <= angle <= 180.0:
        raise ValueError(f"smooth_angle: expected degrees in [0, 180] (or None: flat), got "
                         f"{angle}")
    return angle


def crease_normals(corners, angle=DEFAULT_SMOOTH_ANGLE):
    """(F, 3, 3) unit corner normals of triangles `corners` (F, 3, 3) by the crease-angle
    rule of the module docstring; zero rows where a face is degenerate."""
    corners = np.asarray(corners, np.float64)
    n_faces = corners.shape[0]
    face, face_ok = _unit_rows(np.cross(corners[:, 1] - corners[:, 0],
                                        corners[:, 2] - corners[:, 0]))
    weight = np.where(face_ok[:, None], _corner_angles(corners), 0.0).reshape(-1)
    order, counts = _group_by_position(corners.reshape(-1, 3))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    cos_limit = np.cos(np.radians(angle)) - 1e-12   # equal normals always smooth together
    acc = np.zeros((3 * n_faces, 3))

    # every ordered pair (i, j) of corners at one position, in batches of whole positions
    cum_pairs = np.cumsum(counts.astype(np.int64) ** 2)
    cuts = np.searchsorted(cum_pairs, np.arange(_PAIR_BATCH, cum_pairs[-1], _PAIR_BATCH)) + 1
    edges = np.unique(np.concatenate([[0], np.minimum(cuts, len(counts)), [len(counts)]]))
    for lo, hi in zip(edges[:-1], edges[1:]):
        c, s = counts[lo:hi], starts[lo:hi]
        per_corner = np.repeat(c, c)     # each sorted corner's group size
        rows = np.repeat(np.arange(s[0], s[-1] + c[-1]), per_corner)
        first = np.repeat(np.repeat(s, c), per_corner)
        offset = np.arange(len(rows)) - np.repeat(np.cumsum(per_corner) - per_corner,
                                                  per_corner)
        i, j = order[rows], order[first + offset]
        fi, fj = i // 3, j // 3
        near = np.sum(face[fi] * face[fj], axis=-1) >= cos_limit
        i, fj, w = i[near], fj[near], weight[j[near]]
        for axis in range(3):
            acc[:, axis] += np.bincount(i, weights=w * face[fj, axis], minlength=3 * n_faces)
    out, _ = _unit_rows(acc)
    out[~np.repeat(face_ok, 3)] = 0.0
    return out.reshape(n_faces, 3, 3)
