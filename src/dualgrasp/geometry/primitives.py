"""Exact geometric primitives: signed distance, surface normals and ray casting.

Used wherever the truth must be exact: rendering synthetic depth in tests, the
simulator's part shapes, and scoring which part a grasp touches. Every shape has
a pose ``T_base_shape`` (4, 4) and is defined in its local frame:

- :class:`Box`: centred at the origin, ``size`` = full side lengths (x, y, z).
- :class:`Sphere`: centred at the origin, ``radius``.
- :class:`Cylinder`: axis along local z, centred at the origin, ``radius`` and full ``height``.
- :class:`Plane`: the local plane z = 0, normal +z, infinite; "inside" is z < 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dualgrasp.geometry.transforms import apply, invert

__all__ = ["Shape", "Box", "Sphere", "Cylinder", "Plane", "raycast_depth", "scene_sdf", "sample_surface"]

_EPS = 1e-12


def _identity() -> np.ndarray:
    return np.eye(4)


@dataclass(frozen=True)
class Shape:
    """Base class: pose handling shared by all primitives."""

    T_base_shape: np.ndarray = field(default_factory=_identity)

    def _local(self, points: np.ndarray) -> np.ndarray:
        return apply(invert(self.T_base_shape), np.asarray(points, dtype=float))

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (N,) of base-frame points (N, 3): negative inside, metres."""
        return self._sdf_local(self._local(points))

    def normal(self, points: np.ndarray) -> np.ndarray:
        """Outward unit normals (N, 3), base frame, of the surface point nearest to each point."""
        p = self._local(points)
        h = 1e-5
        g = np.stack([self._sdf_local(p + h * e) - self._sdf_local(p - h * e) for e in np.eye(3)], axis=-1)
        g /= np.maximum(np.linalg.norm(g, axis=-1, keepdims=True), _EPS)
        return g @ self.T_base_shape[:3, :3].T

    def raycast(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Ray parameter t (N,) of the first hit of rays ``o + t d`` with t > 0, inf if none."""
        Ti = invert(self.T_base_shape)
        o = apply(Ti, np.asarray(origins, dtype=float))
        d = np.asarray(dirs, dtype=float) @ Ti[:3, :3].T
        return self._raycast_local(o, d)

    def _sdf_local(self, p: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _raycast_local(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


@dataclass(frozen=True)
class Box(Shape):
    size: np.ndarray = field(default_factory=lambda: np.ones(3))

    def _sdf_local(self, p):
        q = np.abs(p) - np.asarray(self.size) / 2
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        inside = np.minimum(q.max(axis=-1), 0.0)
        return outside + inside

    def _raycast_local(self, o, d):
        half = np.asarray(self.size) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / np.where(np.abs(d) < _EPS, _EPS, d)
            t1 = (-half - o) * inv
            t2 = (half - o) * inv
        tmin = np.minimum(t1, t2).max(axis=-1)
        tmax = np.maximum(t1, t2).min(axis=-1)
        hit = (tmax >= np.maximum(tmin, 0.0))
        t = np.where(tmin > 0, tmin, tmax)
        return np.where(hit & (t > 0), t, np.inf)


@dataclass(frozen=True)
class Sphere(Shape):
    radius: float = 0.05

    def _sdf_local(self, p):
        return np.linalg.norm(p, axis=-1) - self.radius

    def _raycast_local(self, o, d):
        a = np.einsum("ij,ij->i", d, d)
        b = 2 * np.einsum("ij,ij->i", o, d)
        c = np.einsum("ij,ij->i", o, o) - self.radius**2
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        t0 = (-b - sq) / (2 * a)
        t1 = (-b + sq) / (2 * a)
        t = np.where(t0 > 0, t0, t1)
        return np.where((disc >= 0) & (t > 0), t, np.inf)


@dataclass(frozen=True)
class Cylinder(Shape):
    radius: float = 0.03
    height: float = 0.1

    def _sdf_local(self, p):
        dr = np.linalg.norm(p[..., :2], axis=-1) - self.radius
        dz = np.abs(p[..., 2]) - self.height / 2
        q = np.stack([dr, dz], axis=-1)
        return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)

    def _raycast_local(self, o, d):
        hz = self.height / 2
        best = np.full(len(o), np.inf)
        # Side: |o_xy + t d_xy| = r with |z| <= hz.
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2 * (o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1])
        c = o[:, 0] ** 2 + o[:, 1] ** 2 - self.radius**2
        disc = b * b - 4 * a * c
        ok = (disc >= 0) & (a > _EPS)
        sq = np.sqrt(np.maximum(disc, 0.0))
        for sign in (-1.0, 1.0):
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (-b + sign * sq) / (2 * np.where(a > _EPS, a, 1.0))
            z = o[:, 2] + t * d[:, 2]
            good = ok & (t > 0) & (np.abs(z) <= hz)
            best = np.where(good & (t < best), t, best)
        # Caps.
        for zc in (-hz, hz):
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (zc - o[:, 2]) / np.where(np.abs(d[:, 2]) < _EPS, np.nan, d[:, 2])
            xy = o[:, :2] + t[:, None] * d[:, :2]
            good = np.isfinite(t) & (t > 0) & (np.einsum("ij,ij->i", xy, xy) <= self.radius**2)
            best = np.where(good & (t < best), t, best)
        return best


@dataclass(frozen=True)
class Plane(Shape):
    def _sdf_local(self, p):
        return p[..., 2]

    def _raycast_local(self, o, d):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -o[:, 2] / np.where(np.abs(d[:, 2]) < _EPS, np.nan, d[:, 2])
        return np.where(np.isfinite(t) & (t > 0), t, np.inf)


def scene_sdf(shapes: list[Shape], points: np.ndarray) -> np.ndarray:
    """Signed distance (N,) of points to the union of ``shapes``."""
    return np.min(np.stack([s.sdf(points) for s in shapes]), axis=0)


def raycast_depth(shapes: list[Shape], K: np.ndarray, T_base_cam: np.ndarray, width: int, height: int,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Render an exact depth image of the shapes from a pinhole camera.

    Returns:
        depth (H, W) float32 metres along the optical axis (0 where no shape is hit),
        and the index (H, W) int of the shape seen at each pixel (-1 for none).
    """
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    # Rays with unit z in the camera frame: the ray parameter is the depth itself.
    d_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1).reshape(-1, 3)
    d = d_cam @ T_base_cam[:3, :3].T
    o = np.broadcast_to(T_base_cam[:3, 3], d.shape)
    ts = np.stack([s.raycast(o, d) for s in shapes])  # (S, N)
    idx = np.argmin(ts, axis=0)
    t = ts[idx, np.arange(ts.shape[1])]
    hit = np.isfinite(t)
    depth = np.where(hit, t, 0.0).reshape(height, width).astype(np.float32)
    label = np.where(hit, idx, -1).reshape(height, width)
    return depth, label


