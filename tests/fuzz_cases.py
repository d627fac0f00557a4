"""Bad-input cases for the loaders, shared by tests/test_fuzz.py (driven by hypothesis) and
benchmarks/robustness.py (driven by a numpy Generator).

Every case is built from plain parameters (which image, which byte, which value), so either
driver can choose them. :func:`outcome` runs a loader and classifies what happened:

- ``ok``: it returned (the input was valid, or the damage did not matter);
- ``error``: a :class:`~dualgrasp.errors.DualgraspError` whose message names the file
  (``exc.path`` given and in the text) and, for ``InputError``, carries the field when the
  caller expects one;
- ``unnamed``: a ``DualgraspError`` that does not say which file (a finding, not a crash);
- ``crash``: any other exception (a bug).
"""

from __future__ import annotations

import copy
import io
import json
import pickle
import shutil
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dualgrasp.errors import DualgraspError, InputError

W, H = 32, 24
K = [[30.0, 0.0, 16.0], [0.0, 30.0, 12.0], [0.0, 0.0, 1.0]]
DEPTH_M = 0.8


def pose(index: int = 0) -> np.ndarray:
    """A rigid camera-to-base transform looking down (one per camera index)."""
    yaw = 0.3 + 0.2 * index
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.1 + 0.05 * index, -0.2, 1.0]
    return T


# ----------------------------------------------------------------------------------------- PNG


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def png_bytes(width: int, height: int, bit_depth: int = 8, color_type: int = 2, pixels: bytes | None = None,
              *, idat: bytes | None = None) -> bytes:
    """A PNG written by hand, so any header (0x0, 100000x100000, 16-bit RGB, 2-bit grey...) can be made.

    ``color_type``: 0 grey, 2 RGB, 3 palette, 4 grey+alpha, 6 RGBA. ``pixels``: the raw rows
    (default a ramp); ``idat``: the compressed data itself (for headers whose data would be huge).
    """
    channels = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}[color_type]
    row_bytes = (width * channels * bit_depth + 7) // 8
    if idat is None:
        if pixels is None:
            pixels = bytes((i * 37) % 251 for i in range(row_bytes * height))
        raw = b"".join(b"\x00" + pixels[r * row_bytes:(r + 1) * row_bytes] for r in range(height))
        idat = zlib.compress(raw)
    out = b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, bit_depth, color_type,
                                                              0, 0, 0))
    if color_type == 3:
        out += _chunk(b"PLTE", bytes(range(256)) * 3)
    return out + _chunk(b"IDAT", idat) + _chunk(b"IEND", b"")


def depth_png(depth_units: np.ndarray) -> bytes:
    """A valid 16-bit grey PNG of ``depth_units`` (uint16)."""
    a = np.asarray(depth_units, dtype=">u2")
    return png_bytes(a.shape[1], a.shape[0], 16, 0, a.tobytes())


def color_png(rgb: np.ndarray) -> bytes:
    a = np.ascontiguousarray(rgb, dtype=np.uint8)
    return png_bytes(a.shape[1], a.shape[0], 8, 2, a.tobytes())


