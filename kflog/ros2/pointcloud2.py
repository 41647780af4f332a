"""``sensor_msgs/msg/PointCloud2`` to arrays and back, in any common field layout.

Decoding reads x, y, z (float32, or float64) at their offsets with any ``point_step``
(padding included) and any ``row_step``, organised (height > 1) or not, and the colour
when there is one: a packed ``rgb`` (float32 or uint32, 0x00RRGGBB), a packed ``rgba``
(0xAARRGGBB), or separate ``r``, ``g``, ``b`` (, ``a``) uint8 fields. Other fields
(intensity, ring, ...) are ignored. Points with a non-finite coordinate (NaN pixels of a
depth image) are dropped. Big-endian clouds are refused: no common driver writes them.

Encoding (for ``kflog export ros2``) writes one of the layouts in ``CLOUD_LAYOUTS``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from kflog.constants import CLOUD_LAYOUT_NAMES
from kflog.errors import InputError, shown

#: PointField datatype codes (sensor_msgs/msg/PointField) -> numpy type.
DATATYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4",
                             8: "f8"}
_NAMES = {1: "INT8", 2: "UINT8", 3: "INT16", 4: "UINT16", 5: "INT32", 6: "UINT32",
          7: "FLOAT32", 8: "FLOAT64"}
FLOAT32, UINT32, UINT8 = 7, 6, 2


@dataclass(frozen=True)
class Cloud:
    """A decoded cloud.

    Attributes
    ----------
    points : array of shape (n, 3), float64
        Finite points in ``frame_id`` (m).
    colors : array of shape (n, 4), uint8, or None
        r, g, b, a of each point, when the cloud has colour.
    frame_id : str
    stamp_ns : int
        Header stamp (ns).
    width, height : int
        The message's layout (height 1 = unorganised).
    n_dropped : int
        Points dropped for a non-finite coordinate.
    """

    points: np.ndarray
    colors: np.ndarray | None
    frame_id: str
    stamp_ns: int
    width: int
    height: int
    n_dropped: int


def stamp_ns(stamp: Any) -> int:
    """ns of a ``builtin_interfaces/msg/Time``."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _field_map(msg: Any, where: str) -> dict[str, tuple[int, int, int]]:
    """name -> (offset, datatype, count), checked against ``point_step``."""
    out = {}
    for f in msg.fields:
        if f.datatype not in DATATYPES:
            raise InputError(f"{where}: field {f.name!r} has unknown PointField datatype "
                             f"{f.datatype}")
        size = np.dtype(DATATYPES[f.datatype]).itemsize * max(int(f.count), 1)
        if f.offset + size > msg.point_step:
            raise InputError(f"{where}: field {f.name!r} (offset {f.offset}, {size} bytes) "
                             f"does not fit in point_step {msg.point_step}")
        out[f.name] = (int(f.offset), int(f.datatype), int(f.count))
    return out


def _colors(rec: np.ndarray, fields: dict[str, tuple[int, int, int]]) -> np.ndarray | None:
    n = len(rec)
    for name, has_alpha in (("rgba", True), ("rgb", False)):
        if name in fields and fields[name][1] in (FLOAT32, UINT32):
            v = np.ascontiguousarray(rec[name]).view(np.uint32)
            out = np.empty((n, 4), dtype=np.uint8)
            out[:, 0] = (v >> 16) & 0xFF
            out[:, 1] = (v >> 8) & 0xFF
            out[:, 2] = v & 0xFF
            out[:, 3] = (v >> 24) & 0xFF if has_alpha else 255
            return out
    if all(c in fields and fields[c][1] == UINT8 for c in "rgb"):
        out = np.full((n, 4), 255, dtype=np.uint8)
        for i, c in enumerate("rgba"):
            if c in fields and fields[c][1] == UINT8:
                out[:, i] = rec[c]
        return out
    return None


def decode(msg: Any, where: str) -> Cloud:
    """Decode a PointCloud2 message (a rosbags message object).

    Parameters
    ----------
    msg : sensor_msgs/msg/PointCloud2
    where : str
        Names the bag, topic and time in errors.

    Raises
    ------
    InputError
        On a big-endian cloud, missing or non-float x/y/z, a field outside
        ``point_step``, or too little data for the declared size.
    """
    if msg.is_bigendian:
        raise InputError(f"{where}: the cloud is big-endian (is_bigendian = true); kflog reads "
                         "little-endian PointCloud2 only, as every common driver writes")
    fields = _field_map(msg, where)
    missing = [c for c in "xyz" if c not in fields]
    if missing:
        have = ", ".join(f"{shown(n)} ({_NAMES[d]})" for n, (_, d, _) in fields.items()) or "none"
        raise InputError(f"{where}: the cloud has no {', '.join(missing)} field(s); its fields "
                         f"are {have}")
    for c in "xyz":
        if fields[c][1] not in (FLOAT32, 8) or fields[c][2] > 1:
            raise InputError(f"{where}: field {c!r} is {_NAMES[fields[c][1]]} x "
                             f"{fields[c][2]}; kflog needs FLOAT32 (or FLOAT64) coordinates")
    width, height, step = int(msg.width), int(msg.height), int(msg.point_step)
    row = int(msg.row_step) if msg.row_step else width * step
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if row < width * step:
        raise InputError(f"{where}: the cloud's row_step {row} is less than width x "
                         f"point_step = {width} x {step} = {width * step} bytes")
    if len(data) < row * height:
        raise InputError(f"{where}: the cloud declares {height} x {width} points of "
                         f"{step} bytes (row_step {row}) but holds {len(data)} bytes")
    used = {n: v for n, v in fields.items()
            if n in ("x", "y", "z", "rgb", "rgba", "r", "g", "b", "a") and v[2] <= 1}
    dtype = np.dtype({"names": list(used), "formats": ["<" + DATATYPES[d] for _, d, _ in
                                                       used.values()],
                      "offsets": [o for o, _, _ in used.values()], "itemsize": step})
    rows = data[:row * height].reshape(height, row)[:, :width * step]
    rec = np.frombuffer(np.ascontiguousarray(rows).reshape(-1), dtype=dtype)
    pts = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(float)
    ok = np.isfinite(pts).all(axis=1)
    colors = _colors(rec, used)
    return Cloud(points=pts[ok], colors=None if colors is None else colors[ok],
                 frame_id=str(msg.header.frame_id), stamp_ns=stamp_ns(msg.header.stamp),
                 width=width, height=height, n_dropped=int((~ok).sum()))