def _grid(a: float, b: float, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centred grid over [-a/2, a/2] x [-b/2, b/2] with about ``spacing`` between points."""
    na, nb = max(1, int(np.ceil(a / spacing))), max(1, int(np.ceil(b / spacing)))
    u = (np.arange(na) + 0.5) / na * a - a / 2
    v = (np.arange(nb) + 0.5) / nb * b - b / 2
    uu, vv = np.meshgrid(u, v, indexing="ij")
    return uu.ravel(), vv.ravel()


def sample_surface(shape: Shape, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) about ``spacing`` apart on the surface of a closed shape, and their
    outward normals (N, 3), base frame. Deterministic."""
    if isinstance(shape, Box):
        sx, sy, sz = np.asarray(shape.size, dtype=float)
        pts, nrm = [], []
        for axis, (a, b), half in ((0, (sy, sz), sx / 2), (1, (sx, sz), sy / 2), (2, (sx, sy), sz / 2)):
            u, v = _grid(a, b, spacing)
            others = [k for k in range(3) if k != axis]
            for sign in (-1.0, 1.0):
                p = np.zeros((len(u), 3))
                p[:, others[0]], p[:, others[1]], p[:, axis] = u, v, sign * half
                n = np.zeros_like(p)
                n[:, axis] = sign
                pts.append(p)
                nrm.append(n)
        p, n = np.concatenate(pts), np.concatenate(nrm)
    elif isinstance(shape, Sphere):
        count = max(8, int(4 * np.pi * shape.radius**2 / spacing**2))
        k = np.arange(count) + 0.5
        phi = np.arccos(1 - 2 * k / count)
        th = np.pi * (1 + 5**0.5) * k
        n = np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], axis=1)
        p = n * shape.radius
    elif isinstance(shape, Cylinder):
        r, h = shape.radius, shape.height
        na = max(8, int(np.ceil(2 * np.pi * r / spacing)))
        nz = max(1, int(np.ceil(h / spacing)))
        ang = (np.arange(na) + 0.5) / na * 2 * np.pi
        z = (np.arange(nz) + 0.5) / nz * h - h / 2
        aa, zz = np.meshgrid(ang, z, indexing="ij")
        side_n = np.stack([np.cos(aa.ravel()), np.sin(aa.ravel()), np.zeros(aa.size)], axis=1)
        side_p = side_n * r
        side_p[:, 2] = zz.ravel()
        u, v = _grid(2 * r, 2 * r, spacing)
        disc = (u**2 + v**2) <= r**2
        u, v = u[disc], v[disc]
        caps_p, caps_n = [], []
        for sign in (-1.0, 1.0):
            caps_p.append(np.stack([u, v, np.full(len(u), sign * h / 2)], axis=1))
            caps_n.append(np.tile([0.0, 0.0, sign], (len(u), 1)))
        p = np.concatenate([side_p] + caps_p)
        n = np.concatenate([side_n] + caps_n)
    else:
        raise TypeError(f"cannot sample the surface of {type(shape).__name__}")
    R, t = shape.T_base_shape[:3, :3], shape.T_base_shape[:3, 3]
    return p @ R.T + t, n @ R.T
