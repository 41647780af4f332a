"""Encoders and decoders between kflog messages and protobuf bytes.

Poses, transforms and point clouds use the Foxglove well-known schemas so Foxglove
and Rerun show them as 3-D data; every other model is encoded with the description
derived from it (``_proto``). Every schema is stored as a FileDescriptorSet, so any
MCAP tool decodes every channel without kflog.

``foxglove.PointCloud`` has no width/height, so an organised cloud carries them as
two extra varint fields (numbers ``WIDTH_FIELD`` and ``HEIGHT_FIELD``) appended to
the message. Protobuf readers skip unknown fields, so other tools see a plain cloud.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import (
    CameraCalibration as PbCameraCalibration,
)
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage as PbCompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform as PbFrameTransform
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud as PbPointCloud
from foxglove_schemas_protobuf.Pose_pb2 import Pose as PbPose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame as PbPoseInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage as PbRawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate as PbSceneUpdate
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.message import Message
from google.protobuf.timestamp_pb2 import Timestamp
from mcap_protobuf.schema import build_file_descriptor_set

import schemas as s
from kflog.log import _proto

WIDTH_FIELD = 1000
HEIGHT_FIELD = 1001
_XYZ = ("x", "y", "z")
_RGBA = ("red", "green", "blue", "alpha")
_F32 = PackedElementField.NumericType.FLOAT32
_U8 = PackedElementField.NumericType.UINT8
_NUMPY_OF = {
    PackedElementField.NumericType.UINT8: np.uint8,
    PackedElementField.NumericType.INT8: np.int8,
    PackedElementField.NumericType.UINT16: np.uint16,
    PackedElementField.NumericType.INT16: np.int16,
    PackedElementField.NumericType.UINT32: np.uint32,
    PackedElementField.NumericType.INT32: np.int32,
    PackedElementField.NumericType.FLOAT32: np.float32,
    PackedElementField.NumericType.FLOAT64: np.float64,
}


@dataclass(frozen=True)
class Encoder:
    """How messages of one model are written: the MCAP schema and a byte encoder."""

    schema_name: str
    schema_data: bytes  # serialised FileDescriptorSet
    encode: Callable[[s.KflogMessage, int], bytes | bytearray]


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _set_stamp(stamp: Timestamp, t: int) -> None:
    """``stamp.FromNanoseconds(t)`` for t >= 0 (the writer checks), without its overhead."""
    stamp.seconds, stamp.nanos = divmod(t, 1_000_000_000)


def _set_pose(pb: PbPose, pose: s.Pose) -> None:
    pb.position.x, pb.position.y, pb.position.z = pose.position
    o = pb.orientation
    o.x, o.y, o.z, o.w = pose.orientation


def _get_pose(pb: PbPose) -> s.Pose:
    p, o = pb.position, pb.orientation
    return s.Pose(position=[p.x, p.y, p.z], orientation=[o.x, o.y, o.z, o.w])


def _encode_pose_in_frame(m: s.EndEffectorPose, t: int) -> bytes:
    pb = PbPoseInFrame(frame_id=m.frame_id)
    _set_stamp(pb.timestamp, t)
    _set_pose(pb.pose, m.pose)
    return pb.SerializeToString()


def _decode_pose_in_frame(data: bytes) -> s.EndEffectorPose:
    pb = PbPoseInFrame.FromString(data)
    return s.EndEffectorPose(frame_id=pb.frame_id, pose=_get_pose(pb.pose))


def _encode_transform(m: s.FrameTransform, t: int) -> bytes:
    pb = PbFrameTransform(parent_frame_id=m.parent_frame_id, child_frame_id=m.child_frame_id)
    _set_stamp(pb.timestamp, t)
    tr, r = pb.translation, pb.rotation
    tr.x, tr.y, tr.z = m.translation
    r.x, r.y, r.z, r.w = m.rotation
    return pb.SerializeToString()


def _decode_transform(data: bytes) -> s.FrameTransform:
    pb = PbFrameTransform.FromString(data)
    tr, r = pb.translation, pb.rotation
    return s.FrameTransform(
        parent_frame_id=pb.parent_frame_id,
        child_frame_id=pb.child_frame_id,
        translation=[tr.x, tr.y, tr.z],
        rotation=[r.x, r.y, r.z, r.w],
    )


@cache
def _cloud_fields(with_colors: bool) -> tuple[PackedElementField, ...]:
    fields = [PackedElementField(name=n, offset=4 * i, type=_F32) for i, n in enumerate(_XYZ)]
    if with_colors:
        fields += [PackedElementField(name=n, offset=12 + i, type=_U8) for i, n in enumerate(_RGBA)]
    return tuple(fields)


def _encode_cloud(m: s.PointCloud, t: int) -> bytearray:
    """foxglove.PointCloud: x, y, z float32 (+ r, g, b, a uint8), stride 12 or 16 bytes."""
    n = m.points.shape[0]
    stride = 12 if m.colors is None else 16
    fields = _cloud_fields(stride == 16)
    head = PbPointCloud(frame_id=m.frame_id, point_stride=stride, fields=fields)
    _set_stamp(head.timestamp, t)
    _set_pose(head.pose, m.pose)
    # The data field (number 6, length-delimited) is written by hand straight into the
    # output buffer: one copy of the points instead of three.
    prefix = head.SerializeToString() + b"\x32" + _varint(n * stride)
    trailer = b""
    if m.width * m.height:
        trailer = (
            _varint(WIDTH_FIELD << 3) + _varint(m.width)
            + _varint(HEIGHT_FIELD << 3) + _varint(m.height)
        )
    out = bytearray(len(prefix) + n * stride + len(trailer))
    out[: len(prefix)] = prefix
    # Copy as 32-bit words (x, y, z, rgba): twice as fast as byte columns, bit-exact.
    body = np.frombuffer(out, dtype=np.uint32, count=n * stride // 4, offset=len(prefix))
    body = body.reshape(n, stride // 4)
    body[:, :3] = m.points.view(np.uint32)
    if m.colors is not None:
        body[:, 3] = m.colors.view(np.uint32)[:, 0]
    out[len(out) - len(trailer) :] = trailer
    return out


def _read_varint(buf: memoryview, pos: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        b = buf[pos]
        pos += 1
        value |= (b & 0x7F) << shift
        if not b & 0x80:
            return value, pos
        shift += 7
        if shift > 63:
            raise ValueError("varint longer than 10 bytes")


def _split_cloud(data: bytes | memoryview) -> tuple[bytes, memoryview, dict[int, int]]:
    """Split a serialised PointCloud into (other fields, the data field, extra varints).

    The point data is returned as a view (no copy); everything else is re-parsed by
    protobuf. Wire types: 0 varint, 1 fixed64, 2 length-delimited, 5 fixed32.
    """
    buf = memoryview(data)
    rest: list[memoryview] = []
    payload = memoryview(b"")
    extra: dict[int, int] = {}
    pos, n = 0, len(buf)
    while pos < n:
        start = pos
        tag, pos = _read_varint(buf, pos)
        number, wire = tag >> 3, tag & 7
        if wire == 0:
            value, pos = _read_varint(buf, pos)
            if number in (WIDTH_FIELD, HEIGHT_FIELD):
                extra[number] = value
        elif wire == 2:
            length, pos = _read_varint(buf, pos)
            if number == 6:
                payload = buf[pos : pos + length]
            pos += length
        elif wire in (1, 5):
            pos += 8 if wire == 1 else 4
        else:
            raise ValueError(f"unsupported protobuf wire type {wire} (field {number})")
        if pos > n:
            raise ValueError("truncated protobuf message")
        if number != 6:
            rest.append(buf[start:pos])
    return b"".join(rest), payload, extra


def _cloud_arrays(
    pb: PbPointCloud, payload: memoryview
) -> tuple[np.ndarray, np.ndarray | None]:
    """Points (n, 3) float32 and colours (n, 4) uint8 or None from any packed layout."""
    stride = pb.point_stride
    if stride <= 0:
        raise ValueError(f"point_stride must be positive (got {stride})")
    n = len(payload) // stride
    raw = np.frombuffer(payload, dtype=np.uint8, count=n * stride).reshape(n, stride)
    by_name = {f.name: f for f in pb.fields}
    if not all(c in by_name for c in _XYZ[:2]):
        raise ValueError(f"a point cloud needs fields x and y (got {sorted(by_name)})")
    points = np.zeros((n, 3), dtype=np.float32)
    for i, c in enumerate(_XYZ):
        if c in by_name:
            f = by_name[c]
            dt = np.dtype(_NUMPY_OF[f.type]).newbyteorder("<")
            if f.offset + dt.itemsize > stride:
                raise ValueError(f"field {c} at offset {f.offset} overruns stride {stride}")
            col = np.ascontiguousarray(raw[:, f.offset : f.offset + dt.itemsize]).view(dt)
            points[:, i] = col[:, 0]
    colors = None
    if all(c in by_name for c in _RGBA[:3]):
        colors = np.full((n, 4), 255, dtype=np.uint8)
        for i, c in enumerate(_RGBA):
            f = by_name.get(c)
            if f is not None and f.type == _U8 and f.offset < stride:
                colors[:, i] = raw[:, f.offset]
    return points, colors


def _interleaved_arrays(
    payload: memoryview, stride: int
) -> tuple[np.ndarray, np.ndarray | None]:
    """Points and colours of kflog's layout: x, y, z float32 (+ rgba uint8) per point.

    When the payload is most of a writable buffer (a decompressed chunk holding little
    else), the arrays are strided views of it: no copy, and keeping them alive keeps
    at most about twice their size. Otherwise (read-only buffers, small clouds in big
    chunks) they are contiguous copies, so a small cloud never pins a whole chunk.
    """
    raw = np.frombuffer(payload, dtype=np.uint8).reshape(-1, stride)
    base = payload.obj if isinstance(payload.obj, bytes | bytearray) else payload
    if payload.readonly or 2 * len(payload) < len(base):
        raw = raw.copy()
    points = raw[:, :12].view(np.float32)  # (n, 3), rows `stride` bytes apart
    colors = raw[:, 12:16] if stride == 16 else None
    return points, colors


def _decode_cloud(data: bytes | memoryview) -> s.PointCloud:
    head, payload, extra = _split_cloud(data)
    pb = PbPointCloud.FromString(head)
    stride = pb.point_stride
    if (
        stride in (12, 16)
        and tuple(pb.fields) == _cloud_fields(stride == 16)
        and len(payload) % stride == 0
    ):  # kflog's own layout: views or two slices instead of per-field gathers
        points, colors = _interleaved_arrays(payload, stride)
    else:
        points, colors = _cloud_arrays(pb, payload)
    return s.PointCloud(
        frame_id=pb.frame_id,
        pose=_get_pose(pb.pose),
        points=points,
        colors=colors,
        width=extra.get(WIDTH_FIELD, 0),
        height=extra.get(HEIGHT_FIELD, 0),
    )


def _encode_compressed(m: s.CompressedImage, t: int) -> bytes:
    pb = PbCompressedImage(frame_id=m.frame_id, format=m.format, data=m.data)
    _set_stamp(pb.timestamp, t)
    return pb.SerializeToString()


def _decode_compressed(data: bytes) -> s.CompressedImage:
    pb = PbCompressedImage.FromString(data)
    return s.CompressedImage(frame_id=pb.frame_id, format=pb.format, data=pb.data)


def _encode_raw_image(m: s.RawImage, t: int) -> bytes:
    pb = PbRawImage(frame_id=m.frame_id, width=m.width, height=m.height,
                    encoding=m.image_encoding, step=m.step, data=m.data)
    _set_stamp(pb.timestamp, t)
    return pb.SerializeToString()


def _decode_raw_image(data: bytes) -> s.RawImage:
    pb = PbRawImage.FromString(data)
    return s.RawImage(frame_id=pb.frame_id, width=pb.width, height=pb.height,
                      image_encoding=pb.encoding, step=pb.step, data=pb.data)


def _encode_calibration(m: s.CameraCalibration, t: int) -> bytes:
    pb = PbCameraCalibration(frame_id=m.frame_id, width=m.width, height=m.height,
                             distortion_model=m.distortion_model, D=m.D, K=m.K, R=m.R, P=m.P)
    _set_stamp(pb.timestamp, t)
    return pb.SerializeToString()


def _decode_calibration(data: bytes) -> s.CameraCalibration:
    pb = PbCameraCalibration.FromString(data)
    return s.CameraCalibration(frame_id=pb.frame_id, width=pb.width, height=pb.height,
                               distortion_model=pb.distortion_model, D=list(pb.D), K=list(pb.K),
                               R=list(pb.R), P=list(pb.P))


def _encode_scene(m: s.SceneUpdate, t: int) -> bytes:
    pb = PbSceneUpdate()
    for e in m.entities:
        pe = pb.entities.add(frame_id=e.frame_id, id=e.id, frame_locked=True)
        _set_stamp(pe.timestamp, t)
        for sp in e.spheres:
            ps = pe.spheres.add()
            _set_pose(ps.pose, sp.pose)
            ps.size.x, ps.size.y, ps.size.z = sp.size
            ps.color.r, ps.color.g, ps.color.b, ps.color.a = sp.color
        for tx in e.texts:
            pt = pe.texts.add(billboard=True, font_size=tx.font_size, scale_invariant=True,
                              text=tx.text)
            _set_pose(pt.pose, tx.pose)
            pt.color.r, pt.color.g, pt.color.b, pt.color.a = tx.color
    return pb.SerializeToString()


def _decode_scene(data: bytes) -> s.SceneUpdate:
    pb = PbSceneUpdate.FromString(data)

    def rgba(c) -> list[float]:
        return [min(max(v, 0.0), 1.0) for v in (c.r, c.g, c.b, c.a)]

    return s.SceneUpdate(entities=[s.SceneEntity(
        id=e.id, frame_id=e.frame_id,
        spheres=[s.SphereMarker(pose=_get_pose(p.pose), size=[p.size.x, p.size.y, p.size.z],
                                color=rgba(p.color)) for p in e.spheres],
        texts=[s.TextMarker(pose=_get_pose(p.pose), text=p.text, font_size=p.font_size,
                            color=rgba(p.color)) for p in e.texts]) for e in pb.entities])


def _kflog_encoder(model: type[s.KflogMessage]) -> Callable[[s.KflogMessage, int], bytes]:
    cls = _proto.message_class(model)

    def encode(m: s.KflogMessage, t: int) -> bytes:
        pb = cls()
        _proto.fill(pb, m)
        return pb.SerializeToString()

    return encode


_FOXGLOVE: dict[str, tuple[type[Message], Callable, Callable]] = {
    "foxglove.PoseInFrame": (PbPoseInFrame, _encode_pose_in_frame, _decode_pose_in_frame),
    "foxglove.FrameTransform": (PbFrameTransform, _encode_transform, _decode_transform),
    "foxglove.PointCloud": (PbPointCloud, _encode_cloud, _decode_cloud),
    "foxglove.CompressedImage": (PbCompressedImage, _encode_compressed, _decode_compressed),
    "foxglove.RawImage": (PbRawImage, _encode_raw_image, _decode_raw_image),
    "foxglove.CameraCalibration": (PbCameraCalibration, _encode_calibration, _decode_calibration),
    "foxglove.SceneUpdate": (PbSceneUpdate, _encode_scene, _decode_scene),
}


@cache
def encoder_for(model: type[s.KflogMessage]) -> Encoder:
    """The encoder of a model registered in ``schemas.REGISTRY``."""
    if model.encoding == "kflog":
        fds = _proto.file_descriptor_set(model)
        return Encoder(model.schema_name, fds.SerializeToString(), _kflog_encoder(model))
    pb_cls, enc, _ = _FOXGLOVE[model.encoding]
    fds = build_file_descriptor_set(pb_cls)
    return Encoder(model.schema_name, fds.SerializeToString(), enc)


def decoder_for(schema_name: str, schema_data: bytes) -> Callable[[bytes], s.KflogMessage]:
    """A decoder of one protobuf channel whose schema name is in ``schemas.REGISTRY``.

    kflog-encoded schemas are decoded with the description stored in the file (so a
    log written by an older schema version still decodes), then validated by the model.

    Raises
    ------
    KeyError
        If ``schema_name`` is not a kflog schema.
    ValueError
        If ``schema_data`` is not a FileDescriptorSet describing ``schema_name``.
    """
    model = s.REGISTRY[schema_name]
    if model.encoding != "kflog":
        return _FOXGLOVE[model.encoding][2]
    try:
        fds = FileDescriptorSet.FromString(schema_data)
        cls = _proto.message_class_from_fds(fds, schema_name)
    except Exception as exc:  # protobuf raises several unrelated types here
        raise ValueError(f"schema {schema_name!r} is no usable FileDescriptorSet: {exc}") from exc

    def decode(data: bytes) -> s.KflogMessage:
        return model.model_validate(_proto.to_dict(cls.FromString(data), model))

    return decode
