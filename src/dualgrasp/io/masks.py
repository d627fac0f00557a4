"""Object masks from any segmenter, as files: the hook for SAM, Grounded-SAM or a hand labeller.

A mask directory holds one PNG per camera and object, named ``<camera>.<object>.png`` (single
channel; nonzero = the object), registered to that camera's colour image. ``dualgrasp import
... --masks DIR`` stores them in the scene, ``dualgrasp plan ... --masks DIR`` uses them for one
plan; either way ``--grounding masks`` then grounds each task name on the proposal its masks
overlap most (docs/scene-format.md, docs/planning.md).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from dualgrasp.errors import InputError
from dualgrasp.io.images import read_mask
from dualgrasp.scene import Observation

__all__ = ["read_mask_dir", "with_masks"]


def read_mask_dir(directory: str | Path, camera_names: list[str]) -> dict[str, dict[str, np.ndarray]]:
    """``{camera: {object: (H, W) bool}}`` from the PNGs of ``directory``.

    A file name is matched to the longest camera name it starts with followed by a dot (camera
    names may hold dots); the rest, without ``.png``, is the object's name.

    Raises:
        InputError: not a directory, no mask in it, a file naming no camera of the scene (the error
            lists the cameras), an unreadable PNG.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError("not a directory (expected <camera>.<object>.png mask files)", path=directory)
    files = sorted(p for p in directory.iterdir() if p.is_file() and p.suffix.lower() == ".png")
    if not files:
        raise InputError("no .png mask in it (expected <camera>.<object>.png files)", path=directory)
    by_length = sorted(camera_names, key=len, reverse=True)
    out: dict[str, dict[str, np.ndarray]] = {}
    for path in files:
        stem = path.name[: -len(path.suffix)]
        camera = next((c for c in by_length if stem.startswith(c + ".") and len(stem) > len(c) + 1), None)
        if camera is None:
            raise InputError(f"names no camera of the scene: expected <camera>.<object>.png with a camera among "
                             f"{', '.join(camera_names)}", path=path)
        obj = stem[len(camera) + 1:]
        out.setdefault(camera, {})[obj] = read_mask(path, field=f"mask of {obj!r} in camera {camera!r}")
    return out


def with_masks(obs: Observation, masks: dict[str, dict[str, np.ndarray]], *, source: str | Path | None = None
               ) -> Observation:
    """``obs`` with the masks added to its views (a mask of the same camera and name is replaced).

    Raises:
        InputError: a mask whose size is not its camera's image size.
    """
    views = []
    for v in obs.views:
        extra = masks.get(v.name)
        if not extra:
            views.append(v)
            continue
        merged = dict(v.masks or {})
        for name, m in extra.items():
            if m.shape != (v.height, v.width):
                raise InputError(f"mask {v.name}.{name}.png is {m.shape[1]}x{m.shape[0]}, camera {v.name!r} has "
                                 f"{v.width}x{v.height} images", path=source)
            m = np.asarray(m, dtype=bool)
            m.setflags(write=False)
            merged[name] = m
        views.append(replace(v, masks=merged))
    return Observation(tuple(views), obs.workspace, obs.meta)
