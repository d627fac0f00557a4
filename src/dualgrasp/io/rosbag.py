"""Import one synchronised RGB-D frame per camera from a ROS 1 or ROS 2 bag.

Reads with the pure-Python `rosbags <https://gitlab.com/ternaris/rosbags>`_ library
(``pip install 'dualgrasp[ros]'``), no ROS installation needed: a ROS 1 ``.bag`` file,
or a ROS 2 bag directory (or its single ``.db3`` / ``.mcap`` file), sqlite3 or mcap
storage. Message definitions come from the bag itself when it carries them (every
ROS 1 bag, ROS 2 bags from Iron on); older ROS 2 bags are read with the Humble types.

Per camera the importer takes

- a colour ``sensor_msgs/Image`` (``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``, ``mono8``)
  or ``sensor_msgs/CompressedImage`` (jpeg, png), converted to RGB;
- a depth ``sensor_msgs/Image`` registered to the colour image (same size, same K:
  RealSense ``aligned_depth_to_color``, ZED ``depth_registered``), ``16UC1`` (or
  ``mono16``) in millimetres or ``32FC1`` in metres;
- the ``sensor_msgs/CameraInfo`` of the colour image: ``K`` and the image size.
  Distortion is ignored: the images are assumed rectified;
- the camera pose from ``/tf_static`` and ``/tf``: the base frame to the colour
  image's ``header.frame_id`` (its optical frame, OpenCV axes), composed along the
  TF tree.

Times: every message's time is its ``header.stamp`` (the bag's receive time only
where the stamp is zero). ``at`` counts seconds of receive time from the bag's first
message (what ``rosbag info`` / ``ros2 bag info`` show) and picks the first camera's
colour frame received nearest to it; every other stream must then have a message
stamped within ``sync_tolerance`` of that frame's stamp. Dynamic ``/tf`` edges take
the sample stamped nearest the frame (no interpolation: fine for fixed cameras and a
slowly moving robot; a warning says when the nearest sample is further off than the
sync tolerance). Static edges hold at all times.
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dualgrasp.errors import InputError
from dualgrasp.io.importers import ImportedScene
from dualgrasp.scene import Observation, Workspace, make_view, validate_intrinsics

__all__ = ["CameraTopics", "import_rosbag", "decode_color", "decode_depth", "ROSBAGS_MISSING"]

log = logging.getLogger(__name__)

ROSBAGS_MISSING = "reading ROS bags needs the 'rosbags' package: pip install 'dualgrasp[ros]'"

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
TF_TOPICS = ("/tf_static", "/tf")
#: Colour encodings: channels and channel order.
COLOR_ENCODINGS = {"rgb8": (3, "rgb"), "bgr8": (3, "bgr"), "rgba8": (4, "rgb"), "bgra8": (4, "bgr"),
                   "mono8": (1, "mono")}
#: Depth encodings: numpy type and metres per unit.
DEPTH_ENCODINGS = {"16uc1": (np.uint16, 0.001), "mono16": (np.uint16, 0.001), "32fc1": (np.float32, 1.0)}
#: How many TF frame names an error message lists.
MAX_LISTED_FRAMES = 40


@dataclass(frozen=True)
class CameraTopics:
    """The topics of one camera in a bag.

    Attributes:
        color: ``sensor_msgs/Image`` (rgb8, bgr8, rgba8, bgra8, mono8) or
            ``sensor_msgs/CompressedImage`` (jpeg or png) topic.
        depth: ``sensor_msgs/Image`` topic, ``16UC1``/``mono16`` millimetres or
            ``32FC1`` metres, registered to the colour image.
        info: ``sensor_msgs/CameraInfo`` topic of the colour image; default: the
            colour topic's sibling ``camera_info`` (``/cam/color/image_raw`` ->
            ``/cam/color/camera_info``; a trailing ``/compressed`` is dropped first).
        name: Camera name in the scene; default: the colour topic's first component
            (``/cam_left/color/image_raw`` -> ``cam_left``).
    """

    color: str
    depth: str
    info: str | None = None
    name: str | None = None

    def info_topic(self) -> str:
        """The CameraInfo topic, given or derived from the colour topic."""
        if self.info:
            return self.info
        parts = self.color.rstrip("/").split("/")
        if len(parts) > 2 and parts[-1] == "compressed":
            parts = parts[:-1]
        return "/".join(parts[:-1] + ["camera_info"])

    def camera_name(self) -> str:
        """The camera name, given or derived from the colour topic."""
        if self.name:
            return self.name
        parts = [p for p in self.color.split("/") if p]
        return parts[0] if parts else self.color


@dataclass
class _Stream:
    """Times of the messages of one topic (filled by the first pass over the bag).

    ``stamps``, ``logtimes`` (ns) and ``dups`` (how many earlier messages of the topic
    share the receive time) are sorted by stamp.
    """

    topic: str
    msgtype: str
    connections: list
    stamps: np.ndarray
    logtimes: np.ndarray
    dups: np.ndarray

    def nearest(self, t: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        """Index (into the sorted arrays) and |gap| in ns of the message stamped nearest each ``t``."""
        t = np.asarray(t, dtype=np.int64)
        hi = np.clip(np.searchsorted(self.stamps, t), 0, len(self.stamps) - 1)
        lo = np.clip(hi - 1, 0, len(self.stamps) - 1)
        gap_hi = np.abs(self.stamps[hi] - t)
        gap_lo = np.abs(self.stamps[lo] - t)
        take_lo = gap_lo <= gap_hi
        return np.where(take_lo, lo, hi), np.where(take_lo, gap_lo, gap_hi)


def _fmt_topics(topics: dict) -> str:
    if not topics:
        return "none"
    return ", ".join(f"{name} ({info.msgtype})" for name, info in sorted(topics.items()))


def _fmt_frames(frames: set[str]) -> str:
    if not frames:
        return "none"
    names = sorted(frames)
    more = f" ... ({len(names) - MAX_LISTED_FRAMES} more)" if len(names) > MAX_LISTED_FRAMES else ""
    return ", ".join(names[:MAX_LISTED_FRAMES]) + more


def _strip_frame(frame: str) -> str:
    return frame.lstrip("/")


# --- header stamps straight from the serialised bytes ----------------------------------------------------

def _raw_header(raw: bytes | memoryview, is2: bool) -> tuple[int, str] | None:
    """(stamp ns, frame_id) of a message that starts with a ``std_msgs/Header``.

    ROS 1: ``uint32 seq, uint32 sec, uint32 nsec, string``; CDR: 4 bytes encapsulation,
    ``int32 sec, uint32 nanosec, string`` (length counts the NUL). Reading the header
    alone spares deserialising every image of a long bag. ``None`` if it does not parse.
    """
    try:
        if is2:
            if len(raw) < 16:
                return None
            endian = "<" if raw[1] & 1 else ">"
            sec, nsec, n = struct.unpack_from(endian + "iII", raw, 4)
            frame = bytes(raw[16:16 + max(n - 1, 0)])
        else:
            _, sec, nsec, n = struct.unpack_from("<IIII", raw, 0)
            frame = bytes(raw[16:16 + n])
        if nsec >= 1_000_000_000 or len(frame) != max(n - (1 if is2 else 0), 0):
            return None
        return sec * 1_000_000_000 + nsec, frame.decode("utf-8", errors="replace")
    except struct.error:
        return None


def _stamp_of(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


# --- image decoding ---------------------------------------------------------------------------------------

def _raw_pixels(msg, channels: int, dtype, what: str, path, field: str) -> np.ndarray:
    """(H, W, C) array of a ``sensor_msgs/Image``, honouring ``step`` padding and ``is_bigendian``."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    dt = np.dtype(dtype)
    row = w * channels * dt.itemsize
    data = np.frombuffer(memoryview(msg.data).cast("B"), dtype=np.uint8) if not isinstance(msg.data, np.ndarray) \
        else msg.data.reshape(-1).view(np.uint8)
    if h <= 0 or w <= 0:
        raise InputError(f"{what} is empty ({w}x{h})", path=path, field=field)
    if step < row:
        raise InputError(f"{what}: step {step} is less than width x bytes per pixel = {row}", path=path, field=field)
    need = step * (h - 1) + row
    if data.size < need:
        raise InputError(f"{what}: {data.size} bytes of data, expected {step} x {h} = {step * h}", path=path,
                         field=field)
    if data.size < step * h:  # the last row's padding may be left out
        data = np.concatenate([data, np.zeros(step * h - data.size, dtype=np.uint8)])
    rows = data[:step * h].reshape(h, step)[:, :row]
    order = ">" if msg.is_bigendian else "<"
    pixels = np.ascontiguousarray(rows).view(dt.newbyteorder(order) if dt.itemsize > 1 else dt)
    return pixels.reshape(h, w, channels).astype(dt.newbyteorder("="), copy=False)


