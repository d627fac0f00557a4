"""Binary PLY point clouds (readable by Open3D, MeshLab, CloudCompare)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dualgrasp.io.atomic import write_bytes

__all__ = ["write_ply", "read_ply"]

_PLY_TYPES = {"f4": "float", "f8": "double", "u1": "uchar", "i1": "char", "u2": "ushort", "i2": "short",
              "u4": "uint", "i4": "int"}
_NP_TYPES = {v: k for k, v in _PLY_TYPES.items()} | {"float32": "f4", "uint8": "u1", "int32": "i4"}


def write_ply(path: str | Path, points: np.ndarray, **fields: np.ndarray) -> None:
    """Write points (N, 3) with per-point fields as a binary little-endian PLY, atomically.

    ``fields`` maps a name to an (N,) or (N, C) array; ``normals`` becomes ``nx ny nz``,
    ``colors`` becomes ``red green blue`` (uint8), others keep their name (with
    ``_0``, ``_1``... suffixes for several columns, or explicit names via a dict key
    like ``"u,v"``).
    """
    n = len(points)
    columns: list[tuple[str, np.ndarray]] = [(c, points[:, i].astype("<f4")) for i, c in enumerate("xyz")]
    for name, arr in fields.items():
        arr = np.asarray(arr)
        if len(arr) != n:
            raise ValueError(f"field {name} has {len(arr)} rows, expected {n}")
        if name == "normals":
            names = ["nx", "ny", "nz"]
            arr = arr.astype("<f4")
        elif name == "colors":
            names = ["red", "green", "blue"]
            arr = arr.astype("u1")
        elif arr.ndim == 1:
            names = [name]
            arr = arr[:, None]
        else:
            names = name.split(",") if "," in name else [f"{name}_{i}" for i in range(arr.shape[1])]
        for i, col in enumerate(names):
            columns.append((col, arr[:, i].astype(arr.dtype.newbyteorder("<"))))
    dtype = np.dtype([(name, col.dtype.str.lstrip("|<>=")) for name, col in columns]).newbyteorder("<")
    rec = np.empty(n, dtype=dtype)
    for name, col in columns:
        rec[name] = col
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    for name, col in columns:
        header.append(f"property {_PLY_TYPES[col.dtype.str.lstrip('|<>=')]} {name}")
    header.append("end_header")
    path = Path(path)
    write_bytes(path, ("\n".join(header) + "\n").encode("ascii") + rec.tobytes())


def read_ply(path: str | Path) -> dict[str, np.ndarray]:
    """Read a binary little-endian PLY written by :func:`write_ply` -> ``{property: (N,) array}``."""
    with open(path, "rb") as f:
        if f.readline().strip() != b"ply":
            raise ValueError(f"{path}: not a PLY file")
        props: list[tuple[str, str]] = []
        n = 0
        while True:
            line = f.readline()
            if not line:
                raise ValueError(f"{path}: truncated header")
            words = line.decode("ascii").split()
            if words[:1] == ["format"] and words[1] != "binary_little_endian":
                raise ValueError(f"{path}: only binary_little_endian is supported")
            if words[:2] == ["element", "vertex"]:
                n = int(words[2])
            elif words[:1] == ["property"]:
                props.append((words[2], "<" + _NP_TYPES[words[1]]))
            elif words[:1] == ["end_header"]:
                break
        rec = np.frombuffer(f.read(), dtype=np.dtype(props), count=n)
    return {name: rec[name] for name, _ in props}
