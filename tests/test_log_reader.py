"""LogReader: selection, truncated and corrupt files, foreign channels, old schema versions."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from mcap.writer import Writer as McapWriter
from mcap_protobuf.writer import Writer as ProtobufWriter

import schemas as s
from kflog.app.cli import main as cli_main
from kflog.constants import Topic
from kflog.errors import LogFormatError
from kflog.log import (
    SCHEMA_VERSION_KEY,
    LogReader,
    LogWriter,
    RecoveredLogWarning,
    file_descriptor_set,
    message_class,
    recover,
)


def _ee(x: float) -> s.EndEffectorPose:
    return s.EndEffectorPose(pose=s.Pose(position=[x, 0, 0], orientation=[0, 0, 0, 1]))


@pytest.fixture(scope="module")
def multi_chunk_log(tmp_path_factory):
    """A finalised log with many small chunks: poses, keyframes and clouds."""
    path = tmp_path_factory.mktemp("logs") / "multi.mcap"
    rng = np.random.default_rng(0)
    session = s.SessionInfo(task="t", object_name="o", software_version="x")
    with LogWriter(path, session=session, flush_bytes=2048, threaded=False, fsync=False) as w:
        for i in range(120):
            t = 1_000 + 100 * i
            w.write(Topic.EE_POSE, _ee(i / 1000), t)  # within the workspace bound
            if i % 10 == 0:
                kf = s.Keyframe(index=i // 10, pose=_ee(0.0).pose)
                w.write(Topic.KEYFRAME, kf, t + 1)
                pts = rng.normal(size=(30, 3))
                w.write(Topic.OBJECT_CLOUD, s.PointCloud(points=pts), t + 2)
    return path


def test_topics_time_range_and_selection(multi_chunk_log):
    r = LogReader(multi_chunk_log)
    assert r.finalised and r.recovered_messages == 0
    assert {t: i.count for t, i in r.topics.items()} == {
        Topic.SESSION: 1, Topic.EE_POSE: 120, Topic.KEYFRAME: 12, Topic.OBJECT_CLOUD: 12
    }
    assert r.topics[Topic.OBJECT_CLOUD].schema_name == "foxglove.PointCloud"
    assert r.time_range == (0, 1_000 + 100 * 119)
    times = [m.log_time_ns for m in r.messages()]
    assert times == sorted(times) and len(times) == 145
    sel = list(r.messages([Topic.KEYFRAME, Topic.OBJECT_CLOUD], start_ns=2_000, end_ns=5_001))
    assert [m.log_time_ns for m in sel] == [2_001, 2_002, 3_001, 3_002, 4_001, 4_002]
    assert list(r.messages("/not/there")) == []
    cloud = next(r.messages(Topic.OBJECT_CLOUD)).message
    assert cloud.points.shape == (30, 3) and cloud.points.dtype == np.float32


def test_truncation_at_random_offsets_never_raises_anything_else(multi_chunk_log, tmp_path):
    data = multi_chunk_log.read_bytes()
    full = [(m.topic, m.log_time_ns) for m in LogReader(multi_chunk_log).messages()]
    rng = np.random.default_rng(1)
    cut = tmp_path / "cut.mcap"
    for offset in sorted(rng.integers(0, len(data), 60)) + [len(data) - 1, 8, 9]:
        cut.write_bytes(data[:offset])
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RecoveredLogWarning)
                r = LogReader(cut)
                got = [(m.topic, m.log_time_ns) for m in r.messages()]
        except LogFormatError as exc:
            assert str(cut) in str(exc)
            continue
        assert not r.finalised
        assert set(got) <= set(full)  # only whole, real messages
        assert len(got) == r.recovered_messages


def test_truncated_log_warns_and_recover_makes_it_valid(multi_chunk_log, tmp_path):
    data = multi_chunk_log.read_bytes()
    cut, fixed = tmp_path / "cut.mcap", tmp_path / "fixed.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.warns(RecoveredLogWarning, match=r"recovered \d+ messages"):
        r = LogReader(cut)
    assert r.session is not None and r.bytes_dropped > 0
    rep = recover(cut, fixed)
    assert rep.messages == r.recovered_messages > 50 and not rep.was_finalised
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r2 = LogReader(fixed)
    assert r2.finalised and r2.session == r.session
    assert [m.log_time_ns for m in r2.messages()] == [m.log_time_ns for m in r.messages()]


@pytest.mark.parametrize("seed", range(3))
def test_corrupt_bytes_raise_log_format_error_with_offset(multi_chunk_log, tmp_path, seed):
    data = bytearray(multi_chunk_log.read_bytes())
    rng = np.random.default_rng(seed)
    bad = tmp_path / "bad.mcap"
    raised = 0
    for pos in rng.integers(8, len(data) - 40, 25):
        corrupt = bytearray(data)
        corrupt[pos : pos + 4] = rng.integers(0, 256, 4, dtype=np.uint8).tobytes()
        bad.write_bytes(bytes(corrupt))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RecoveredLogWarning)
                for _ in LogReader(bad).messages():
                    pass
        except LogFormatError as exc:
            raised += 1
            assert str(bad) in str(exc) and exc.offset is not None
    assert raised > 0  # CRCs catch most corruption


def test_not_an_mcap_file(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_text("hello, this is not an mcap file")
    with pytest.raises(LogFormatError, match=r"x\.mcap at byte offset 0: not an MCAP"):
        LogReader(p)


def test_foreign_channels_listed_and_skipped(tmp_path):
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start(profile="", library="someone-else")
        js = w.register_schema("Thing", "jsonschema", b'{"type": "object"}')
        cj = w.register_channel("/json", "json", js)
        cs = w.register_channel("/raw", "application/octet-stream", 0)
        pb = w.register_schema("kflog.Keyframe", "protobuf", b"not a descriptor set")
        cbad = w.register_channel("/bad_pb", "protobuf", pb, {SCHEMA_VERSION_KEY: "1"})
        kf = w.register_schema(
            "kflog.Keyframe", "protobuf", file_descriptor_set(s.Keyframe).SerializeToString()
        )
        ck = w.register_channel(Topic.KEYFRAME, "protobuf", kf, {SCHEMA_VERSION_KEY: "1"})
        pb_msg = message_class(s.Keyframe)(index=3)
        pb_msg.pose.orientation.extend([0, 0, 0, 1])
        pb_msg.pose.position.extend([1, 2, 3])
        for i in range(3):
            w.add_message(cj, i, json.dumps({"i": i}).encode(), i)
            w.add_message(cs, i, b"\x00\x01", i)
            w.add_message(cbad, i, b"\xff", i)
        w.add_message(ck, 5, pb_msg.SerializeToString(), 5)
        w.add_attachment(0, 0, "calib.txt", "text/plain", b"fx=1")
        w.add_metadata("other", {"k": "v"})
        w.finish()
    r = LogReader(path)
    assert list(r.topics) == [Topic.KEYFRAME]
    assert {(i.topic, i.encoding, i.count) for i in r.foreign_channels} == {
        ("/json", "json", 3), ("/raw", "application/octet-stream", 3), ("/bad_pb", "protobuf", 3)
    }
    (m,) = list(r.messages())
    assert m.message.index == 3 and m.message.pose.position == [1.0, 2.0, 3.0]
    assert r.session is None
    rep = recover(path, tmp_path / "copy.mcap")
    assert (rep.messages, rep.attachments, rep.metadata) == (10, 1, 1)
    assert len(LogReader(tmp_path / "copy.mcap").foreign_channels) == 3


def test_foxglove_data_from_other_tools_is_foreign(tmp_path):
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

    path = tmp_path / "fox.mcap"
    with open(path, "wb") as fh, ProtobufWriter(fh) as w:
        w.write_message("/pose", PoseInFrame(frame_id="map"), log_time=1, publish_time=1)
    r = LogReader(path)
    assert r.topics == {} and [i.schema_name for i in r.foreign_channels] == [
        "foxglove.PoseInFrame"
    ]


def test_old_schema_version_reads_with_defaults(tmp_path):
    class Keyframe(s.KflogMessage):  # version 0: before `label` and `goal_features`
        schema_name = "kflog.Keyframe"
        index: int
        pose: s.Pose
        frame_id: str = "object"

    path = tmp_path / "old.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start()
        sid = w.register_schema(
            "kflog.Keyframe", "protobuf", file_descriptor_set(Keyframe).SerializeToString()
        )
        cid = w.register_channel(Topic.KEYFRAME, "protobuf", sid, {SCHEMA_VERSION_KEY: "0"})
        old = message_class(Keyframe)(index=4, frame_id="world")
        old.pose.position.extend([0, 0, 1])
        old.pose.orientation.extend([0, 0, 0, 1])
        w.add_message(cid, 1, old.SerializeToString(), 1)
        w.finish()
    r = LogReader(path)
    assert r.topics[Topic.KEYFRAME].schema_version == 0
    (m,) = [m.message for m in r.messages()]
    assert (m.index, m.frame_id, m.label, m.goal_features) == (4, "world", "", [])


def test_version_1_rollout_reads_without_candidates(tmp_path):
    class Rollout(s.KflogMessage):  # version 1: before candidate_positions / _scores
        schema_name = "kflog.Rollout"
        episode: int
        rollout_index: int
        subgoal: s.SubgoalPair
        updated_state: int
        parameters: list[float]
        commanded_poses: list[s.Pose] = []
        return_value: float
        normalised_return: float | None = None
        gp_mean: float | None = None
        gp_std: float | None = None
        sampler: str
        is_mean_rollout: bool = False
        start_time_ns: int = 0
        end_time_ns: int = 0

    fds = file_descriptor_set(Rollout)
    assert [f.name for f in fds.file[0].message_type[0].field] == list(
        s.Rollout.model_fields
    )[:-2]
    path = tmp_path / "v1.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start()
        sid = w.register_schema("kflog.Rollout", "protobuf", fds.SerializeToString())
        cid = w.register_channel(Topic.ROLLOUT, "protobuf", sid, {SCHEMA_VERSION_KEY: "1"})
        old = message_class(Rollout)(episode=2, rollout_index=1, updated_state=3,
                                     parameters=[0.1, 0.2, 0.3, 0, 0, 0, 1], return_value=7.5,
                                     gp_mean=120.0, gp_std=4.0, sampler="bo-pi2")
        old.subgoal.SetInParent()
        old.subgoal.end_state = 3
        w.add_message(cid, 5, old.SerializeToString(), 5)
        w.finish()
    r = LogReader(path)
    assert r.topics[Topic.ROLLOUT].schema_version == 1
    assert s.Rollout.schema_version == 2
    (m,) = [m.message for m in r.messages()]
    assert (m.episode, m.subgoal.end_state, m.gp_mean, m.sampler) == (2, 3, 120.0, "bo-pi2")
    assert m.candidate_positions is None and m.candidate_scores == []


def test_cli_info_reports_session_topics_and_state(multi_chunk_log, tmp_path, capsys):
    assert cli_main(["info", str(multi_chunk_log)]) == 0
    out = capsys.readouterr().out
    assert "finalised:  yes" in out and "task: t" in out
    assert any(ln.split()[:4] == ["/robot/ee_pose", "foxglove.PoseInFrame", "v1", "120"]
               for ln in out.splitlines())
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(multi_chunk_log.read_bytes()[:3000])
    assert cli_main(["info", str(cut)]) == 0
    assert "finalised:  NO" in capsys.readouterr().out
    cut.write_bytes(b"garbage")
    assert cli_main(["info", str(cut)]) == 1
    assert "not an MCAP" in capsys.readouterr().err


@pytest.mark.parametrize("cmd", ["info", "recover"])
def test_cli_help_has_example(cmd, capsys):
    with pytest.raises(SystemExit):
        cli_main([cmd, "--help"])
    out = " ".join(capsys.readouterr().out.split())  # argparse wraps the epilog
    assert "examples: kflog" in out and f"kflog {cmd} demos/" in out


def test_plain_mcap_reader_decodes_kflog_logs_without_kflog(multi_chunk_log):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(multi_chunk_log, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True, decoder_factories=[DecoderFactory()])
        decoded = list(reader.iter_decoded_messages())
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert len(decoded) == 145
    by_topic = {}
    for _, channel, _, pb in decoded:
        by_topic.setdefault(channel.topic, pb)
    assert by_topic[Topic.KEYFRAME].DESCRIPTOR.full_name == "kflog.Keyframe"
    assert by_topic[Topic.EE_POSE].pose.orientation.w == 1.0
    assert json.loads(meta["kflog.session"]["json"])["task"] == "t"


def test_empty_log(tmp_path):
    with LogWriter(tmp_path / "empty.mcap"):
        pass
    r = LogReader(tmp_path / "empty.mcap")
    assert r.finalised and r.topics == {} and r.time_range is None and r.session is None
    assert list(r.messages()) == []


def test_crc_check_catches_corruption_that_still_decodes(tmp_path):
    from mcap.writer import CompressionType

    from kflog.log import encoder_for

    path = tmp_path / "raw.mcap"
    enc = encoder_for(s.Keyframe)
    with open(path, "wb") as fh:  # uncompressed chunks, so a byte can be changed in place
        w = McapWriter(fh, compression=CompressionType.NONE)
        w.start()
        sid = w.register_schema(enc.schema_name, "protobuf", enc.schema_data)
        cid = w.register_channel(Topic.KEYFRAME, "protobuf", sid, {SCHEMA_VERSION_KEY: "1"})
        kf = s.Keyframe(index=0, pose=_ee(0.0).pose, label="approach")
        w.add_message(cid, 1, enc.encode(kf, 1), 1)
        w.finish()
    data = bytearray(path.read_bytes())
    data[data.index(b"approach")] = ord("X")
    path.write_bytes(bytes(data))
    with pytest.raises(LogFormatError, match="CRC"):
        list(LogReader(path).messages())
    (m,) = list(LogReader(path, verify_crcs=False).messages())
    assert m.message.label == "Xpproach"


def test_overlapping_chunks_still_come_out_in_log_time_order(tmp_path):
    path = tmp_path / "overlap.mcap"
    rng = np.random.default_rng(3)
    times = rng.permutation(400) * 10  # written in random time order, many small chunks
    with LogWriter(path, flush_bytes=512, threaded=False, fsync=False) as w:
        for i, t in enumerate(times):
            if i % 2:
                w.write(Topic.EE_POSE, _ee(t / 1000), int(t))
            else:
                w.write(Topic.KEYFRAME, s.Keyframe(index=i, pose=_ee(0).pose), int(t))
    r = LogReader(path)
    got = [m.log_time_ns for m in r.messages()]
    assert got == sorted(int(t) for t in times)
    got = [m.log_time_ns for m in r.messages(Topic.EE_POSE, start_ns=1000, end_ns=3000)]
    assert got == sorted(int(t) for i, t in enumerate(times) if i % 2 and 1000 <= t < 3000)


def test_big_clouds_are_writable_views_small_ones_do_not_pin_their_chunk(tmp_path, make_cloud):
    big, small = make_cloud(200_000, seed=1), make_cloud(10, seed=2)
    path = tmp_path / "clouds.mcap"
    with LogWriter(path, threaded=False, fsync=False) as w:
        w.write(Topic.OBJECT_CLOUD, big, 1)  # a chunk to itself (3.2 MB)
        for i in range(2_000):  # a chunk of many poses with a small cloud inside
            w.write(Topic.EE_POSE, _ee(0.001 * i), 10 + i)
        w.write(Topic.OBJECT_CLOUD, small, 5_000)
    got = [m.message for m in LogReader(path).messages(Topic.OBJECT_CLOUD)]
    np.testing.assert_array_equal(got[0].points, big.points)
    np.testing.assert_array_equal(got[0].colors, big.colors)
    np.testing.assert_array_equal(got[1].points, small.points)
    for c in got:
        assert c.points.dtype == np.float32 and c.colors.dtype == np.uint8
        assert c.points.flags.writeable and c.colors.flags.writeable
        assert c.points.strides[1] == 4 and c.colors.strides[1] == 1
    assert got[0].points.base is not None  # a view of the decompressed chunk, no copy
    assert got[1].points.base.nbytes == 10 * 16  # a copy: the pose chunk can be freed
    with LogWriter(tmp_path / "again.mcap", threaded=False, fsync=False) as w:
        w.write(Topic.OBJECT_CLOUD, got[0], 1)  # strided views encode as well
    (again,) = [m.message for m in LogReader(tmp_path / "again.mcap").messages()]
    np.testing.assert_array_equal(again.points, big.points)
    np.testing.assert_array_equal(again.colors, big.colors)
    got[0].points[0] = 1.0  # arrays are the caller's to change


def test_point_cloud_keeps_row_contiguous_views_and_copies_the_rest():
    inter = np.zeros((5, 4), np.float32)
    view = inter[:, :3]
    assert s.PointCloud(points=view).points.base is inter  # no copy
    fortran = np.asfortranarray(np.ones((5, 3), np.float32))
    assert s.PointCloud(points=fortran).points.flags.c_contiguous
    rev = np.ones((5, 3), np.float32)[::-1]
    assert s.PointCloud(points=rev).points.flags.c_contiguous
    f64 = s.PointCloud(points=np.ones((5, 3)), colors=np.full((5, 4), 7))
    assert f64.points.dtype == np.float32 and f64.colors.dtype == np.uint8
    with pytest.raises(ValueError, match="finite"):
        s.PointCloud(points=np.where(np.eye(5, 4, dtype=bool), np.nan, inter)[:, :3])


def test_zstd_chunks_decompress_into_writable_buffers_and_sizes_are_checked():
    import zstandard

    from kflog.log._index import _decompress

    data = bytes(range(256)) * 1000
    framed = zstandard.ZstdCompressor(level=1).compress(data)  # declares its size
    out = _decompress("zstd", memoryview(framed), len(data))
    assert isinstance(out, bytearray) and out == data
    streamed = zstandard.ZstdCompressor(level=1).compressobj()  # other tools: no size
    unsized = streamed.compress(data) + streamed.flush()
    assert zstandard.frame_content_size(unsized) == -1
    assert _decompress("zstd", memoryview(unsized), len(data)) == data
    # A header claiming another size: decompressed as it is, the caller's check fails.
    assert len(_decompress("zstd", memoryview(framed), len(data) + 1)) == len(data)
