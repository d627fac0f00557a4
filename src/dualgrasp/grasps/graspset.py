"""An immutable, array-backed set of parallel-jaw grasps in graspnetAPI's convention.

Row layout of the 17-column array (graspnetAPI ``GraspGroup.grasp_group_array``)::

    score, width, height, depth, R[0,0], R[0,1], ..., R[2,2], t_x, t_y, t_z, object_id

``R`` has columns (approach, closing, height); the fingertips reach ``depth`` beyond
``t`` along the approach. See docs/grasps.md.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from dualgrasp.errors import InputError

__all__ = ["GraspSet", "GRASPNET_COLUMNS", "load_graspnet_npy"]

log = logging.getLogger(__name__)

GRASPNET_COLUMNS = 17
#: Rotation columns must be orthonormal within this to be accepted from a file.
ORTHONORMAL_TOL = 1e-3


@dataclass(frozen=True)
class GraspSet:
    """N grasps; every attribute is an array with N rows.

    Attributes:
        scores: (N,) quality, higher is better.
        widths: (N,) opening between the fingers, metres.
        heights: (N,) finger thickness along the height axis, metres.
        depths: (N,) how far the fingertips reach beyond ``translations`` along the approach, metres.
        rotations: (N, 3, 3) columns (approach, closing, height), base frame.
        translations: (N, 3) grasp points, base frame.
        object_ids: (N,) int proposal id the grasp lies on (-1: unknown).
    """

    scores: np.ndarray
    widths: np.ndarray
    heights: np.ndarray
    depths: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    object_ids: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.scores)
        for name in ("widths", "heights", "depths", "rotations", "translations", "object_ids"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"GraspSet.{name} has {len(getattr(self, name))} rows, scores has {n}")
        for name in ("scores", "widths", "heights", "depths", "rotations", "translations", "object_ids"):
            arr = np.asarray(getattr(self, name))
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    # -- construction -------------------------------------------------------------------

    @classmethod
    def empty(cls) -> "GraspSet":
        return cls.from_array(np.zeros((0, GRASPNET_COLUMNS)))

    @classmethod
    def from_array(cls, array: np.ndarray) -> "GraspSet":
        """From an (N, 17) graspnet array (no validation; see :func:`load_graspnet_npy`)."""
        a = np.asarray(array, dtype=np.float64).reshape(-1, GRASPNET_COLUMNS)
        return cls(
            scores=a[:, 0].copy(),
            widths=a[:, 1].copy(),
            heights=a[:, 2].copy(),
            depths=a[:, 3].copy(),
            rotations=a[:, 4:13].reshape(-1, 3, 3).copy(),
            translations=a[:, 13:16].copy(),
            object_ids=np.rint(a[:, 16]).astype(np.int64),
        )

    @classmethod
    def concatenate(cls, sets: list["GraspSet"]) -> "GraspSet":
        sets = [s for s in sets if len(s)]
        if not sets:
            return cls.empty()
        return cls.from_array(np.concatenate([s.to_array() for s in sets]))

    def to_array(self) -> np.ndarray:
        """(N, 17) float64 graspnet array."""
        n = len(self)
        out = np.empty((n, GRASPNET_COLUMNS), dtype=np.float64)
        out[:, 0] = self.scores
        out[:, 1] = self.widths
        out[:, 2] = self.heights
        out[:, 3] = self.depths
        out[:, 4:13] = self.rotations.reshape(n, 9)
        out[:, 13:16] = self.translations
        out[:, 16] = self.object_ids
        return out

    def save_npy(self, path: str | Path) -> None:
        """Write the (N, 17) float64 graspnet array as ``.npy`` (graspnetAPI ``GraspGroup.from_npy`` reads it)."""
        np.save(Path(path), self.to_array())

    # -- views --------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.scores)

    def __getitem__(self, index) -> "GraspSet":
        """Select rows with an integer array, a boolean mask or a slice."""
        if isinstance(index, (int, np.integer)):
            index = [index]
        return GraspSet(self.scores[index], self.widths[index], self.heights[index], self.depths[index],
                        self.rotations[index], self.translations[index], self.object_ids[index])

    @property
    def approaches(self) -> np.ndarray:
        """(N, 3) approach directions (rotation column 0)."""
        return self.rotations[:, :, 0]

    @property
    def closings(self) -> np.ndarray:
        """(N, 3) closing directions (rotation column 1)."""
        return self.rotations[:, :, 1]

    @property
    def fingertip_centers(self) -> np.ndarray:
        """(N, 3) midpoint between the two fingertips: ``t + depth * approach``."""
        return self.translations + self.depths[:, None] * self.approaches

    def sorted(self) -> "GraspSet":
        """By decreasing score (stable)."""
        return self[np.argsort(-self.scores, kind="stable")]

    def top(self, n: int) -> "GraspSet":
        """The ``n`` best grasps."""
        return self.sorted()[:n]

    def for_object(self, object_id: int) -> "GraspSet":
        return self[self.object_ids == object_id]

    def transformed(self, T_new_old: np.ndarray) -> "GraspSet":
        """Grasps expressed in another frame: ``R' = R_T R``, ``t' = R_T t + p_T``."""
        T = np.asarray(T_new_old, dtype=float)
        R = T[:3, :3]
        return GraspSet(self.scores, self.widths, self.heights, self.depths,
                        np.einsum("ij,njk->nik", R, self.rotations), self.translations @ R.T + T[:3, 3],
                        self.object_ids)

    def nms(self, translation_thresh: float = 0.03, rotation_thresh_deg: float = 30.0) -> "GraspSet":
        """Greedy non-maximum suppression, best first.

        A grasp is suppressed by a better one whose grasp point is closer than
        ``translation_thresh`` metres and whose rotation differs by less than
        ``rotation_thresh_deg``. A parallel-jaw grasp turned 180 deg about its approach
        axis is the same grasp (the fingers swap), so that rotation counts as zero.
        """
        n = len(self)
        if n <= 1:
            return self
        order = np.argsort(-self.scores, kind="stable")
        R = self.rotations[order]
        t = self.translations[order]
        pairs = cKDTree(t).query_pairs(translation_thresh, output_type="ndarray")
        if len(pairs) == 0:
            return self[order]
        i, j = pairs[:, 0], pairs[:, 1]
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        rel = np.einsum("nji,njk->nik", R[lo], R[hi])  # R_lo^T R_hi
        trace = np.trace(rel, axis1=1, axis2=2)
        # The finger swap: R diag(1, -1, -1); its relative rotation has trace 2 R00 - trace.
        trace_flip = 2 * rel[:, 0, 0] - trace
        cos = np.clip((np.maximum(trace, trace_flip) - 1) / 2, -1.0, 1.0)
        close = cos > np.cos(np.radians(rotation_thresh_deg))
        lo, hi = lo[close], hi[close]
        # Greedy in score order: a grasp suppressed by a suppressed grasp survives.
        sort = np.argsort(lo, kind="stable")
        lo, hi = lo[sort], hi[sort]
        starts = np.searchsorted(lo, np.arange(n + 1))
        keep = np.ones(n, dtype=bool)
        for k in range(n):
            if keep[k] and starts[k] < starts[k + 1]:
                keep[hi[starts[k]:starts[k + 1]]] = False
        return self[order[keep]]


def _orthonormal_error(R: np.ndarray) -> np.ndarray:
    err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
    det = np.abs(np.linalg.det(R) - 1.0)
    return np.maximum(err, det)


def load_graspnet_npy(path: str | Path, *, T_base_frame: np.ndarray | None = None,
                      max_width: float | None = 0.08) -> GraspSet:
    """Read grasps in graspnet format from any generator (AnyGrasp, graspnet-baseline, ...).

    Args:
        path: ``.npy`` with an (N, 17) float array (graspnetAPI ``GraspGroup.save_npy``).
        T_base_frame: (4, 4) transform from the file's frame to the base frame; give
            ``T_base_cam`` for generators that output camera-frame grasps (AnyGrasp,
            Contact-GraspNet). Default: the file is already in the base frame.
        max_width: Grasps wider than this (the gripper's opening) are dropped with a
            warning; ``None`` keeps all.

    Raises:
        InputError: wrong shape or dtype, non-finite values, rotations that are not
            rotations (the message gives the first bad row).
    """
    from dualgrasp.io.images import check_file

    path = Path(path)
    check_file(path, "grasps", InputError)
    try:
        # Memory-mapped: a header that declares more rows than the file holds is an error here,
        # not an attempt to allocate them (MemoryError).
        arr = np.load(path, allow_pickle=False, mmap_mode="r")
    # Any failure to parse the file: a damaged header makes numpy's parser raise tokenize.TokenError,
    # SyntaxError, ... besides OSError / ValueError / EOFError.
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"cannot read .npy ({exc})", path=path, field="grasps") from exc
    if not isinstance(arr, np.ndarray):  # np.load opens an .npz archive whatever the file is called
        arr.close()
        raise InputError("expected an (N, 17) graspnet .npy array, got an .npz archive", path=path, field="grasps")
    if arr.ndim == 1 and arr.size == 0:
        arr = arr.reshape(0, GRASPNET_COLUMNS)
    if arr.ndim != 2 or arr.shape[1] != GRASPNET_COLUMNS or arr.dtype.kind not in "fiu":
        raise InputError(f"expected an (N, 17) numeric graspnet array, got shape {arr.shape} {arr.dtype}",
                         path=path, field="grasps")
    arr = np.array(arr, dtype=np.float64)  # a copy: the file is not kept open
    bad = ~np.all(np.isfinite(arr), axis=1)
    if np.any(bad):
        raise InputError(f"row {int(np.flatnonzero(bad)[0])} has NaN or infinity", path=path, field="grasps")
    ids = arr[:, 16]
    bad = (np.abs(ids - np.rint(ids)) > 1e-6) | (ids < -1) | (ids > np.iinfo(np.int32).max)
    if np.any(bad):
        row = int(np.flatnonzero(bad)[0])
        raise InputError(f"row {row}: column 16 (the object id) is {ids[row]:.6g}; expected a whole number, -1 for "
                         "unknown", path=path, field="grasps")
    grasps = GraspSet.from_array(arr)
    if len(grasps) == 0:
        log.warning("%s holds no grasps", path)
        return grasps
    err = _orthonormal_error(grasps.rotations)
    bad = ~(err <= ORTHONORMAL_TOL)  # NaN (overflow in det of huge entries) is bad too
    if np.any(bad):
        row = int(np.flatnonzero(bad)[0])
        raise InputError(f"row {row}: columns 4-12 are not a rotation matrix (orthonormality error "
                         f"{err[row]:.3g}; expected row-major R with columns approach, closing, height)",
                         path=path, field="grasps")
    if np.any(grasps.widths < 0) or np.any(grasps.depths < 0):
        row = int(np.flatnonzero((grasps.widths < 0) | (grasps.depths < 0))[0])
        raise InputError(f"row {row}: negative width or depth", path=path, field="grasps")
    if max_width is not None:
        wide = grasps.widths > max_width + 1e-9
        if np.any(wide):
            log.warning("%s: dropped %d of %d grasps wider than the gripper's %.3f m", path, int(wide.sum()),
                        len(grasps), max_width)
            grasps = grasps[~wide]
    if T_base_frame is not None:
        from dualgrasp.geometry.transforms import is_rigid

        if not is_rigid(T_base_frame, 1e-3):
            raise InputError("the frame transform is not rigid", field="grasp frame transform")
        grasps = grasps.transformed(T_base_frame)
    return grasps
