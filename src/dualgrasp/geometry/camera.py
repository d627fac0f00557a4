"""The pinhole camera model (OpenCV convention: x right, y down, z forward).

Pixels are 0-based ``(u, v)`` with ``u`` the column; a pixel centre sits at integer
coordinates, so ``x = (u - cx) * z / fx`` and ``y = (v - cy) * z / fy``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PinholeCamera", "look_at", "intrinsics_from_fov"]


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics of one camera.

    Attributes:
        K: (3, 3) intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``.
        width: Image width in pixels.
        height: Image height in pixels.
    """

    K: np.ndarray
    width: int
    height: int

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    def pixel_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-pixel ``(x/z, y/z)`` of the viewing ray, each of shape (H, W), float32."""
        u = (np.arange(self.width, dtype=np.float32) - np.float32(self.cx)) / np.float32(self.fx)
        v = (np.arange(self.height, dtype=np.float32) - np.float32(self.cy)) / np.float32(self.fy)
        return np.broadcast_to(u[None, :], (self.height, self.width)), np.broadcast_to(
            v[:, None], (self.height, self.width)
        )

    def backproject(self, depth: np.ndarray) -> np.ndarray:
        """Depth image (H, W) in metres -> camera-frame points (H, W, 3).

        Pixels without depth (0) give the point (0, 0, 0).
        """
        if depth.shape != (self.height, self.width):
            raise ValueError(f"depth has shape {depth.shape}, camera is {(self.height, self.width)}")
        rx, ry = self.pixel_rays()
        z = depth.astype(np.float32, copy=False)
        return np.stack([rx * z, ry * z, z], axis=-1)

    def backproject_pixels(self, u: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Pixels (N,) with depth (N,) -> camera-frame points (N, 3)."""
        z = np.asarray(z, dtype=float)
        x = (np.asarray(u, dtype=float) - self.cx) * z / self.fx
        y = (np.asarray(v, dtype=float) - self.cy) * z / self.fy
        return np.stack([x, y, z], axis=-1)

    def project(self, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame points (N, 3) -> pixel coordinates (N, 2) and depth z (N,).

        Points at or behind the camera (z <= 0) get NaN pixel coordinates.
        """
        p = np.asarray(points_cam)
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            safe = np.where(z > 0, z, np.nan)
            u = self.fx * p[..., 0] / safe + self.cx
            v = self.fy * p[..., 1] / safe + self.cy
        return np.stack([u, v], axis=-1), z

    def project_to_pixels(self, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points (N, 3) -> integer pixel (N,) columns, rows, and a mask of those in the image.

        Rounds to the nearest pixel centre. Entries outside the mask are clipped garbage.
        """
        uv, z = self.project(points_cam)
        with np.errstate(invalid="ignore"):
            ui = np.rint(uv[..., 0])
            vi = np.rint(uv[..., 1])
            inside = (z > 0) & (ui >= 0) & (ui < self.width) & (vi >= 0) & (vi < self.height)
        ui = np.where(inside, ui, 0).astype(np.int64)
        vi = np.where(inside, vi, 0).astype(np.int64)
        return ui, vi, inside


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """``T_base_cam`` (4, 4) of an OpenCV camera at ``eye`` looking at ``target``.

    The image's "up" (-y) is as close to ``up`` as possible.
    """
    eye = np.asarray(eye, dtype=float)
    f = np.asarray(target, dtype=float) - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    if np.linalg.norm(r) < 1e-9:
        raise ValueError("viewing direction is parallel to up")
    r /= np.linalg.norm(r)
    d = np.cross(f, r)
    T = np.eye(4)
    T[:3, :3] = np.stack([r, d, f], axis=1)
    T[:3, 3] = eye
    return T


def intrinsics_from_fov(width: int, height: int, fov_y_deg: float) -> np.ndarray:
    """(3, 3) K of a camera with square pixels and vertical field of view ``fov_y_deg``.

    ``fy = fx = H / (2 tan(fov/2))``, principal point at the image centre (pixel-centre
    convention: ``cx = (W - 1) / 2``).
    """
    f = height / (2.0 * np.tan(np.radians(fov_y_deg) / 2.0))
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
