"""Point-cloud primitives on plain numpy arrays: voxel grids, normals, neighbours."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from scipy import sparse

__all__ = ["VoxelGrid", "voxel_downsample", "voxel_average", "grid_normals", "orient_normals_towards",
           "radius_components", "cell_components"]


@dataclass(frozen=True)
class VoxelGrid:
    """Result of :func:`voxel_downsample`.

    Attributes:
        points: (M, 3) mean position of the points in each occupied voxel.
        first: (M,) index into the input of one member of each voxel.
        inverse: (N,) voxel index of each input point.
        counts: (M,) number of input points per voxel.
        keys: (M,) sorted scalar cell key of each voxel (see :meth:`neighbours`).
        dims: (3,) grid size in cells the keys are computed in.
    """

    points: np.ndarray
    first: np.ndarray
    inverse: np.ndarray
    counts: np.ndarray
    keys: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    dims: np.ndarray = field(default_factory=lambda: np.ones(3, dtype=np.int64))

    @cached_property
    def _membership(self) -> sparse.csc_matrix:
        # (M, N) with a single 1 per column: summing the members of every voxel is one
        # sparse product, several times faster than one bincount per channel.
        n = len(self.inverse)
        index_type = np.int32 if n < 2**31 else np.int64  # scipy's own index type: no conversion copy
        return sparse.csc_matrix((np.ones(n, dtype=np.float32), self.inverse.astype(index_type, copy=False),
                                  np.arange(n + 1, dtype=index_type)), shape=(len(self.counts), n))

    def mean(self, values: np.ndarray) -> np.ndarray:
        """Per-voxel mean of per-point ``values`` (N, C) -> (M, C) float32."""
        values = np.asarray(values)
        if values.dtype != np.float32:
            values = values.astype(np.float32)
        return (self._membership @ values) / self.counts[:, None].astype(np.float32)

    def neighbours(self, voxels: np.ndarray) -> np.ndarray:
        """(Q, 27) indices of the occupied voxels in the 3x3x3 block around each voxel, -1 if empty."""
        key = self.keys[voxels]
        d1, d2 = self.dims[1], self.dims[2]
        cz = key % d2
        cy = (key // d2) % d1
        cx = key // (d1 * d2)
        off = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)])
        nx, ny, nz = cx[:, None] + off[:, 0], cy[:, None] + off[:, 1], cz[:, None] + off[:, 2]
        inside = (nx >= 0) & (nx < self.dims[0]) & (ny >= 0) & (ny < d1) & (nz >= 0) & (nz < d2)
        nkey = (nx * d1 + ny) * d2 + nz
        pos = np.clip(np.searchsorted(self.keys, nkey), 0, len(self.keys) - 1)
        found = inside & (self.keys[pos] == nkey)
        return np.where(found, pos, -1)


def voxel_downsample(points: np.ndarray, voxel_size: float, *, bounds: tuple[np.ndarray, np.ndarray] | None = None
                     ) -> VoxelGrid:
    """Average the points (N, 3) falling in each cubic voxel of edge ``voxel_size`` metres.

    Voxels are cells of the grid anchored at the origin of the frame (so two clouds
    voxelised separately share cell boundaries). ``first`` is one member of each voxel,
    deterministic for a given input.

    Args:
        points: (N, 3) points.
        voxel_size: Cell edge, metres.
        bounds: Optional ``(min, max)`` corners known to contain all points (a workspace),
            which saves two passes over the data.
    """
    grid = _voxel_cells(points, voxel_size, bounds)
    if len(points) == 0:
        return grid
    return replace(grid, points=grid.mean(points).astype(np.float64))


def voxel_average(block: np.ndarray, voxel_size: float, *, bounds: tuple[np.ndarray, np.ndarray] | None = None
                  ) -> tuple[VoxelGrid, np.ndarray]:
    """:func:`voxel_downsample` of ``block[:, :3]`` and the per-voxel mean of the other columns.

    One sparse product averages every column at once (the voxel membership is read once
    rather than once per attribute); each column's mean is the same as a separate
    :meth:`VoxelGrid.mean` of it.

    Args:
        block: (N, 3 + C) float32: positions, then C per-point values.
        voxel_size: Cell edge, metres.
        bounds: As in :func:`voxel_downsample`.

    Returns:
        ``(grid, means)``: the grid (``points`` (M, 3) float64) and (M, C) float32 means.
    """
    grid = _voxel_cells(block[:, :3], voxel_size, bounds)
    if len(block) == 0:
        return grid, np.zeros((0, block.shape[1] - 3), dtype=np.float32)
    means = grid.mean(block)
    return replace(grid, points=means[:, :3].astype(np.float64)), means[:, 3:]


def _voxel_cells(points: np.ndarray, voxel_size: float, bounds: tuple[np.ndarray, np.ndarray] | None) -> VoxelGrid:
    """The voxel of every point (N, 3): a :class:`VoxelGrid` whose ``points`` is still (0, 3)."""
    if voxel_size <= 0:
        raise ValueError("voxel_size must be positive")
    n = len(points)
    if n == 0:
        e = np.zeros(0, dtype=np.int64)
        return VoxelGrid(np.zeros((0, 3)), e, e, e)
    inv = 1.0 / voxel_size
    if bounds is None:
        lo_cell = np.floor(points.min(axis=0) * inv).astype(np.int64)
        hi_cell = np.floor(points.max(axis=0) * inv).astype(np.int64)
    else:
        lo_cell = np.floor(np.asarray(bounds[0]) * inv).astype(np.int64)
        hi_cell = np.floor(np.asarray(bounds[1]) * inv).astype(np.int64)
    dims = hi_cell - lo_cell + 1
    cells = int(np.prod(dims))
    itype = np.int32 if dims.max() < 2**31 else np.int64
    # One column at a time: long 1-D loops with scalar bounds, where clipping an (N, 3) array
    # against a (3,) one runs numpy's inner loop three elements at a time (2x slower).
    # Shift to the grid's corner first: the values are then >= 0 (up to rounding), where
    # truncation is floor, which saves a pass.
    key = np.zeros(n, dtype=np.int64)
    scale = np.float32(inv)
    for c in range(3):
        x = points[:, c] * scale
        x -= np.float32(lo_cell[c])
        cell = x.astype(itype)
        np.clip(cell, 0, dims[c] - 1, out=cell)  # float32 rounding at the box faces
        key *= dims[c]
        key += cell
    if cells <= 16_000_000:
        # Dense path: a pass over a byte per cell instead of a sort. Scattering flags and a
        # lookup written only at the occupied cells is several times cheaper than counting
        # into (and prefix-summing) an int64 per cell: ~35k of 1.2M cells are occupied here.
        occupied = np.zeros(cells, dtype=bool)
        occupied[key] = True
        keys = np.flatnonzero(occupied)
        lut = np.empty(cells, dtype=np.int32 if cells < 2**31 else np.int64)  # read only where written
        lut[keys] = np.arange(len(keys), dtype=lut.dtype)
        inverse = lut.take(key)
        counts = np.bincount(inverse, minlength=len(keys))
        first = np.empty(len(keys), dtype=np.int64)
        first[inverse[::-1]] = np.arange(n - 1, -1, -1)  # last write wins: the first member
    else:
        order = np.argsort(key)
        sorted_key = key[order]
        starts = np.empty(n, dtype=bool)
        starts[0] = True
        np.not_equal(sorted_key[1:], sorted_key[:-1], out=starts[1:])
        inverse = np.empty(n, dtype=np.int64)
        inverse[order] = np.cumsum(starts) - 1
        first = order[starts]
        counts = np.diff(np.append(np.flatnonzero(starts), n))
        keys = sorted_key[starts]
    return VoxelGrid(points=np.zeros((0, 3)), first=first, inverse=inverse, counts=counts, keys=keys, dims=dims)


def grid_normals(grid: VoxelGrid, voxels: np.ndarray) -> np.ndarray:
    """PCA normals (Q, 3) of voxels from the occupied voxels of their 3x3x3 block (sign arbitrary).

    No k-d tree: the neighbourhood is the 26 adjacent cells, looked up in the grid's sorted
    keys. Zero where fewer than 3 neighbours exist.
    """
    voxels = np.asarray(voxels)
    if voxels.dtype == bool:
        voxels = np.flatnonzero(voxels)
    if len(voxels) == 0:
        return np.zeros((0, 3), dtype=np.float32)
    nb = grid.neighbours(voxels)
    present = nb >= 0
    pts = grid.points[np.where(present, nb, 0)]  # (Q, 27, 3)
    w = present.astype(np.float64)[..., None]
    cnt = w.sum(axis=1)
    mean = (pts * w).sum(axis=1) / cnt
    d = (pts - mean[:, None]) * w
    cov = np.einsum("qki,qkj->qij", d, d)
    evals, evecs = np.linalg.eigh(cov)
    normals = evecs[:, :, 0]
    normals[(cnt[:, 0] < 3) | (evals[:, 1] <= 1e-12)] = 0.0
    return normals.astype(np.float32)


def orient_normals_towards(points: np.ndarray, normals: np.ndarray, viewpoints: np.ndarray) -> np.ndarray:
    """Flip normals (N, 3) so each points towards its viewpoint (N, 3) or a common one (3,)."""
    to_view = np.asarray(viewpoints) - points
    flip = np.einsum("ij,ij->i", normals, np.broadcast_to(to_view, points.shape)) < 0
    out = normals.copy()
    out[flip] *= -1
    return out


def radius_components(points: np.ndarray, radius: float) -> np.ndarray:
    """(N,) connected-component label of each point (N, 3), two points joined when at most
    ``radius`` apart (exact: a k-d tree's pairs, then scipy's graph components)."""
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(points)
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    graph = sparse.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def cell_components(cells: np.ndarray) -> np.ndarray:
    """(N,) connected-component label of each integer grid cell (N, 3), cells joined when they
    touch by a face, an edge or a corner (26-connectivity); repeated cells share a label.

    Labels are numbered in the C (raster) order of each component's first cell, as
    ``scipy.ndimage.label`` numbers them (minus one), but the work is proportional to the
    occupied cells, not the grid's volume, and it needs no ``scipy.ndimage`` (whose import
    costs the command line a tenth of a second).
    """
    from scipy.sparse.csgraph import connected_components

    cells = np.asarray(cells, dtype=np.int64)
    if len(cells) == 0:
        return np.zeros(0, dtype=np.int64)
    cells = cells - cells.min(axis=0) + 1  # a one-cell margin: neighbour keys never wrap
    dims = cells.max(axis=0) + 2
    strides = np.array([dims[1] * dims[2], dims[2], 1], dtype=np.int64)
    keys, inverse = np.unique(cells @ strides, return_inverse=True)  # sorted: raster order
    m = len(keys)
    # Half of the 26 offsets (the other half are their negatives: the graph is undirected).
    offsets = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                        if (i, j, k) > (0, 0, 0)], dtype=np.int64) @ strides
    rows, cols = [], []
    for off in offsets:
        at = np.searchsorted(keys, keys + off)
        hit = np.flatnonzero(at < m)
        hit = hit[keys[at[hit]] == keys[hit] + off]
        rows.append(hit)
        cols.append(at[hit])
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    graph = sparse.coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(m, m))
    return connected_components(graph, directed=False)[1][inverse.reshape(-1)]
