"""PNG / NPY image reading and writing with errors that name the file."""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np
from PIL import Image

from dualgrasp.errors import SceneError
from dualgrasp.io.atomic import write_bytes

__all__ = ["check_file", "read_color", "read_depth", "read_mask", "write_color_png", "write_depth_png", "write_mask_png",
           "MAX_PIXELS"]

#: Largest image accepted (pixels), checked from the header before decoding.
MAX_PIXELS = 64_000_000


def check_file(path: Path, field: str | None, error: type = SceneError) -> None:
    """Raise ``error`` naming ``path`` and ``field`` unless ``path`` is an existing file.

    ``Path.is_file`` itself raises for names the OS refuses (a component over 255 bytes:
    ``ENAMETOOLONG``, no permission on a parent); those become the same clear error."""
    try:
        ok = path.is_file()
    except OSError as exc:
        raise error(f"cannot access the file ({exc.strerror or exc})", path=path, field=field) from exc
    if not ok:
        raise error("file not found", path=path, field=field)


def _open_png(path: Path, field: str) -> Image.Image:
    check_file(path, field)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            img = Image.open(path)
    except (OSError, Image.DecompressionBombWarning, Image.DecompressionBombError, ValueError) as exc:
        raise SceneError(f"cannot read image ({exc})", path=path, field=field) from exc
    if img.format != "PNG":
        raise SceneError(f"expected a PNG file, got {img.format or 'an unknown format'}", path=path, field=field)
    w, h = img.size
    if w * h > MAX_PIXELS:
        raise SceneError(f"image is {w}x{h}, larger than the {MAX_PIXELS} pixel limit", path=path, field=field)
    return img


def _decode(img: Image.Image, path: Path, field: str) -> np.ndarray:
    try:
        img.load()
        return np.asarray(img)
    except (OSError, ValueError, SyntaxError) as exc:
        raise SceneError(f"corrupt or truncated PNG ({exc})", path=path, field=field) from exc


def read_color(path: str | Path, *, field: str = "color") -> np.ndarray:
    """Read an 8-bit RGB (or RGBA, alpha dropped) PNG -> (H, W, 3) uint8."""
    path = Path(path)
    img = _open_png(path, field)
    # Pillow opens 16-bit-per-channel RGB as mode "RGB" (keeping the high byte): look at the raw mode.
    raw_modes = [str(t.args) for t in img.tile]
    if img.mode not in ("RGB", "RGBA") or any(";16" in m for m in raw_modes):
        shown = img.mode if not raw_modes else f"{img.mode} (stored as {raw_modes[0]})"
        raise SceneError(f"expected an 8-bit RGB PNG, got {shown}", path=path, field=field)
    arr = _decode(img, path, field)
    return np.ascontiguousarray(arr[..., :3])


