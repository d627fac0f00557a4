"""Rigid transforms as 4x4 homogeneous matrices.

Naming follows pytransform3d: ``T_base_cam`` maps points expressed in the camera
frame to the base frame, ``p_base = T_base_cam @ p_cam``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "rigidity_error",
    "is_rigid",
    "invert",
    "apply",
    "make_transform",
    "rotation_angle",
]


def rigidity_error(T: np.ndarray) -> float:
    """How far ``T`` is from a proper rigid transform (0 for an exact one).

    The maximum of ``|R^T R - I|``, ``|det R - 1|`` and ``|last row - [0 0 0 1]|``.
    """
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return float("inf")
    R = T[:3, :3]
    with np.errstate(over="ignore", invalid="ignore"):  # huge entries: an infinite error, no warning
        orth = np.abs(R.T @ R - np.eye(3)).max()
        det = abs(np.linalg.det(R) - 1.0)
    if not (np.isfinite(orth) and np.isfinite(det)):
        return float("inf")
    row = np.abs(T[3] - np.array([0.0, 0.0, 0.0, 1.0])).max()
    return float(max(orth, det, row))


def is_rigid(T: np.ndarray, tol: float = 1e-4) -> bool:
    """True if ``T`` is a 4x4 rigid transform (orthonormal, det +1) within ``tol``."""
    return rigidity_error(T) <= tol


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform, (4, 4) -> (4, 4), without a general matrix inverse."""
    T = np.asarray(T, dtype=float)
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) transform to points of shape (..., 3)."""
    T = np.asarray(T)
    return points @ T[:3, :3].T + T[:3, 3]


def make_transform(R: np.ndarray | None = None, t: np.ndarray | None = None) -> np.ndarray:
    """Build a (4, 4) transform from a (3, 3) rotation and a (3,) translation."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def rotation_angle(R: np.ndarray) -> float:
    """Rotation angle in radians of a (3, 3) rotation matrix."""
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))
