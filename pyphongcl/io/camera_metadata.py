"""The viewer position of a G-buffer EXR from its header: pyphongcl's own
"pyphongcl:camera_position", else the EXR standard matrices worldToCamera and worldToNDC."""

from __future__ import annotations

import numpy as np


def _matrix(value, name, path):
    m = np.asarray(value, dtype=np.float64).reshape(-1)
    if m.size != 16 or not np.all(np.isfinite(m)):
        raise ValueError(f"{path}: header attribute {name}: expected 16 finite numbers, got "
                         f"{value!r}")
    return m.reshape(4, 4)


def _camera_from_world_to_camera(value, path):
    """Viewer position from a world-to-camera matrix. The EXR (Imath) convention is row
    vectors, p_cam = p_world * M, translation in the last row; a matrix with the translation in
    its last column (column vectors, M * p) is recognised too (its last row is 0 0 0 1)."""
    m = _matrix(value, "worldToCamera", path)
    try:
        inv = np.linalg.inv(m)
    except np.linalg.LinAlgError:
        raise ValueError(f"{path}: header attribute worldToCamera is singular; pass "
                         "camera_position=") from None
    column_vectors = (np.allclose(m[3], (0, 0, 0, 1)) and not np.allclose(m[:, 3], (0, 0, 0, 1)))
    h = inv[:, 3] if column_vectors else inv[3]
    if abs(h[3]) < 1e-12:
        raise ValueError(f"{path}: header attribute worldToCamera puts the camera at infinity; "
                         "pass camera_position=")
    return h[:3] / h[3]


def _camera_from_world_to_ndc(value, path):
    """Viewer position from a perspective world-to-NDC matrix (Imath row vectors): the camera
    centre is the point whose projected x, y and w are all 0."""
    m = _matrix(value, "worldToNDC", path)
    cols = m[:, [0, 1, 3]]  # p_h * M: x, y, w
    a, b = cols[:3].T, -cols[3]
    if abs(np.linalg.det(a)) < 1e-12 * max(1.0, float(np.abs(a).max()) ** 3):
        raise ValueError(f"{path}: header attribute worldToNDC has no camera centre "
                         "(orthographic projection?); pass camera_position=")
    return np.linalg.solve(a, b)


def _camera_from_metadata(exr, parts):
    path = exr.path
    value = exr.attribute("pyphongcl:camera_position", parts)
    if value is not None:
        cam = np.asarray(value, dtype=np.float64).reshape(-1)
        if cam.shape != (3,) or not np.all(np.isfinite(cam)):
            raise ValueError(f"{path}: header attribute pyphongcl:camera_position: expected 3 "
                             f"finite numbers, got {value!r}")
        return cam
    value = exr.attribute("worldToCamera", parts)
    if value is not None:
        return _camera_from_world_to_camera(value, path)
    value = exr.attribute("worldToNDC", parts)
    if value is not None:
        return _camera_from_world_to_ndc(value, path)
    raise ValueError(f"{path}: no viewer position: the file has no view pass (V.X/Y/Z) and no "
                     "camera in its header (pyphongcl:camera_position, worldToCamera, "
                     "worldToNDC); pass camera_position=(x, y, z)")