@dataclass(frozen=True)
class CloudLayout:
    """A PointCloud2 field layout: the fields after x, y, z and the point size.

    Attributes
    ----------
    name : str
    color : {"", "rgb", "rgba"}
        Packed colour field, if any (``rgb`` as float32, ``rgba`` as uint32).
    color_offset : int
    intensity : bool
        A float32 ``intensity`` field at offset 12 (then no colour).
    point_step : int
    """

    name: str
    color: str
    color_offset: int
    intensity: bool
    point_step: int


#: Layouts real drivers write: plain xyz; RealSense / Kinect ``xyz + rgb`` (16 bytes);
#: PCL's padded PointXYZRGB (rgb at 16, 32 bytes); Azure Kinect style ``rgba``; lidar
#: style ``intensity``.
CLOUD_LAYOUTS: dict[str, CloudLayout] = {
    "xyz": CloudLayout("xyz", "", 0, False, 12),
    "xyzrgb": CloudLayout("xyzrgb", "rgb", 12, False, 16),
    "xyzrgb-padded": CloudLayout("xyzrgb-padded", "rgb", 16, False, 32),
    "xyzrgba": CloudLayout("xyzrgba", "rgba", 12, False, 16),
    "xyzi": CloudLayout("xyzi", "", 0, True, 16),
}
if tuple(CLOUD_LAYOUTS) != CLOUD_LAYOUT_NAMES:  # kflog.constants names them for the CLI
    raise RuntimeError(f"kflog.constants.CLOUD_LAYOUT_NAMES != {tuple(CLOUD_LAYOUTS)}")


def encode(types: Any, points: np.ndarray, colors: np.ndarray | None, *, layout: CloudLayout,
           frame_id: str, stamp: int, width: int = 0, height: int = 1,
           big_endian: bool = False) -> Any:
    """Build a PointCloud2 message.

    Parameters
    ----------
    types : rosbags Typestore
    points : array of shape (n, 3)
        NaN rows allowed (invalid pixels of an organised cloud).
    colors : array of shape (n, 4), uint8, or None
        Used by the colour layouts (default light grey).
    layout : CloudLayout
    frame_id : str
    stamp : int
        Header stamp (ns).
    width, height : int
        Organised size (``width * height == n``); default ``n`` x 1.
    big_endian : bool
        Write big-endian data (only to test that readers refuse it).

    Returns
    -------
    sensor_msgs/msg/PointCloud2 (a rosbags message object)
    """
    n = len(points)
    width = width or n
    end = ">" if big_endian else "<"
    names, formats, offsets, fields = ["x", "y", "z"], [end + "f4"] * 3, [0, 4, 8], []
    if layout.color:
        names.append(layout.color)
        formats.append(end + ("f4" if layout.color == "rgb" else "u4"))
        offsets.append(layout.color_offset)
    if layout.intensity:
        names.append("intensity")
        formats.append(end + "f4")
        offsets.append(12)
    rec = np.zeros(n, dtype=np.dtype({"names": names, "formats": formats, "offsets": offsets,
                                      "itemsize": layout.point_step}))
    for i, c in enumerate("xyz"):
        rec[c] = points[:, i]
    if layout.color:
        c = np.full((n, 4), 200, dtype=np.uint8) if colors is None else colors
        packed = ((c[:, 0].astype(np.uint32) << 16) | (c[:, 1].astype(np.uint32) << 8)
                  | c[:, 2].astype(np.uint32))
        if layout.color == "rgba":
            packed |= c[:, 3].astype(np.uint32) << 24
        rec[layout.color] = packed.view(np.float32) if layout.color == "rgb" else packed
    if layout.intensity:
        rec["intensity"] = np.linalg.norm(np.nan_to_num(points), axis=1)
    pf = types.types["sensor_msgs/msg/PointField"]
    for name, fmt, off in zip(names, formats, offsets, strict=True):
        fields.append(pf(name=name, offset=off, datatype=FLOAT32 if fmt[1:] == "f4" else UINT32,
                         count=1))
    return types.types["sensor_msgs/msg/PointCloud2"](
        header=header(types, stamp, frame_id), height=height, width=width, fields=fields,
        is_bigendian=big_endian, point_step=layout.point_step,
        row_step=layout.point_step * width,
        data=np.frombuffer(rec.tobytes(), dtype=np.uint8),
        is_dense=bool(np.isfinite(points).all()))


def header(types: Any, stamp: int, frame_id: str) -> Any:
    """A ``std_msgs/msg/Header`` at ``stamp`` ns."""
    t = types.types["builtin_interfaces/msg/Time"](sec=stamp // 1_000_000_000,
                                                    nanosec=stamp % 1_000_000_000)
    return types.types["std_msgs/msg/Header"](stamp=t, frame_id=frame_id)


__all__ = ["CLOUD_LAYOUTS", "Cloud", "CloudLayout", "decode", "encode", "header", "stamp_ns"]