def decode_color(msg, msgtype: str, *, path=None, field: str = "color") -> np.ndarray:
    """A colour ``sensor_msgs/Image`` or ``CompressedImage`` -> (H, W, 3) uint8 RGB.

    Raises:
        InputError: for an unsupported encoding or malformed data.
    """
    import cv2

    if msgtype == COMPRESSED:
        buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
        if img is None:
            raise InputError(f"cannot decode the CompressedImage (format {msg.format!r}); expected jpeg or png",
                             path=path, field=field)
        if img.dtype == np.uint16:
            img = (img >> 8).astype(np.uint8)
        if img.dtype != np.uint8:
            raise InputError(f"CompressedImage decodes to {img.dtype}, expected 8-bit colour", path=path, field=field)
        if img.ndim == 2:
            return np.ascontiguousarray(np.repeat(img[:, :, None], 3, axis=2))
        # OpenCV decodes colour as BGR(A), whatever the format string says.
        return np.ascontiguousarray(img[:, :, 2::-1])
    enc = str(msg.encoding).strip().lower()
    if enc not in COLOR_ENCODINGS:
        raise InputError(f"colour encoding {msg.encoding!r} is not supported; expected one of "
                         f"{', '.join(COLOR_ENCODINGS)} or a CompressedImage topic", path=path, field=field)
    channels, order = COLOR_ENCODINGS[enc]
    px = _raw_pixels(msg, channels, np.uint8, f"{msg.encoding} image", path, field)
    if order == "mono":
        return np.ascontiguousarray(np.repeat(px, 3, axis=2))
    rgb = px[:, :, :3] if order == "rgb" else px[:, :, 2::-1]
    return np.ascontiguousarray(rgb)


