"""Shared fixtures: repository paths and small synthetic scenes.

``tiny_observation`` builds an in-memory :class:`~dualgrasp.scene.Observation` through
:func:`dualgrasp.scene.make_view` (the same validation the loader runs), and
``tiny_scene`` writes one as a scene directory with
:func:`dualgrasp.io.scene_format.save_scene`. Both are factories so a test can ask
for several scenes, more cameras, other depth, a background or a workspace.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest

from dualgrasp.io.scene_format import save_scene
from dualgrasp.scene import Observation, Workspace, make_view

#: Image size and intrinsics of the tiny scenes.
TINY_WIDTH, TINY_HEIGHT = 32, 24
TINY_K = np.array([[30.0, 0.0, 16.0], [0.0, 30.0, 12.0], [0.0, 0.0, 1.0]])
#: Depth of the plane the tiny cameras look at, metres.
TINY_PLANE_DEPTH = 0.8


def tiny_pose(index: int = 0) -> np.ndarray:
    """A proper rigid camera-to-base transform (looking down, yawed), one per camera index."""
    yaw = 0.3 + 0.2 * index
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    flip = np.diag([1.0, -1.0, -1.0])  # rotation by pi about x: camera z points down
    T = np.eye(4)
    T[:3, :3] = Rz @ flip
    T[:3, 3] = [0.1 + 0.05 * index, -0.2, 1.0]
    return T


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository root (the parent of this tests/ folder)."""
    return Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def real_data(repo_root: Path) -> Path:
    """data/real: the third-party RGB-D samples."""
    path = repo_root / "data" / "real"
    assert path.is_dir(), f"missing {path}"
    return path


@pytest.fixture
def tiny_observation() -> Callable[..., Observation]:
    """Factory: ``tiny_observation(cameras=("cam0",), depth=None, background=None, workspace=None, meta=None)``.

    * ``cameras``: camera names (one view each, poses from :func:`tiny_pose`).
    * ``depth``: (H, W) metres for every camera (default: a plane at 0.8 m).
    * ``background``: (H, W) background depth, or ``True`` for a plane at 0.9 m.
    * ``workspace``: a :class:`Workspace` or ``(min, max)``.
    """

    def make(cameras: Sequence[str] = ("cam0",), *, depth: np.ndarray | None = None,
             background: np.ndarray | bool | None = None, workspace=None, meta: dict | None = None,
             seed: int = 0) -> Observation:
        rng = np.random.default_rng(seed)
        if depth is None:
            depth = np.full((TINY_HEIGHT, TINY_WIDTH), TINY_PLANE_DEPTH, dtype=np.float32)
        if background is True:
            background = np.full((TINY_HEIGHT, TINY_WIDTH), TINY_PLANE_DEPTH + 0.1, dtype=np.float32)
        elif background is False:
            background = None
        views = []
        for i, name in enumerate(cameras):
            color = rng.integers(0, 256, size=(TINY_HEIGHT, TINY_WIDTH, 3), dtype=np.uint8)
            views.append(make_view(name, color=color, depth=depth, K=TINY_K, T_base_cam=tiny_pose(i),
                                   background_depth=background))
        if workspace is not None and not isinstance(workspace, Workspace):
            workspace = Workspace(np.asarray(workspace[0], float), np.asarray(workspace[1], float))
        return Observation(tuple(views), workspace, dict(meta or {}))

    return make


@pytest.fixture
def tiny_scene(tmp_path: Path, tiny_observation) -> Callable[..., Path]:
    """Factory writing a valid small scene directory under ``tmp_path``; returns its path.

    ``tiny_scene(name="scene", depth_format="png", depth_scale=1e-4, meta=None, **observation_kwargs)``
    where the observation keywords are those of ``tiny_observation``.
    """

    def make(name: str = "scene", *, depth_format: str = "png", depth_scale: float = 1e-4,
             meta: dict | None = None, force: bool = False, **observation_kwargs) -> Path:
        obs = tiny_observation(**observation_kwargs)
        return save_scene(obs, tmp_path / name, depth_format=depth_format, depth_scale=depth_scale,
                          meta=meta, force=force)

    return make