#: Images of the wrong kind, by name: ``(width, height) -> PNG bytes``.
PNG_VARIANTS: dict[str, Callable[[int, int], bytes]] = {
    "rgb8": lambda w, h: png_bytes(w, h, 8, 2),
    "rgba8": lambda w, h: png_bytes(w, h, 8, 6),
    "rgb16": lambda w, h: png_bytes(w, h, 16, 2),
    "rgba16": lambda w, h: png_bytes(w, h, 16, 6),
    "gray8": lambda w, h: png_bytes(w, h, 8, 0),
    "gray16": lambda w, h: png_bytes(w, h, 16, 0),
    "gray1": lambda w, h: png_bytes(w, h, 1, 0),
    "gray2": lambda w, h: png_bytes(w, h, 2, 0),
    "gray4": lambda w, h: png_bytes(w, h, 4, 0),
    "gray_alpha8": lambda w, h: png_bytes(w, h, 8, 4),
    "gray_alpha16": lambda w, h: png_bytes(w, h, 16, 4),
    "palette8": lambda w, h: png_bytes(w, h, 8, 3),
    "palette4": lambda w, h: png_bytes(w, h, 4, 3),
    "empty_0x0": lambda w, h: png_bytes(0, 0, 8, 2, b""),
    "empty_0xH": lambda w, h: png_bytes(0, h, 8, 2, b""),
    "one_pixel": lambda w, h: png_bytes(1, 1, 8, 2),
    "wrong_size": lambda w, h: png_bytes(w + 1, h, 8, 2),
    "huge_header": lambda w, h: png_bytes(100_000, 100_000, 8, 2, idat=zlib.compress(b"\x00" * 1000)),
    "wide_header": lambda w, h: png_bytes(2**31 - 1, 1, 8, 2, idat=zlib.compress(b"\x00" * 1000)),
    "bomb_header": lambda w, h: png_bytes(8000, 8000, 8, 0, idat=zlib.compress(b"\x00" * 1000)),
    "not_png_jpeg": lambda w, h: _jpeg(w, h),
    "text": lambda w, h: b"this is not an image\n",
    "empty_file": lambda w, h: b"",
}


def _jpeg(w: int, h: int) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (w, h), (10, 20, 30)).save(buf, format="JPEG")
    return buf.getvalue()


def damage(data: bytes, *, truncate_at: int | None = None, flips: list[tuple[int, int]] = ()) -> bytes:
    """``data`` cut at ``truncate_at`` (a fraction of its length is fine: see callers) and/or with
    ``(position, byte)`` replacements (positions taken modulo the length)."""
    b = bytearray(data)
    for pos, val in flips:
        if b:
            b[pos % len(b)] = val & 0xFF
    if truncate_at is not None:
        b = b[:truncate_at % (len(b) + 1)]
    return bytes(b)


# ----------------------------------------------------------------------------------------- NPY


def npy_bytes(arr: Any, *, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=allow_pickle)
    return buf.getvalue()


def npz_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, a=arr)
    return buf.getvalue()


def depth_array(kind: str, value: float = 0.0, fraction: float = 0.5, seed: int = 0) -> bytes:
    """A depth ``.npy`` (as bytes) of ``kind``; ``value`` is written into ``fraction`` of the pixels."""
    rng = np.random.default_rng(seed)
    base = np.full((H, W), DEPTH_M, dtype=np.float32)
    mask = rng.random((H, W)) < fraction
    if kind == "values":  # NaN / inf / negative / huge / tiny, as given
        d = base.astype(np.float64)
        d[mask] = value
        return npy_bytes(d)
    makers: dict[str, Callable[[], bytes]] = {
        "float16": lambda: npy_bytes(base.astype(np.float16)),
        "float64": lambda: npy_bytes(base.astype(np.float64)),
        "big_endian": lambda: npy_bytes(base.astype(">f4")),
        "fortran": lambda: npy_bytes(np.asfortranarray(base)),
        "int16": lambda: npy_bytes((base * 1000).astype(np.int16)),
        "uint16": lambda: npy_bytes((base * 1000).astype(np.uint16)),
        "bool": lambda: npy_bytes(base > 0),
        "complex": lambda: npy_bytes(base.astype(np.complex64)),
        "structured": lambda: npy_bytes(np.zeros((H, W), dtype=[("d", "f4"), ("c", "u1")])),
        "object": lambda: npy_bytes(np.array([[0.8] * W] * H, dtype=object), allow_pickle=True),
        "pickle": lambda: pickle.dumps({"depth": base}),
        "npz": lambda: npz_bytes(base),
        "empty_0x0": lambda: npy_bytes(np.zeros((0, 0), np.float32)),
        "empty_0xW": lambda: npy_bytes(np.zeros((0, W), np.float32)),
        "1d": lambda: npy_bytes(base.ravel()),
        "3d": lambda: npy_bytes(base[..., None]),
        "transposed": lambda: npy_bytes(base.T.copy()),
        "scalar": lambda: npy_bytes(np.float32(0.8)),
        "all_zero": lambda: npy_bytes(np.zeros((H, W), np.float32)),
        "all_nan": lambda: npy_bytes(np.full((H, W), np.nan, np.float32)),
        "huge_header": lambda: _npy_header_only((100_000, 100_000), "<f4"),
        "lying_header": lambda: _npy_header_only((H, W), "<f8") + b"\x00" * 16,
    }
    return makers[kind]()