def decode_depth(msg, msgtype: str, *, path=None, field: str = "depth") -> tuple[np.ndarray, str]:
    """A depth ``sensor_msgs/Image`` -> ((H, W) float32 metres, normalised encoding).

    ``16UC1``/``mono16`` are millimetres, ``32FC1`` metres (NaN/inf: no depth).

    Raises:
        InputError: for a CompressedImage, an unsupported encoding or malformed data.
    """
    if msgtype != IMAGE:
        raise InputError(f"depth must be a sensor_msgs/Image (16UC1 mm or 32FC1 m), got {msgtype}", path=path,
                         field=field)
    enc = str(msg.encoding).strip().lower()
    if enc not in DEPTH_ENCODINGS:
        raise InputError(f"depth encoding {msg.encoding!r} is not supported; expected 16UC1 (millimetres), "
                         "mono16 (millimetres) or 32FC1 (metres)", path=path, field=field)
    dtype, scale = DEPTH_ENCODINGS[enc]
    px = _raw_pixels(msg, 1, dtype, f"{msg.encoding} depth image", path, field)[:, :, 0]
    depth = px.astype(np.float32) * np.float32(scale) if scale != 1.0 else px.astype(np.float32)
    return depth, "16uc1" if dtype is np.uint16 else enc


# --- TF -----------------------------------------------------------------------------------------------------

def _transform_matrix(tf) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    q = tf.rotation
    quat_xyzw = np.array([q.x, q.y, q.z, q.w], dtype=float)
    t = np.array([tf.translation.x, tf.translation.y, tf.translation.z], dtype=float)
    if not (np.all(np.isfinite(quat_xyzw)) and np.all(np.isfinite(t))) or np.linalg.norm(quat_xyzw) < 1e-9:
        raise ValueError(f"invalid transform (translation {t.tolist()}, quaternion xyzw {quat_xyzw.tolist()})")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(quat_xyzw).as_matrix()
    T[:3, 3] = t
    return T