def read_depth(path: str | Path, depth_scale: float, *, field: str = "depth") -> np.ndarray:
    """Read a depth image -> (H, W) float32 metres (0 = unknown, NaN/inf kept for validation).

    ``.png`` must be single-channel 16-bit; values are multiplied by ``depth_scale``.
    ``.npy`` must be a 2-D float array (float32 or float64) in units of ``depth_scale``
    metres (1.0 for metres).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        check_file(path, field)
        try:
            arr = np.load(path, allow_pickle=False, mmap_mode="r")
        # Any failure to parse the file: a damaged header makes numpy's parser raise tokenize.TokenError,
        # SyntaxError, ... besides OSError / ValueError / EOFError.
        except Exception as exc:  # noqa: BLE001
            raise SceneError(f"cannot read .npy ({exc})", path=path, field=field) from exc
        if not isinstance(arr, np.ndarray):  # an .npz archive under a .npy name
            getattr(arr, "close", lambda: None)()
            raise SceneError("expected a .npy array, got an .npz archive", path=path, field=field)
        if arr.ndim != 2 or arr.dtype.kind != "f":
            raise SceneError(f"expected a 2-D float array of metres, got shape {arr.shape} {arr.dtype}",
                             path=path, field=field)
        if arr.size > MAX_PIXELS or arr.size == 0:
            raise SceneError(f"image has {arr.size} pixels; expected 1..{MAX_PIXELS}", path=path, field=field)
        a = np.asarray(arr)
        # Checked before the float32 cast, which turns a huge negative float64 into -inf ("no depth").
        neg = np.isfinite(a) & (a < 0)
        if np.any(neg):
            raise SceneError(f"depth has negative values (min {a[neg].min():g}); expected depth >= 0, 0 for no depth",
                             path=path, field=field)
        with np.errstate(over="ignore"):  # beyond float32: infinite, i.e. no depth
            return a.astype(np.float32) * np.float32(depth_scale)
    if suffix != ".png":
        raise SceneError(f"expected a .png (16-bit) or .npy (float metres) depth file, got {suffix or 'no suffix'}",
                         path=path, field=field)
    img = _open_png(path, field)
    if img.mode not in ("I;16", "I;16B", "I;16L", "I"):
        raise SceneError(f"expected a single-channel 16-bit PNG, got PIL mode {img.mode!r}", path=path, field=field)
    arr = _decode(img, path, field)
    if arr.ndim != 2:
        raise SceneError(f"expected a single-channel depth image, got shape {arr.shape}", path=path, field=field)
    if img.mode == "I" and (arr.min() < 0 or arr.max() > 65535):
        raise SceneError("expected 16-bit unsigned depth values", path=path, field=field)
    return arr.astype(np.float32) * np.float32(depth_scale)


def _write_png(path: Path, image: Image.Image) -> None:
    buf = io.BytesIO()
    # zlib level 3, not PIL's 6: about 4x faster on a 640x480 colour image for ~10 % more bytes,
    # and a plan writes several of these while the user waits for its summary (issue 16).
    image.save(buf, format="PNG", compress_level=3)
    write_bytes(path, buf.getvalue())


def write_color_png(path: str | Path, color: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 RGB image as PNG, atomically."""
    path = Path(path)
    _write_png(path, Image.fromarray(np.ascontiguousarray(color), mode="RGB"))


def write_depth_png(path: str | Path, depth_m: np.ndarray, depth_scale: float) -> None:
    """Write depth in metres as a 16-bit PNG with ``value = round(depth / depth_scale)``.

    Raises:
        ValueError: if a depth does not fit in 16 bits at this scale.
    """
    path = Path(path)
    d = np.nan_to_num(np.asarray(depth_m, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    units = np.rint(d / depth_scale)
    if units.max(initial=0) > 65535 or units.min(initial=0) < 0:
        raise ValueError(f"depth up to {d.max():.3f} m does not fit 16 bits at {depth_scale:g} m per unit")
    _write_png(path, Image.fromarray(units.astype(np.uint16)))


def read_labels(path: str | Path, *, field: str = "mask") -> np.ndarray:
    """Read a single-channel PNG of labels (8 or 16 bit, palette indices) -> (H, W) int64."""
    path = Path(path)
    img = _open_png(path, field)
    if img.mode not in ("1", "L", "I;16", "I;16B", "I;16L", "I", "P"):
        raise SceneError(f"expected a single-channel mask PNG, got PIL mode {img.mode!r}", path=path, field=field)
    arr = np.asarray(_decode(img, path, field))
    if arr.ndim != 2:
        raise SceneError(f"expected a single-channel mask, got shape {arr.shape}", path=path, field=field)
    return arr.astype(np.int64)


def read_mask(path: str | Path, *, field: str = "mask") -> np.ndarray:
    """Read a single-channel PNG mask -> (H, W) bool (nonzero = inside)."""
    return read_labels(path, field=field) != 0


def write_mask_png(path: str | Path, mask: np.ndarray) -> None:
    """Write a bool mask as an 8-bit PNG (255 inside), atomically."""
    path = Path(path)
    _write_png(path, Image.fromarray((np.asarray(mask) != 0).astype(np.uint8) * 255))
