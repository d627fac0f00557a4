"""Point-cloud primitives on plain numpy arrays: voxel grids, normals, neighbours."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["VoxelGrid", "voxel_downsample", "estimate_normals", "orient_normals_towards"]


@dataclass(frozen=True)
class VoxelGrid:
    """Result of :func:`voxel_downsample`.

    Attributes:
        points: (M, 3) mean position of the points in each occupied voxel.
        first: (M,) index into the input of one member of each voxel (the first in input order).
        inverse: (N,) voxel index of each input point.
        counts: (M,) number of input points per voxel.
    """

    points: np.ndarray
    first: np.ndarray
    inverse: np.ndarray
    counts: np.ndarray

    def mean(self, values: np.ndarray) -> np.ndarray:
        """Per-voxel mean of per-point ``values`` (N, C) -> (M, C) float."""
        m = len(self.counts)
        out = np.empty((m, values.shape[1]), dtype=np.float64)
        for c in range(values.shape[1]):
            out[:, c] = np.bincount(self.inverse, weights=values[:, c], minlength=m)
        return out / self.counts[:, None]


def voxel_downsample(points: np.ndarray, voxel_size: float) -> VoxelGrid:
    """Average the points (N, 3) falling in each cubic voxel of edge ``voxel_size`` metres.

    Deterministic for a given input. ``first`` is one member of each voxel (which one
    depends on the sort, not on input order).
    """
    if voxel_size <= 0:
        raise ValueError("voxel_size must be positive")
    n = len(points)
    if n == 0:
        e = np.zeros(0, dtype=np.int64)
        return VoxelGrid(np.zeros((0, 3)), e, e, e)
    idx = np.floor(points / voxel_size).astype(np.int64)
    idx -= idx.min(axis=0)
    dims = idx.max(axis=0) + 1
    # One scalar key per voxel; an unstable argsort of scalars is several times faster
    # than np.unique (which sorts stably to honour return_index).
    key = (idx[:, 0] * dims[1] + idx[:, 1]) * dims[2] + idx[:, 2]
    order = np.argsort(key)
    sorted_key = key[order]
    starts = np.empty(n, dtype=bool)
    starts[0] = True
    np.not_equal(sorted_key[1:], sorted_key[:-1], out=starts[1:])
    group = np.cumsum(starts) - 1
    inverse = np.empty(n, dtype=np.int64)
    inverse[order] = group
    first = order[starts]
    start_pos = np.flatnonzero(starts)
    counts = np.diff(np.append(start_pos, n))
    m = len(first)
    mean = np.empty((m, 3), dtype=np.float64)
    for c in range(3):
        mean[:, c] = np.bincount(inverse, weights=points[:, c], minlength=m)
    mean /= counts[:, None]
    return VoxelGrid(points=mean, first=first, inverse=inverse, counts=counts)


def estimate_normals(
    points: np.ndarray,
    *,
    k: int = 16,
    tree: cKDTree | None = None,
    query: np.ndarray | None = None,
    workers: int = -1,
) -> np.ndarray:
    """Unit normals from PCA of the ``k`` nearest neighbours (sign arbitrary).

    Args:
        points: (N, 3) cloud.
        k: Neighbours per normal (including the point itself).
        tree: A ``cKDTree`` of ``points``, to reuse one already built.
        query: Bool mask or index of the points that need a normal (default: all).

    Returns:
        (Q, 3) float32 normals of the queried points: the eigenvector of the smallest
        eigenvalue of the neighbourhood covariance; zero where the neighbourhood is degenerate.
    """
    q = points if query is None else points[query]
    n = len(q)
    if n == 0:
        return np.zeros((0, 3), dtype=np.float32)
    k = int(min(k, len(points)))
    if k < 3:
        return np.zeros((n, 3), dtype=np.float32)
    tree = tree if tree is not None else cKDTree(points)
    _, nbr = tree.query(q, k=k, workers=workers)
    nb = points[nbr].astype(np.float64)  # (N, k, 3)
    nb -= nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    w, v = np.linalg.eigh(cov)
    normals = v[:, :, 0]
    degenerate = w[:, 1] <= 1e-12
    normals[degenerate] = 0.0
    return normals.astype(np.float32)


def orient_normals_towards(points: np.ndarray, normals: np.ndarray, viewpoints: np.ndarray) -> np.ndarray:
    """Flip normals (N, 3) so each points towards its viewpoint (N, 3) or a common one (3,)."""
    to_view = np.asarray(viewpoints) - points
    flip = np.einsum("ij,ij->i", normals, np.broadcast_to(to_view, points.shape)) < 0
    out = normals.copy()
    out[flip] *= -1
    return out