class _TfTree:
    """TF edges parent -> child: ``T_parent_child`` maps child-frame points into the parent frame."""

    def __init__(self) -> None:
        self.static: dict[str, tuple[str, np.ndarray]] = {}
        self.dynamic: dict[tuple[str, str], tuple[list[int], list[np.ndarray]]] = {}

    def add(self, parent: str, child: str, stamp: int, T: np.ndarray, static: bool) -> None:
        if static:
            self.static[child] = (parent, T)  # a later static message replaces an earlier one
        else:
            stamps, mats = self.dynamic.setdefault((parent, child), ([], []))
            stamps.append(stamp)
            mats.append(T)

    def __bool__(self) -> bool:
        return bool(self.static or self.dynamic)

    def frames(self) -> set[str]:
        out = set()
        for child, (parent, _) in self.static.items():
            out |= {child, parent}
        for parent, child in self.dynamic:
            out |= {child, parent}
        return out

    def parent(self, child: str, t: int) -> tuple[str, np.ndarray, int] | None:
        """(parent, T_parent_child, |gap| ns to the sample used, 0 for static) or None at a root."""
        if child in self.static:
            parent, T = self.static[child]
            return parent, T, 0
        best = None
        for (parent, c), (stamps, mats) in self.dynamic.items():
            if c != child:
                continue
            gaps = np.abs(np.asarray(stamps, dtype=np.int64) - t)
            i = int(np.argmin(gaps))
            if best is None or gaps[i] < best[2]:
                best = (parent, mats[i], int(gaps[i]))
        return best

    def to_root(self, frame: str, t: int) -> tuple[str, np.ndarray, list[tuple[str, str, int]]]:
        """(root, T_root_frame, dynamic edges used with their gaps) along the chain of parents."""
        T = np.eye(4)
        seen = {frame}
        used = []
        while (edge := self.parent(frame, t)) is not None:
            parent, T_pc, gap = edge
            if parent in seen:
                raise ValueError(f"TF has a loop through {parent!r}")
            if frame not in self.static:
                used.append((parent, frame, gap))
            T = T_pc @ T
            seen.add(parent)
            frame = parent
        return frame, T, used


# --- the importer -------------------------------------------------------------------------------------------

def _check_bag_path(path: Path) -> None:
    try:
        exists = path.exists()
    except OSError as exc:
        raise InputError(f"cannot access ({exc.strerror or exc})", path=path) from exc
    if not exists:
        raise InputError("not found (expected a ROS 1 .bag file or a ROS 2 bag directory)", path=path)
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise InputError("not a ROS 2 bag directory (no metadata.yaml)", path=path)
        return
    if path.suffix in (".bag", ".db3", ".mcap"):
        return
    try:
        with path.open("rb") as fh:
            magic = fh.read(13)
    except OSError as exc:
        raise InputError(f"cannot read ({exc.strerror or exc})", path=path) from exc
    if magic.startswith(b"#ROSBAG"):
        raise InputError("looks like a ROS 1 bag but is not named *.bag; rename it to end in .bag", path=path)
    raise InputError("expected a ROS 1 .bag file, a ROS 2 bag directory or its .db3/.mcap file", path=path)


def _resolve_topic(topic: str, topics: dict, path: Path, field: str, *, expect: tuple[str, ...],
                   hint: str = "") -> str:
    if topic not in topics and not topic.startswith("/") and "/" + topic in topics:
        topic = "/" + topic
    if topic not in topics:
        raise InputError(f"topic {topic!r} is not in the bag{hint}; the bag holds: {_fmt_topics(topics)}",
                         path=path, field=field)
    msgtype = topics[topic].msgtype
    if msgtype not in expect:
        raise InputError(f"topic {topic!r} has type {msgtype}, expected {' or '.join(expect)}", path=path,
                         field=field)
    return topic


def _pick_depth_scale(depths: list[np.ndarray], encodings: list[str]) -> float:
    """Metres per unit for 16-bit PNG depth: 1 mm for millimetre sources (exact), else
    0.1 mm, coarser (a power of ten) only if the farthest depth would not fit 16 bits."""
    if all(e == "16uc1" for e in encodings):
        return 0.001
    finite = [d[np.isfinite(d)] for d in depths]
    far = max((float(f.max()) for f in finite if f.size), default=0.0)
    scale = 1e-4
    while far / scale > 65535:
        scale *= 10
    if scale != 1e-4:
        log.warning("depth reaches %.2f m: the scene stores it at %g m per unit", far, scale)
    return scale