DEPTH_KINDS = ("values", "float16", "float64", "big_endian", "fortran", "int16", "uint16", "bool", "complex",
               "structured", "object", "pickle", "npz", "empty_0x0", "empty_0xW", "1d", "3d", "transposed", "scalar",
               "all_zero", "all_nan", "huge_header", "lying_header")

#: Values written into part of a depth image.
DEPTH_VALUES = (float("nan"), float("inf"), -float("inf"), -0.001, -5.0, 0.0, 1e-30, 1e30, 3.4e38, 1e300, 65.0)


def _npy_header_only(shape: tuple[int, ...], descr: str) -> bytes:
    header = repr({"descr": descr, "fortran_order": False, "shape": shape}).encode("latin1")
    pad = 64 - (10 + len(header) + 1) % 64
    header += b" " * pad + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header


# ----------------------------------------------------------------------------------------- grasps


def grasp_rows(n: int, seed: int = 0) -> np.ndarray:
    """``n`` valid graspnet rows (random rotations, in-range widths)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    a = np.zeros((n, 17))
    a[:, 0] = rng.random(n)
    a[:, 1] = rng.uniform(0.0, 0.08, n)
    a[:, 2] = 0.02
    a[:, 3] = 0.02
    if n:
        a[:, 4:13] = Rotation.random(n, random_state=seed).as_matrix().reshape(n, 9)
    a[:, 13:16] = rng.uniform(-0.5, 0.5, (n, 3))
    a[:, 16] = rng.integers(-1, 4, n)
    return a


GRASP_KINDS = ("valid", "value", "float32", "int", "bool", "complex", "object", "pickle", "npz", "structured",
               "wrong_columns", "1d", "3d", "empty", "empty_1d", "scalar", "truncated", "flipped", "text", "huge_header",
               "not_rotation", "negative_width", "too_wide")


def grasp_file(kind: str, n: int = 5, seed: int = 0, *, column: int = 0, value: float = 0.0,
               cut: int = 0, flips: list[tuple[int, int]] = ()) -> bytes:
    """A grasp ``.npy`` of ``kind`` (as bytes)."""
    a = grasp_rows(n, seed)
    if kind == "valid":
        return npy_bytes(a)
    if kind == "value":  # any value in any column of the first row
        if n:
            a[0, column % 17] = value
        return npy_bytes(a)
    if kind == "not_rotation":
        if n:
            with np.errstate(over="ignore", invalid="ignore"):
                a[0, 4:13] = np.arange(9) * (value or 1.0)
        return npy_bytes(a)
    if kind == "negative_width":
        if n:
            a[0, 1] = -abs(value) - 1e-6
        return npy_bytes(a)
    if kind == "too_wide":
        a[:, 1] = 0.2
        return npy_bytes(a)
    makers: dict[str, Callable[[], bytes]] = {
        "float32": lambda: npy_bytes(a.astype(np.float32)),
        "int": lambda: npy_bytes(a.astype(np.int64)),
        "bool": lambda: npy_bytes(a.astype(bool)),
        "complex": lambda: npy_bytes(a.astype(np.complex128)),
        "object": lambda: npy_bytes(a.astype(object), allow_pickle=True),
        "pickle": lambda: pickle.dumps(a),
        "npz": lambda: npz_bytes(a),
        "structured": lambda: npy_bytes(np.zeros(n, dtype=[("score", "f8"), ("t", "f8", 3)])),
        "wrong_columns": lambda: npy_bytes(a[:, :16]),
        "1d": lambda: npy_bytes(a.ravel()),
        "3d": lambda: npy_bytes(a[None]),
        "empty": lambda: npy_bytes(np.zeros((0, 17))),
        "empty_1d": lambda: npy_bytes(np.zeros(0)),
        "scalar": lambda: npy_bytes(np.float64(1.0)),
        "truncated": lambda: damage(npy_bytes(a), truncate_at=cut),
        "flipped": lambda: damage(npy_bytes(a), flips=list(flips)),
        "text": lambda: b"score width height\n1 2 3\n",
        "huge_header": lambda: _npy_header_only((10**9, 17), "<f8"),
    }
    return makers[kind]()


# ----------------------------------------------------------------------------------------- JSON


#: Values a fuzzer puts anywhere in a JSON document.
JSON_VALUES: tuple[Any, ...] = (
    None, True, False, 0, 1, -1, 7, 2**31, 2**64, 10**30, 0.5, -0.0, 1e-300, 1e308, float("nan"), float("inf"),
    -float("inf"), "", " ", "a b", "ünïcødé 名前 💥", "../../etc/passwd", "/dev/null", "\u0000", "x" * 300,
    "dualgrasp.scene/1", "dualgrasp.scene/2", "dualgrasp.plan/1", "dualgrasp.truth/1", [], [0], [[0]], [1, 2, 3],
    [[1, 0, 0], [0, 1, 0], [0, 0, 1]], [[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
    [[1, 2], [3]], [None, None, None], {}, {"a": 1}, {"min": [0, 0, 0], "max": [1, 1, 1]}, ["left"],
)

#: Raw text that JSON parsers choke on in their own ways.
RAW_JSON: tuple[str, ...] = (
    "", " ", "{", "}", "[", "null", "0", "\"text\"", "[]", "{\"schema\": " + "9" * 5000 + "}",
    "[" * 100_000 + "]" * 100_000, "{\"a\": " * 5000 + "1" + "}" * 5000, "{\"schema\": NaN}",
    "\ufeff{}", "{\"schema\": \"\\ud800\"}", "{\"schema\": 1e99999}",
)


def paths_of(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (tuple of keys and indices) in a JSON document, the root included."""
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += paths_of(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += paths_of(v, prefix + (i,))
    return out


def mutate(doc: Any, path: tuple, op: str, value: Any = None) -> Any:
    """A copy of ``doc`` with ``op`` at ``path``: ``set`` (to ``value``), ``delete``, ``extra`` (add a
    key ``value`` next to the node's keys, or append to a list), ``wrap`` (the node in a list) or
    ``stringify`` (the node as its JSON text)."""
    doc = copy.deepcopy(doc)
    if not path:
        if op == "set":
            return value
        if op == "wrap":
            return [doc]
        if op == "stringify":
            return json.dumps(doc)
        if op in ("extra",) and isinstance(doc, dict):
            doc[str(value)] = 1
        return doc
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    key = path[-1]
    node = parent[key]
    if op == "set":
        parent[key] = value
    elif op == "delete":
        del parent[key]
    elif op == "extra":
        if isinstance(node, dict):
            node[str(value)] = value
        elif isinstance(node, list):
            node.append(value)
        elif isinstance(parent, dict):
            parent[f"{key}_extra"] = value
    elif op == "wrap":
        parent[key] = [node]
    elif op == "stringify":
        parent[key] = json.dumps(node)
    return doc


JSON_OPS = ("set", "delete", "extra", "wrap", "stringify")


def field_name(path: tuple) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else ("." if out else "") + str(part)
    return out


# ----------------------------------------------------------------------------------------- scenes


def write_scene(root: Path, *, names: tuple[str, ...] = ("cam0", "cam1"), stems: tuple[str, ...] | None = None,
                npy_depth: bool = True) -> Path:
    """A valid two-camera scene written by hand (PNG colour and depth, an ``.npy`` depth on the
    second camera, a background and a mask on the first); ``stems`` name the image files."""
    root.mkdir(parents=True, exist_ok=True)
    stems = stems or tuple(f"{i:02d}_img" for i in range(len(names)))
    rng = np.random.default_rng(0)
    cams = []
    for i, (name, stem) in enumerate(zip(names, stems)):
        color = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        (root / f"{stem}.color.png").write_bytes(color_png(color))
        cam = {"name": name, "width": W, "height": H, "K": K, "T_base_cam": pose(i).tolist(), "depth_scale": 1e-4,
               "color": f"{stem}.color.png"}
        if npy_depth and i == 1:
            (root / f"{stem}.depth.npy").write_bytes(npy_bytes(np.full((H, W), DEPTH_M, np.float32)))
            cam.update(depth=f"{stem}.depth.npy", depth_scale=1.0)
        else:
            (root / f"{stem}.depth.png").write_bytes(depth_png(np.full((H, W), 8000)))
            cam["depth"] = f"{stem}.depth.png"
        if i == 0:
            (root / f"{stem}.background.png").write_bytes(depth_png(np.full((H, W), 9000)))
            mask = np.zeros((H, W), np.uint8)
            mask[5:15, 5:20] = 255
            (root / f"{stem}.mask.png").write_bytes(png_bytes(W, H, 8, 0, mask.tobytes()))
            cam["background_depth"] = f"{stem}.background.png"
            cam["masks"] = {"box": f"{stem}.mask.png"}
        cams.append(cam)
    doc = {"schema": "dualgrasp.scene/1", "cameras": cams,
           "workspace": {"min": [-1.0, -1.0, -0.5], "max": [1.0, 1.0, 1.0]}, "meta": {"by": "fuzz"}}
    (root / "scene.json").write_text(json.dumps(doc), encoding="utf-8")
    return root


def scene_doc(root: Path) -> dict:
    return json.loads((root / "scene.json").read_text(encoding="utf-8"))


def write_doc(root: Path, doc: Any) -> None:
    (root / "scene.json").write_text(json.dumps(doc), encoding="utf-8")


#: Image fields of a camera in scene.json, and what each expects.
IMAGE_FIELDS = ("color", "depth", "background_depth", "masks.box")


def image_path(root: Path, doc: dict, cam: int, key: str) -> Path:
    c = doc["cameras"][cam]
    rel = c["masks"]["box"] if key == "masks.box" else c[key]
    return root / rel


def transform(kind: str, a: float = 0.0, b: float = 0.0, c: float = 0.0) -> list[list[float]]:
    """A 4x4 ``T_base_cam`` of ``kind`` (``rigid`` rotations by the angles ``a, b, c``, ``scaled``,
    ``sheared``, ``reflected``, ``singular``, ``zero``, ``bad_last_row``, ``perturbed`` by ``a``)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [a, b, c]).as_matrix()
    T[:3, 3] = [0.1, -0.2, 1.0]
    if kind == "scaled":
        T[:3, :3] *= 1.0 + max(abs(a), 0.01)
    elif kind == "sheared":
        T[0, 1] += max(abs(a), 0.01)
    elif kind == "reflected":
        T[:3, 0] *= -1
    elif kind == "singular":
        T[:3, 2] = T[:3, 0]
    elif kind == "zero":
        T[:3, :3] = 0
    elif kind == "bad_last_row":  # off by more than the 1e-3 tolerance (a = 6e-240 once passed as valid)
        T[3] = [0, 0, a if abs(a) >= 0.01 else 0.5, 1]
    elif kind == "perturbed":  # within or beyond the 1e-3 tolerance
        T[0, 0] += a
    return T.tolist()


TRANSFORM_KINDS = ("rigid", "scaled", "sheared", "reflected", "singular", "zero", "bad_last_row", "perturbed")


# ----------------------------------------------------------------------------------------- importers


def _txt(m: np.ndarray) -> str:
    return "\n".join(" ".join(f"{x:.9g}" for x in row) for row in np.atleast_2d(m)) + "\n"


def apc_depth_units(d_units: np.ndarray) -> np.ndarray:
    """APC 2016 storage: the uint16 rotated left by 3 bits (the importer rotates it back)."""
    d = np.asarray(d_units, dtype=np.uint32)
    return (((d << 3) | (d >> 13)) & 0xFFFF).astype(np.uint16)


def write_importer_source(fmt: str, root: Path) -> Path:
    """A small valid source folder for importer ``fmt`` (arc2017, arc2017_suction, apc2016, tum)."""
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(1)
    color = lambda: color_png(rng.integers(0, 256, (H, W, 3), dtype=np.uint8))
    if fmt == "arc2017":
        for i in (0, 1):
            (root / f"camera-{i}.intrinsics.txt").write_text(_txt(np.array(K)))
            (root / f"camera-{i}.pose.txt").write_text(_txt(pose(i)))
            (root / f"input-{i}.color.png").write_bytes(color())
            (root / f"input-{i}.depth.png").write_bytes(depth_png(np.full((H, W), 8000)))
            (root / f"background-{i}.depth.png").write_bytes(depth_png(np.full((H, W), 9000)))
        (root / "bin-position.txt").write_text("0.1 -0.2 0.0\n")
        (root / "LICENSE").write_text("Apache-2.0\n")
    elif fmt == "arc2017_suction":
        (root / "test-camera-intrinsics.txt").write_text(_txt(np.array(K)))
        (root / "test-image.color.png").write_bytes(color())
        (root / "test-image.depth.png").write_bytes(depth_png(np.full((H, W), 8000)))
        (root / "test-background.depth.png").write_bytes(depth_png(np.full((H, W), 9000)))
    elif fmt == "apc2016":
        lines = ["# Environment: shelf", "", "# Color camera intrinsic matrix", _txt(np.array(K))]
        for f in (0, 1):
            lines += [f"# Camera-to-world extrinsic matrix (camera pose) for frame-{f:06d}", _txt(pose(f))]
            (root / f"frame-{f:06d}.color.png").write_bytes(color())
            (root / f"frame-{f:06d}.depth.png").write_bytes(depth_png(apc_depth_units(np.full((H, W), 8000))))
        (root / "cam.info.txt").write_text("\n".join(lines))
    elif fmt == "tum":
        (root / "1305031102.color.png").write_bytes(color())
        (root / "1305031102.depth.png").write_bytes(depth_png(np.full((H, W), 4000)))
    else:
        raise ValueError(fmt)
    return root


IMPORTER_FORMATS = ("arc2017", "arc2017_suction", "apc2016", "tum")


def run_importer(fmt: str, root: Path):
    from dualgrasp.io.importers import import_apc2016, import_arc2017, import_tum

    if fmt.startswith("arc2017"):
        return import_arc2017(root)
    if fmt == "apc2016":
        return import_apc2016(root)
    return import_tum(root, K=np.array(K))


#: Text put into an importer's .txt files.
TEXT_VARIANTS: tuple[str, ...] = (
    "", "\n", "garbage\n", "1 2 3\n", "nan nan nan\nnan nan nan\nnan nan nan\n", "inf 0 16\n0 30 12\n0 0 1\n",
    "30 0 16\n0 30 12\n", "30 0 16\n0 30 12\n0 0 1\n0 0 0\n", "30 0 16 1\n0 30 12 1\n0 0 1 1\n",
    "-30 0 16\n0 30 12\n0 0 1\n", "30 0 999\n0 30 12\n0 0 1\n", "1e999 0 16\n0 30 12\n0 0 1\n",
    "2 0 0 0\n0 2 0 0\n0 0 2 0\n0 0 0 1\n", "0 0 0 0\n0 0 0 0\n0 0 0 0\n0 0 0 0\n",
    "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "1,0,0\n0,1,0\n0,0,1\n", "\x00\x01\x02\xff\xfe", "ünïcødé 名\n",
    "# only a comment\n", "30 0 16\n0 30 12\n0 0 abc\n",
)

#: Extra files an importer folder may hold by accident.
DISTRACTORS: dict[str, bytes] = {
    "camera-x.intrinsics.txt": b"30 0 16\n0 30 12\n0 0 1\n",
    "camera-.intrinsics.txt": b"30 0 16\n0 30 12\n0 0 1\n",
    "camera-01.intrinsics.txt": b"30 0 16\n0 30 12\n0 0 1\n",
    "camera-99999999999999999999.intrinsics.txt": b"30 0 16\n0 30 12\n0 0 1\n",
    "other.color.png": b"",
    "other.depth.png": b"",
    "frame-000099.color.png": b"",
    "README.txt": b"hello\n",
}


# ----------------------------------------------------------------------------------------- plan / truth


def plan_doc() -> dict:
    """A minimal valid ``plan.json`` that scoring reads."""
    grasp = {"index": 0, "center": [0.5, 0.1, 0.05], "position": [0.5, 0.1, 0.15], "quat_xyzw": [0, 0, 0, 1],
             "width": 0.05, "score": 0.9}
    return {"schema": "dualgrasp.plan/1", "task": "Open the bottle", "method": "ours", "reasoner": "rules",
            "objects": [{"name": "bottle", "proposal": 0, "center": [0.5, 0.1, 0.05], "extent": [0.07, 0.07, 0.2],
                         "cells": {"left": ["7"], "right": ["2"]}}],
            "allocation": {"bottle": "bimanual"}, "mode": "coordinated",
            "arms": {"left": {"object": "bottle", "cells": ["7"], "grasp": grasp},
                     "right": {"object": "bottle", "cells": ["2"], "grasp": {**grasp, "center": [0.5, 0.1, 0.18]}}},
            "warnings": []}


def truth_doc() -> dict:
    """A minimal valid ``truth.json``: a bottle with a body and a cap."""
    def T(z):
        return [[1, 0, 0, 0.5], [0, 1, 0, 0.1], [0, 0, 1, z], [0, 0, 0, 1]]

    return {"schema": "dualgrasp.truth/1", "task": "open_bottle", "sentence": "Open the bottle", "seed": 0,
            "group": "affordance",
            "objects": [{"name": "bottle", "kind": "bottle", "target": True, "T_base_object": T(0.0),
                         "parts": [{"name": "body", "shapes": [{"primitive": "cylinder", "size": [0.035, 0.16],
                                                                "T_base_shape": T(0.08)}]},
                                   {"name": "cap", "shapes": [{"primitive": "cylinder", "size": [0.015, 0.03],
                                                               "T_base_shape": T(0.18)}]}]}],
            "strategy": {"mode": "coordinated", "objects": {"bottle": {"arm": "bimanual", "left": {"parts": ["body"]},
                                                                       "right": {"parts": ["cap"]}}}}}


# ----------------------------------------------------------------------------------------- outcome


@dataclass
class Outcome:
    kind: str  # ok | error | unnamed | crash
    detail: str = ""
    exc: BaseException | None = None


def outcome(fn: Callable[[], Any], *, need_field: bool = False) -> Outcome:
    """Run ``fn`` and classify what happened (see the module docstring)."""
    try:
        fn()
    except DualgraspError as exc:
        text = str(exc)
        path = getattr(exc, "path", None)
        if path is None or str(path) not in text:
            return Outcome("unnamed", f"{type(exc).__name__}: {text}", exc)
        if need_field and isinstance(exc, InputError) and not exc.field and path.suffix == ".json" \
                and not _document_level(exc.reason):
            return Outcome("unnamed", f"no field: {type(exc).__name__}: {text}", exc)
        return Outcome("error", text, exc)
    except Exception as exc:  # noqa: BLE001 - what we are looking for
        return Outcome("crash", f"{type(exc).__name__}: {exc}"[:500], exc)
    return Outcome("ok")


def _document_level(reason: str) -> bool:
    """Errors about the whole file, where no field applies."""
    return any(w in reason for w in ("JSON", "top level", "cannot read", "not found", "cannot access"))


def copy_tree(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst
