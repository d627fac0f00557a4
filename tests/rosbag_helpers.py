"""Write ROS 1 / ROS 2 bags from an Observation with rosbags' own writers (shared by the rosbag tests).

:func:`write_scene_bag` writes, per camera ``<cam>``, the topics ``/<cam>/color/image_raw``
(``.../image_raw/compressed`` for png/jpeg), ``/<cam>/depth/image_raw`` and
``/<cam>/color/camera_info``, plus ``/tf_static`` with the chain
``base_link -> <cam>_link -> <cam>_color_optical_frame`` (``T_base_cam`` split into two
rigid parts, so the importer really composes the chain).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from dualgrasp.scene import Observation

__all__ = ["write_scene_bag", "split_pose", "mcap_writable", "BASE_FRAME", "DYNAMIC_TF_STEP", "START_S"]

BASE_FRAME = "base_link"
#: With ``dynamic_tf``, frame k's base_link -> <cam>_link sample is shifted by k times this along base x (m).
DYNAMIC_TF_STEP = 0.01
#: Stamp of the first frame, seconds (a wall-clock-like time).
START_S = 1_700_000_000.0

TF_MSG_ROS1 = "geometry_msgs/TransformStamped[] transforms\n"


def mcap_writable() -> bool:
    """Whether the installed rosbags can write mcap ROS 2 bags (0.11 on)."""
    try:
        from rosbags.rosbag2 import StoragePlugin  # noqa: F401
    except ImportError:
        return False
    return True


def split_pose(T_base_cam: np.ndarray, index: int) -> tuple[np.ndarray, np.ndarray]:
    """Two rigid transforms (T_base_link, T_link_optical) whose product is ``T_base_cam``."""
    T_base_link = np.eye(4)
    T_base_link[:3, :3] = Rotation.from_euler("zyx", [0.3 + 0.4 * index, -0.2, 0.1]).as_matrix()
    T_base_link[:3, 3] = T_base_cam[:3, 3] + np.array([0.05, -0.03, 0.02])
    return T_base_link, np.linalg.inv(T_base_link) @ T_base_cam


def _typestore(ros_version: int):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if ros_version == 1:
        ts = get_typestore(Stores.ROS1_NOETIC)
        if "tf2_msgs/msg/TFMessage" not in ts.types:  # the noetic store has no tf2_msgs
            ts.register(get_types_from_msg(TF_MSG_ROS1, "tf2_msgs/msg/TFMessage"))
        return ts
    return get_typestore(Stores.ROS2_HUMBLE)


def _pick(values: Sequence, i: int):
    return values[i % len(values)]


def write_scene_bag(
    path: str | Path,
    observation: Observation,
    *,
    ros_version: int = 2,
    storage: str = "sqlite3",
    frames: int = 3,
    period: float = 0.1,
    depth_delay: float | dict[str, float] = 0.005,
    receive_latency: float = 0.002,
    color_encodings: Sequence[str] = ("rgb8", "png"),
    depth_encodings: Sequence[str] = ("16UC1", "32FC1"),
    info_size: dict[str, tuple[int, int]] | None = None,
    depth_stride: dict[str, int] | None = None,
    row_padding: int = 0,
    bigendian: bool = False,
    distortion: bool = False,
    tf: bool = True,
    dynamic_tf: bool = False,
    zero_stamps: bool = False,
) -> dict[str, dict[str, str]]:
    """Write ``observation`` as a bag: every view repeated ``frames`` times, ``period`` s apart.

    Args:
        path: A ``.bag`` file (ROS 1) or a bag directory (ROS 2); must not exist.
        ros_version: 1 or 2.
        storage: ROS 2 storage plugin, ``"sqlite3"`` or ``"mcap"``.
        depth_delay: Depth stamp minus colour stamp, seconds (one value, or per camera).
        receive_latency: Bag receive time minus header stamp, seconds.
        color_encodings: Per camera (cycled): an Image encoding (rgb8, bgr8, rgba8, bgra8,
            mono8) or ``png``/``jpeg`` for a CompressedImage.
        depth_encodings: Per camera (cycled): ``16UC1``/``mono16`` (mm) or ``32FC1`` (m).
        info_size: Per camera, a (width, height) to put in CameraInfo instead of the real one.
        depth_stride: Per camera, keep every n-th depth pixel (an unregistered depth image).
        row_padding: Bytes of padding at the end of every raw image row.
        bigendian: Write multi-byte depth big-endian.
        distortion: Put nonzero distortion coefficients in CameraInfo.
        tf: Write ``/tf_static`` (else no TF at all).
        dynamic_tf: Put the base_link -> <cam>_link edges on ``/tf``, one sample per frame,
            frame k's shifted by ``k * DYNAMIC_TF_STEP`` along base x.
        zero_stamps: Leave every image and CameraInfo header stamp at zero (receive time only).

    Returns:
        ``{camera name: {"color", "depth", "info", "frame"}}`` topic and optical frame names.
    """
    path = Path(path)
    ts = _typestore(ros_version)
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    Image, Compressed = T["sensor_msgs/msg/Image"], T["sensor_msgs/msg/CompressedImage"]
    Info, Roi = T["sensor_msgs/msg/CameraInfo"], T["sensor_msgs/msg/RegionOfInterest"]
    TFMessage, TransformStamped = T["tf2_msgs/msg/TFMessage"], T["geometry_msgs/msg/TransformStamped"]
    Transform, Vector3, Quaternion = (T["geometry_msgs/msg/Transform"], T["geometry_msgs/msg/Vector3"],
                                      T["geometry_msgs/msg/Quaternion"])
    up = ros_version == 1  # ROS 1 CameraInfo spells its matrices D, K, R, P

    def header(stamp_ns: int, frame: str):
        time = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
        return Header(seq=0, stamp=time, frame_id=frame) if up else Header(stamp=time, frame_id=frame)

    def raw_image(hdr, arr: np.ndarray, encoding: str, big: bool = False):
        h, w = arr.shape[:2]
        a = arr.astype(arr.dtype.newbyteorder(">" if big else "<"))
        rows = a.reshape(h, -1).view(np.uint8).reshape(h, -1)
        if row_padding:
            rows = np.concatenate([rows, np.full((h, row_padding), 0xAB, np.uint8)], axis=1)
        return Image(header=hdr, height=h, width=w, encoding=encoding, is_bigendian=int(big), step=rows.shape[1],
                     data=np.ascontiguousarray(rows).reshape(-1))

    def tf_msg(edges: list[tuple[str, str, np.ndarray]], stamp_ns: int):
        out = []
        for parent, child, M in edges:
            q = Rotation.from_matrix(M[:3, :3]).as_quat()  # xyzw
            tr = Transform(translation=Vector3(x=M[0, 3], y=M[1, 3], z=M[2, 3]),
                           rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
            out.append(TransformStamped(header=header(stamp_ns, parent), child_frame_id=child, transform=tr))
        return TFMessage(transforms=out)

    start_ns = int(round(START_S * 1e9))
    period_ns = int(round(period * 1e9))
    lat_ns = int(round(receive_latency * 1e9))
    records: list[tuple[int, str, str, object]] = []  # (receive time, topic, type, message)
    topics: dict[str, dict[str, str]] = {}
    static_edges, dynamic_edges = [], []
    for i, view in enumerate(observation.views):
        cam = view.name
        enc = _pick(color_encodings, i)
        denc = _pick(depth_encodings, i)
        compressed = enc in ("png", "jpeg")
        color_topic = f"/{cam}/color/image_raw" + ("/compressed" if compressed else "")
        names = {"color": color_topic, "depth": f"/{cam}/depth/image_raw", "info": f"/{cam}/color/camera_info",
                 "frame": f"{cam}_color_optical_frame"}
        topics[cam] = names
        T_base_link, T_link_opt = split_pose(np.asarray(view.T_base_cam, dtype=float), i)
        (dynamic_edges if dynamic_tf else static_edges).append((BASE_FRAME, f"{cam}_link", T_base_link))
        static_edges.append((f"{cam}_link", names["frame"], T_link_opt))

        rgb = np.asarray(view.color)
        if compressed:
            ok, buf = cv2.imencode(".png" if enc == "png" else ".jpg", np.ascontiguousarray(rgb[:, :, ::-1]))
            assert ok
            color_payload = ("sensor_msgs/msg/CompressedImage", buf.reshape(-1))
        else:
            conv = {"rgb8": rgb, "bgr8": rgb[:, :, ::-1],
                    "rgba8": np.concatenate([rgb, np.full(rgb.shape[:2] + (1,), 255, np.uint8)], axis=2),
                    "bgra8": np.concatenate([rgb[:, :, ::-1], np.full(rgb.shape[:2] + (1,), 255, np.uint8)], axis=2),
                    "mono8": cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)[:, :, None]}[enc]
            color_payload = ("sensor_msgs/msg/Image", np.ascontiguousarray(conv))
        depth_m = np.asarray(view.depth, dtype=np.float32)
        stride = (depth_stride or {}).get(cam, 1)
        depth_m = depth_m[::stride, ::stride]
        if denc.upper() in ("16UC1", "MONO16"):
            depth_arr = np.rint(depth_m * 1000.0).clip(0, 65535).astype(np.uint16)
        else:
            depth_arr = depth_m.astype(np.float32)
        w, h = (info_size or {}).get(cam, (view.width, view.height))
        K = np.asarray(view.camera.K, dtype=float)
        P = np.hstack([K, np.zeros((3, 1))])
        d = np.array([0.1, -0.05, 0.001, 0.002, 0.0]) if distortion else np.zeros(5)
        delay = depth_delay.get(cam, 0.005) if isinstance(depth_delay, dict) else depth_delay
        delay_ns = int(round(delay * 1e9))
        for k in range(frames):
            stamp = start_ns + k * period_ns
            cstamp, dstamp = (0, 0) if zero_stamps else (stamp, stamp + delay_ns)
            hdr = header(cstamp, names["frame"])
            if color_payload[0] == "sensor_msgs/msg/CompressedImage":
                cmsg = Compressed(header=hdr, format=f"rgb8; {enc} compressed bgr8", data=color_payload[1])
            else:
                cmsg = raw_image(hdr, color_payload[1], enc)
            records.append((stamp + lat_ns, color_topic, color_payload[0], cmsg))
            dmsg = raw_image(header(dstamp, names["frame"]), depth_arr, denc, bigendian)
            records.append((stamp + delay_ns + lat_ns, names["depth"], "sensor_msgs/msg/Image", dmsg))
            fields = {("D" if up else "d"): d, ("K" if up else "k"): K.reshape(-1),
                      ("R" if up else "r"): np.eye(3).reshape(-1), ("P" if up else "p"): P.reshape(-1)}
            imsg = Info(header=header(cstamp, names["frame"]), height=h, width=w, distortion_model="plumb_bob",
                        binning_x=0, binning_y=0,
                        roi=Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False), **fields)
            records.append((stamp + lat_ns, names["info"], "sensor_msgs/msg/CameraInfo", imsg))
    if tf:
        records.append((start_ns, "/tf_static", "tf2_msgs/msg/TFMessage", tf_msg(static_edges, start_ns)))
        for k in range(frames if dynamic_tf else 0):
            stamp = start_ns + k * period_ns
            shifted = []
            for parent, child, M in dynamic_edges:
                M = M.copy()
                M[0, 3] += k * DYNAMIC_TF_STEP
                shifted.append((parent, child, M))
            records.append((stamp + 1, "/tf", "tf2_msgs/msg/TFMessage", tf_msg(shifted, stamp)))
    records.sort(key=lambda r: r[0])
    _write(path, ros_version, storage, ts, records)
    return topics


def _write(path: Path, ros_version: int, storage: str, ts, records) -> None:
    types = {}
    for _, topic, msgtype, _ in records:
        types.setdefault(topic, msgtype)
    if ros_version == 1:
        from rosbags.rosbag1 import Writer

        with Writer(path) as writer:
            conns = {t: writer.add_connection(t, m, typestore=ts, latching=1 if t == "/tf_static" else None)
                     for t, m in types.items()}
            for logtime, topic, msgtype, msg in records:
                writer.write(conns[topic], logtime, ts.serialize_ros1(msg, msgtype))
        return
    from rosbags.rosbag2 import Writer

    if mcap_writable():
        from rosbags.rosbag2 import StoragePlugin

        plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
        writer = Writer(path, version=9, storage_plugin=plugin)
    elif storage == "sqlite3":
        writer = Writer(path)  # rosbags < 0.11: sqlite3 only, no version argument
    else:
        raise ValueError(f"this rosbags version cannot write {storage!r} bags")
    with writer:
        conns = {t: writer.add_connection(t, m, typestore=ts) for t, m in types.items()}
        for logtime, topic, msgtype, msg in records:
            writer.write(conns[topic], logtime, ts.serialize_cdr(msg, msgtype))