def import_rosbag(bag: str | Path, cameras: Sequence[CameraTopics], *, base_frame: str | None = None,
                  at: float | None = None, sync_tolerance: float = 0.02,
                  workspace: Workspace | None = None) -> ImportedScene:
    """Import one synchronised frame of every camera from a ROS 1 or ROS 2 bag.

    Args:
        bag: A ROS 1 ``.bag`` file, or a ROS 2 bag directory (or its ``.db3``/``.mcap`` file).
        cameras: The cameras' topics, at least one; the first camera's colour stream
            picks the frame.
        base_frame: TF frame to use as the scene's base frame; default: the root of the
            TF tree holding the cameras' optical frames. Without any TF in the bag a
            single camera's frame becomes the base frame (with a warning).
        at: Seconds of receive time from the bag's start: take the first camera's colour
            frame received nearest to it. Default: the first colour frame for which every
            camera has colour and depth within ``sync_tolerance``.
        sync_tolerance: Largest allowed gap, seconds, between the chosen frame's stamp
            and the stamp of every camera's colour and depth message used.
        workspace: Optional crop box in the base frame.

    Returns:
        The scene: per camera (H, W, 3) uint8 RGB, (H, W) float32 metres, the
        CameraInfo K and ``T_base_cam`` (optical frame -> base); ``depth_scale`` 0.001
        when every depth stream is in millimetres, else 1e-4.

    Raises:
        InputError: naming the bag and what is missing or wrong (a topic, with the
            topics the bag holds; a TF path, with the frames it holds; streams out of
            sync, with the gap; image sizes, encodings).
    """
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.highlevel.anyreader import AnyReaderError
        from rosbags.rosbag1 import ReaderError as ReaderError1
        from rosbags.rosbag2 import ReaderError as ReaderError2
        from rosbags.serde import SerdeError
        from rosbags.typesys import Stores, TypesysError, get_typestore
    except ImportError as exc:
        raise InputError(ROSBAGS_MISSING) from exc

    path = Path(bag)
    cameras = list(cameras)
    if not cameras:
        raise InputError("give at least one camera (colour and depth topics)", field="cameras")
    if not (isinstance(sync_tolerance, (int, float)) and math.isfinite(sync_tolerance) and sync_tolerance >= 0):
        raise InputError(f"expected a finite number of seconds >= 0, got {sync_tolerance!r}", field="sync_tolerance")
    if at is not None and not (isinstance(at, (int, float)) and math.isfinite(at) and at >= 0):
        raise InputError(f"expected a finite number of seconds >= 0, got {at!r}", field="at")
    names = [c.camera_name() for c in cameras]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise InputError(f"cameras[{names.index(n)}] and cameras[{i}] are both named {n!r} (from their colour "
                             "topics); give each a name", field=f"cameras[{i}].name")
    _check_bag_path(path)

    errors = (AnyReaderError, ReaderError1, ReaderError2, SerdeError, TypesysError, OSError, struct.error)
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except errors as exc:
        raise InputError(f"cannot read the bag ({exc})", path=path) from exc
    try:
        return _import(reader, path, cameras, names, base_frame, at, sync_tolerance, workspace, errors)
    except errors as exc:
        raise InputError(f"cannot read the bag ({type(exc).__name__}: {exc})", path=path) from exc
    finally:
        reader.close()


def _import(reader, path: Path, cameras: list[CameraTopics], names: list[str], base_frame: str | None,
            at: float | None, sync_tolerance: float, workspace: Workspace | None, errors: tuple) -> ImportedScene:
    topics = reader.topics
    is2 = reader.is2
    # Which topics, checked before any message is read.
    resolved = []
    for i, cam in enumerate(cameras):
        color = _resolve_topic(cam.color, topics, path, f"cameras[{i}].color", expect=(IMAGE, COMPRESSED))
        depth = _resolve_topic(cam.depth, topics, path, f"cameras[{i}].depth", expect=(IMAGE,))
        hint = "" if cam.info else f" (the default CameraInfo topic next to {color}; give the info topic)"
        info = _resolve_topic(CameraTopics(color, depth, cam.info).info_topic(), topics, path, f"cameras[{i}].info",
                              expect=(CAMERA_INFO,), hint=hint)
        resolved.append({"color": color, "depth": depth, "info": info})

    # Pass 1: the time of every message on these topics, from its header alone.
    wanted = sorted({t for r in resolved for t in r.values()})
    conns = {t: [c for c in reader.connections if c.topic == t] for t in wanted}
    times: dict[str, list[tuple[int, int, int]]] = {t: [] for t in wanted}
    last_log: dict[str, tuple[int, int]] = {}
    for conn, logtime, raw in reader.messages(connections=[c for cs in conns.values() for c in cs]):
        topic = conn.topic
        head = _raw_header(raw, is2)
        if head is None:
            head = (_stamp_of(_deserialize(reader, raw, conn.msgtype, path).header), "")
        stamp = head[0] or logtime
        prev = last_log.get(topic)
        dup = prev[1] + 1 if prev is not None and prev[0] == logtime else 0
        last_log[topic] = (logtime, dup)
        times[topic].append((stamp, logtime, dup))
    streams = {}
    for t in wanted:
        if not times[t]:
            raise InputError(f"topic {t!r} has no messages", path=path)
        arr = np.array(sorted(times[t]), dtype=np.int64)
        streams[t] = _Stream(t, topics[t].msgtype, conns[t], arr[:, 0], arr[:, 1], arr[:, 2])

    start = int(reader.start_time)
    ref_stream = streams[resolved[0]["color"]]
    tol_ns = int(round(sync_tolerance * 1e9))
    sync_topics = [(i, kind, r[kind]) for i, r in enumerate(resolved) for kind in ("color", "depth")]

    def gaps_for(ref_stamps: np.ndarray) -> np.ndarray:
        """(len(sync_topics), N) gaps in ns of each stream's nearest message."""
        return np.stack([streams[t].nearest(ref_stamps)[1] for _, _, t in sync_topics])

    def sync_error(ref_idx: int, gaps: np.ndarray, prefix: str) -> InputError:
        bad = [(int(g), t) for g, (_, _, t) in zip(gaps, sync_topics) if g > tol_ns]
        detail = "; ".join(f"{t} is {g / 1e6:.1f} ms from {ref_stream.topic}" for g, t in bad)
        stamp = int(ref_stream.stamps[ref_idx])
        return InputError(f"{prefix} (stamp {stamp / 1e9:.6f} s): nearest messages are out of sync: {detail}; "
                          f"the sync tolerance is {sync_tolerance * 1e3:g} ms (raise it, or pick another time with at)",
                          path=path, field="sync")

    if at is not None:
        duration = (int(reader.end_time) - start) / 1e9
        if at > duration + 1e-9:
            raise InputError(f"at={at:g} s is past the end of the bag ({duration:.3f} s long)", path=path,
                             field="at")
        ref_idx = int(np.argmin(np.abs(ref_stream.logtimes - (start + int(round(at * 1e9))))))
        gaps = gaps_for(ref_stream.stamps[ref_idx:ref_idx + 1])[:, 0]
        if np.any(gaps > tol_ns):
            raise sync_error(ref_idx, gaps, f"the {ref_stream.topic} frame nearest at={at:g} s")
    else:
        all_gaps = gaps_for(ref_stream.stamps)
        ok = np.all(all_gaps <= tol_ns, axis=0)
        if not np.any(ok):
            best = int(np.argmin(all_gaps.max(axis=0)))
            raise sync_error(best, all_gaps[:, best],
                             f"no frame of {ref_stream.topic} has every stream in sync; the best one")
        ref_idx = int(np.argmax(ok))
    ref_stamp = int(ref_stream.stamps[ref_idx])

    # Pass 2: the chosen messages.
    def fetch(topic: str, idx: int):
        s = streams[topic]
        lt, dup = int(s.logtimes[idx]), int(s.dups[idx])
        for k, (conn, _, raw) in enumerate(reader.messages(connections=s.connections, start=lt, stop=lt + 1)):
            if k == dup:
                return _deserialize(reader, raw, conn.msgtype, path)
        raise InputError(f"cannot read back the message of {topic!r} received at {lt} ns", path=path)

    chosen = []
    for i, r in enumerate(resolved):
        got = {}
        for kind in ("color", "depth", "info"):
            s = streams[r[kind]]
            idx = ref_idx if r[kind] == ref_stream.topic else int(s.nearest(ref_stamp)[0])
            got[kind] = (fetch(r[kind], idx), int(s.stamps[idx]))
        chosen.append(got)

    tree = _read_tf(reader, topics, path)
    distorted = []
    views, depths, encodings, cam_meta = [], [], [], {}
    frames = []
    for i, (cam, name, r, got) in enumerate(zip(cameras, names, resolved, chosen)):
        color_msg, depth_msg, info_msg = got["color"][0], got["depth"][0], got["info"][0]
        color = decode_color(color_msg, streams[r["color"]].msgtype, path=path, field=f"{r['color']}")
        depth, enc = decode_depth(depth_msg, streams[r["depth"]].msgtype, path=path, field=f"{r['depth']}")
        K, d = _intrinsics(info_msg, r["info"], path)
        w, h = int(info_msg.width), int(info_msg.height)
        if (color.shape[1], color.shape[0]) != (w, h):
            raise InputError(f"the colour image is {color.shape[1]}x{color.shape[0]} but its CameraInfo "
                             f"{r['info']} says {w}x{h}", path=path, field=r["color"])
        if depth.shape != color.shape[:2]:
            raise InputError(f"depth {r['depth']} is {depth.shape[1]}x{depth.shape[0]} but colour {r['color']} is "
                             f"{color.shape[1]}x{color.shape[0]}: depth must be registered to the colour image "
                             "(e.g. RealSense aligned_depth_to_color, ZED depth_registered)", path=path,
                             field=r["depth"])
        validate_intrinsics(K, w, h, field=f"{r['info']}.K", path=path)
        if np.any(d != 0):
            distorted.append(r["info"])
        frames.append(_strip_frame(str(color_msg.header.frame_id)))
        depths.append(depth)
        encodings.append(enc)
        cam_meta[name] = {**r, "frame": frames[-1], "color_stamp_ns": got["color"][1],
                          "depth_stamp_ns": got["depth"][1], "depth_encoding": str(depth_msg.encoding)}
        views.append((name, color, depth, K))
    if distorted:
        log.warning("nonzero distortion coefficients in %s are ignored: the images are assumed rectified "
                    "(use the image_rect topics)", ", ".join(distorted))

    poses, base = _poses(tree, frames, resolved, base_frame, ref_stamp, sync_tolerance, path)
    built = tuple(make_view(name, color=color, depth=depth, K=K, T_base_cam=T, scene_path=path,
                            field_prefix=f"camera {name!r}")
                  for (name, color, depth, K), T in zip(views, poses))
    depth_scale = _pick_depth_scale(depths, encodings)
    at_s = (int(ref_stream.logtimes[ref_idx]) - start) / 1e9
    log.info("%s: frame of %s at %.3f s (stamp %.6f s), %d camera(s), base frame %s", path.name, ref_stream.topic,
             at_s, ref_stamp / 1e9, len(built), base)
    meta = {"importer": "rosbag", "source": path.name, "ros_version": 2 if is2 else 1,
            "base_frame": base, "stamp_ns": ref_stamp, "stamp": ref_stamp / 1e9, "at": at_s,
            "sync_tolerance": sync_tolerance, "cameras": cam_meta,
            "depth_source": ", ".join(sorted({m["depth_encoding"] for m in cam_meta.values()}))}
    return ImportedScene(Observation(built, workspace, meta), depth_scale, meta, {})


def _deserialize(reader, raw, msgtype: str, path: Path):
    try:
        return reader.deserialize(raw, msgtype)
    except KeyError as exc:  # the typestore lacks the type
        raise InputError(f"the bag carries no definition of {msgtype} and rosbags does not know it", path=path
                         ) from exc


def _intrinsics(info, topic: str, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """K (3, 3) and the distortion coefficients of a CameraInfo (``k``/``d`` in ROS 2, ``K``/``D`` in ROS 1)."""
    k = getattr(info, "k", None)
    k = getattr(info, "K", None) if k is None else k
    d = getattr(info, "d", None)
    d = getattr(info, "D", None) if d is None else d
    if k is None:
        raise InputError("CameraInfo has no K field", path=path, field=topic)
    k = np.asarray(k, dtype=float).reshape(-1)
    if k.size != 9:
        raise InputError(f"CameraInfo K has {k.size} values, expected 9", path=path, field=topic)
    if int(info.width) <= 0 or int(info.height) <= 0:
        raise InputError(f"CameraInfo has no image size ({info.width}x{info.height}); is the camera calibrated?",
                         path=path, field=topic)
    d = np.zeros(0) if d is None else np.asarray(d, dtype=float).reshape(-1)
    return k.reshape(3, 3), d


def _read_tf(reader, topics: dict, path: Path) -> _TfTree:
    tree = _TfTree()
    for topic in TF_TOPICS:
        if topic not in topics or topics[topic].msgtype not in TF_TYPES:
            continue
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, logtime, raw in reader.messages(connections=conns):
            msg = _deserialize(reader, raw, conn.msgtype, path)
            for tf in msg.transforms:
                parent, child = _strip_frame(str(tf.header.frame_id)), _strip_frame(str(tf.child_frame_id))
                try:
                    T = _transform_matrix(tf.transform)
                except ValueError as exc:
                    raise InputError(f"{parent} -> {child}: {exc}", path=path, field=topic) from exc
                tree.add(parent, child, _stamp_of(tf.header) or logtime, T, static=topic == "/tf_static")
    return tree


def _poses(tree: _TfTree, frames: list[str], resolved: list[dict], base_frame: str | None, t: int,
           sync_tolerance: float, path: Path) -> tuple[list[np.ndarray], str]:
    """T_base_cam per camera and the base frame's name."""
    if base_frame is not None:
        base_frame = _strip_frame(base_frame)
    if not tree:
        if len(frames) == 1 and base_frame in (None, frames[0]):
            log.warning("the bag has no /tf or /tf_static: the base frame is the camera frame (z forward, not up)")
            return [np.eye(4)], frames[0] or "camera"
        need = "the cameras cannot be put in one base frame" if len(frames) > 1 else \
            f"there is no pose of camera frame {frames[0]!r} in base frame {base_frame!r}"
        raise InputError(f"the bag has no /tf or /tf_static, so {need}", path=path, field="tf")
    held = tree.frames()
    for f, r in zip(frames, resolved):
        if not f:
            raise InputError("the colour image has no header.frame_id, so its pose cannot be looked up in TF",
                             path=path, field=r["color"])
        if f not in held:
            raise InputError(f"camera frame {f!r} (of {r['color']}) is not in the bag's TF; the bag's /tf and "
                             f"/tf_static hold frames: {_fmt_frames(held)}", path=path, field="tf")
    if base_frame is not None and base_frame not in held:
        raise InputError(f"no TF path from base frame {base_frame!r} to camera frame {frames[0]!r} (of "
                         f"{resolved[0]['color']}): {base_frame!r} is not in the bag's TF; the bag's /tf and "
                         f"/tf_static hold frames: {_fmt_frames(held)}", path=path, field="tf")
    try:
        chains = [tree.to_root(f, t) for f in frames]
        base_chain = None if base_frame is None else tree.to_root(base_frame, t)
    except ValueError as exc:
        raise InputError(str(exc), path=path, field="tf") from exc
    if base_frame is None:
        roots = {root for root, _, _ in chains}
        if len(roots) > 1:
            per = ", ".join(f"{f} -> {root}" for f, (root, _, _) in zip(frames, chains))
            raise InputError(f"the camera frames lie in separate TF trees ({per}); none connects all cameras",
                             path=path, field="tf")
        base_frame = roots.pop()
        base_chain = (base_frame, np.eye(4), [])
    base_root, T_root_base, base_used = base_chain
    for f, r, (root, _, _) in zip(frames, resolved, chains):
        if root != base_root:
            raise InputError(f"no TF path from base frame {base_frame!r} to camera frame {f!r} (of {r['color']}): "
                             f"they lie in separate TF trees (roots {base_root!r} and {root!r}); the bag's /tf "
                             f"and /tf_static hold frames: {_fmt_frames(held)}", path=path, field="tf")
    poses = []
    warned = set()
    for _, T_root_cam, used in chains:
        for parent, child, gap in used + base_used:
            if gap > sync_tolerance * 1e9 and (parent, child) not in warned:
                warned.add((parent, child))
                log.warning("the /tf sample %s -> %s nearest the frame is %.1f ms away (no interpolation)",
                            parent, child, gap / 1e6)
        poses.append(np.linalg.inv(T_root_base) @ T_root_cam)
    return poses, base_frame
