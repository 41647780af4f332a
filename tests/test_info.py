"""``kflog info``: checks (chunk CRCs, statistics, indexes, session), many files, ``--json``."""

from __future__ import annotations

import json
import struct
import warnings
import zlib

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter

import schemas as s
from kflog.app.cli import main as cli_main
from kflog.constants import Topic
from kflog.errors import LogFormatError
from kflog.log import LogReader, LogWriter, RecoveredLogWarning
from kflog.log.info import inspect_log

N_POSES = 120
PERIOD = 100_000_000  # 10 Hz


def _ee(x: float) -> s.EndEffectorPose:
    return s.EndEffectorPose(pose=s.Pose(position=[x, 0, 0], orientation=[0, 0, 0, 1]))


def _write_log(path, teacher="expert", n=N_POSES, seed=0):
    """Poses at 10 Hz from 0.1 s, a keyframe and a cloud every second, many small chunks."""
    rng = np.random.default_rng(seed)
    session = s.SessionInfo(task="close-box-1", object_name="box1", software_version="t",
                            teacher=teacher, seed=seed)
    with LogWriter(path, session=session, flush_bytes=2048, threaded=False, fsync=False) as w:
        for i in range(n):
            t = PERIOD * (i + 1)
            w.write(Topic.EE_POSE, _ee(i / 1000), t)  # within the workspace bound
            if i % 10 == 0:
                w.write(Topic.KEYFRAME, s.Keyframe(index=i // 10, pose=_ee(0.0).pose), t + 1)
                w.write(Topic.OBJECT_CLOUD, s.PointCloud(points=rng.normal(size=(30, 3))), t + 2)
    return path


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return _write_log(tmp_path_factory.mktemp("info") / "demo.mcap")


def _summary(path):
    with open(path, "rb") as fh:
        return make_reader(fh).get_summary()


def _footer(data: bytes) -> tuple[int, int, int]:
    """(footer offset, summary start, summary offset start) of a finalised file."""
    at = len(data) - 8 - 29
    assert data[at] == 0x02
    start, offsets = struct.unpack_from("<QQ", data, at + 9)
    return at, start, offsets


def _summary_record(data: bytes, opcode: int) -> int:
    """Offset of the first summary record with ``opcode``."""
    footer, pos, _ = _footer(data)
    while pos < footer:
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == opcode:
            return pos
        pos += 9 + length
    raise AssertionError(f"no record 0x{opcode:02x}")


def _refresh_summary_crc(data: bytearray) -> None:
    """Recompute the footer's summary CRC (a writer that got the statistics wrong)."""
    footer, start, _ = _footer(bytes(data))
    crc = zlib.crc32(bytes(data[start : footer + 25]))
    data[footer + 25 : footer + 29] = struct.pack("<I", crc)


def _run(capsys, *argv):
    rc = cli_main(["info", *map(str, argv)])
    out, err = capsys.readouterr()
    return rc, out, err


def _chunks_of(path, topic: str) -> int:
    summary = _summary(path)
    cid = next(c.id for c in summary.channels.values() if c.topic == topic)
    return sum(cid in ci.message_index_offsets for ci in summary.chunk_indexes)


def _row(out: str, topic: str) -> list[str]:
    (line,) = [ln for ln in out.splitlines() if ln.split()[:1] == [topic]]
    return line.split()


def test_clean_log_prints_the_table_and_passes_its_checks(log, capsys):
    rc, out, err = _run(capsys, log)
    assert rc == 0 and err == ""
    assert "finalised:  yes" in out and "checks:     passed" in out
    summary = _summary(log)
    ee_chunks = _chunks_of(log, Topic.EE_POSE)
    assert 3 < ee_chunks < len(summary.chunk_indexes)  # the session has a chunk of its own
    first, last = PERIOD / 1e9, PERIOD * N_POSES / 1e9
    assert _row(out, Topic.EE_POSE) == [
        Topic.EE_POSE, "foxglove.PoseInFrame", "v1", str(N_POSES), "10.00", f"{first:.3f}",
        f"{last:.3f}", "zstd", str(ee_chunks)]
    assert _row(out, Topic.KEYFRAME)[3:5] == ["12", "1.00"]
    assert _row(out, Topic.SESSION)[3:5] == ["1", "-"]  # one message: no rate
    assert f"in {len(summary.chunk_indexes)} chunks (zstd)" in out
    assert "teacher: expert" in out and f"size:       {log.stat().st_size:,} bytes" in out


def _chunk_data_offset(path, k: int) -> tuple[int, int]:
    """(chunk record offset, offset of a byte in the middle of its compressed records)."""
    ci = _summary(path).chunk_indexes[k]
    return ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length - ci.compressed_size // 2


def test_corrupt_chunk_is_reported_with_path_and_offset_and_fails(log, tmp_path, capsys):
    chunk_at, byte_at = _chunk_data_offset(log, 3)
    data = bytearray(log.read_bytes())
    data[byte_at] ^= 0x20
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogFormatError, match=f"at byte offset {chunk_at}"):  # as view and learn
        list(LogReader(bad).messages())
    rc, out, err = _run(capsys, bad)
    assert rc == 1 and "finalised:  yes" in out and "checks:     FAILED: 1 problem" in out
    assert f"{bad} at byte offset {chunk_at}: corrupt chunk" in err
    rc, out, err = _run(capsys, "--fast", bad)  # reads no chunk: cannot see it
    assert rc == 0 and "checks:     skipped (--fast)" in out and err == ""


def test_crc_mismatch_of_a_chunk_that_still_decompresses(tmp_path, capsys):
    path = tmp_path / "raw.mcap"
    with open(path, "wb") as fh:  # uncompressed chunks: a byte can change in place
        w = McapWriter(fh, compression=CompressionType.NONE)
        w.start()
        cid = w.register_channel("/text", "text", 0)
        w.add_message(cid, 1, b"approach", 1)
        w.finish()
    data = bytearray(path.read_bytes())
    data[data.index(b"approach")] = ord("X")
    path.write_bytes(bytes(data))
    chunk_at = _summary(path).chunk_indexes[0].chunk_start_offset
    rc, _, err = _run(capsys, path)
    assert rc == 1
    assert f"{path} at byte offset {chunk_at}: corrupt chunk: CRC mismatch (stored 0x" in err


@pytest.mark.parametrize("fix_crc", [False, True])
def test_statistics_that_disagree_with_the_records_are_corruption(log, tmp_path, capsys,
                                                                  fix_crc):
    summary = _summary(log)
    ee_id = next(c.id for c in summary.channels.values() if c.topic == Topic.EE_POSE)
    data = bytearray(log.read_bytes())
    stats_at = _summary_record(bytes(data), 0x0B)
    entry = data.index(struct.pack("<HQ", ee_id, N_POSES), stats_at)
    data[entry + 2 : entry + 10] = struct.pack("<Q", N_POSES + 2**28)  # 268435576
    if fix_crc:
        _refresh_summary_crc(data)
    bad = tmp_path / "stats.mcap"
    bad.write_bytes(bytes(data))
    for fast, source in ((False, "the chunks hold"), (True, "the message indexes list")):
        rc, out, err = _run(capsys, bad, *(["--fast"] if fast else []))
        assert rc == 1, err
        assert (f"{bad} at byte offset {stats_at}: statistics: channel {ee_id} "
                f"({Topic.EE_POSE}) has 268435576 messages, {source} {N_POSES}") in err
        assert ("summary section CRC mismatch" in err) is not fix_crc
        count = int(_row(out, Topic.EE_POSE)[3])
        assert count == (268435576 if fast else N_POSES)  # --fast shows what the summary says


def _patch(data: bytes, old: bytes, new: bytes, start: int = 0) -> tuple[bytes, int]:
    at = data.index(old, start)
    assert len(old) == len(new)
    return data[:at] + new + data[at + len(old) :], at


def test_session_metadata_that_disagrees_with_the_session_message(log, tmp_path, capsys):
    meta_at = _summary(log).metadata_indexes[0].offset
    data, _ = _patch(log.read_bytes(), b'"teacher":"expert"', b'"teacher":"exqert"')
    bad = tmp_path / "teacher.mcap"
    bad.write_bytes(data)
    rc, out, err = _run(capsys, bad)
    assert rc == 1
    assert (f"{bad} at byte offset {meta_at}: metadata 'kflog.session' disagrees with the "
            f"/kflog/session message") in err
    assert "field teacher: 'exqert' in the metadata, 'expert' in the message" in err


def test_invalid_session_metadata_names_file_field_and_value(log, tmp_path, capsys):
    meta_at = _summary(log).metadata_indexes[0].offset
    data, _ = _patch(log.read_bytes(), b'"kind":"demonstration"', b'"kind":"demoxstration"')
    bad = tmp_path / "kind.mcap"
    bad.write_bytes(data)
    for fast in ([], ["--fast"]):
        rc, out, err = _run(capsys, bad, *fast)
        assert rc == 1
        assert (f"{bad} at byte offset {meta_at}: metadata 'kflog.session': field kind: Input "
                "should be 'demonstration'") in err and "(got 'demoxstration')" in err
        # the session shown is the (CRC-checked) session message, which --fast does not read
        assert ("session:    (none)" if fast else "kind: demonstration") in out


def _read_all(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecoveredLogWarning)
        r = LogReader(path)
        return r, [(m.topic, m.log_time_ns) for m in r.messages()]


def test_truncated_logs_are_not_finalised_but_readable(log, tmp_path, capsys):
    data = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    for size in (len(data) // 3, len(data) * 2 // 3, len(data) - 5):
        cut.write_bytes(data[:size])
        reader, messages = _read_all(cut)
        rc, out, err = _run(capsys, cut)
        assert rc == 0, err
        assert f"finalised:  NO (recording stopped abruptly): {len(messages)} messages" in out
        assert f"last {reader.bytes_dropped:,} bytes lost" in out
        assert f"{cut} was not finalised" in err and "checks:     passed" in out
        info = inspect_log(cut, check=False)
        assert info.ok and info.message_count == len(messages) == reader.recovered_messages


def test_corrupt_chunk_in_a_truncated_log_is_not_taken_for_the_crash(log, tmp_path, capsys):
    chunk_at, byte_at = _chunk_data_offset(log, 1)
    data = bytearray(log.read_bytes()[: len(log.read_bytes()) * 2 // 3])
    assert byte_at < len(data)
    data[byte_at] ^= 0x20
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bytes(data))
    rc, _, err = _run(capsys, cut)
    assert rc == 1 and f"{cut} at byte offset {chunk_at}: corrupt chunk" in err


def test_unreadable_files_fail_with_their_names(tmp_path, capsys):
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"garbage, not mcap")
    rc, _, err = _run(capsys, garbage, tmp_path / "missing.mcap")
    assert rc == 1
    assert f"{garbage} at byte offset 0: not an MCAP file (bad magic)" in err
    assert f"{tmp_path / 'missing.mcap'}: cannot open: No such file or directory" in err


@pytest.fixture(scope="module")
def folder(tmp_path_factory, log):
    d = tmp_path_factory.mktemp("folder")
    for name, seed in (("b.mcap", 1), ("a.mcap", 2)):
        _write_log(d / name, n=30, seed=seed)
    data = bytearray(log.read_bytes())
    data[_chunk_data_offset(log, 2)[1]] ^= 0x20
    (d / "c_bad.mcap").write_bytes(bytes(data))
    (d / "notes.txt").write_text("not a log")
    return d


def test_folder_means_its_mcap_files_sorted(folder, capsys):
    rc, out, err = _run(capsys, folder)
    assert rc == 1
    logs = [ln.split()[1] for ln in out.splitlines() if ln.startswith("log:")]
    assert logs == [str(folder / n) for n in ("a.mcap", "b.mcap", "c_bad.mcap")]
    assert "3 files: 2 fine, 1 corrupt or unreadable" in out
    assert err.count("kflog info: ") == 1 and f"{folder / 'c_bad.mcap'} at byte offset" in err


def test_quoted_glob_is_expanded_and_bad_inputs_are_named(folder, tmp_path, capsys):
    rc, out, err = _run(capsys, str(folder / "[ab].mcap"))
    assert rc == 0 and err == ""
    assert [ln.split()[1] for ln in out.splitlines() if ln.startswith("log:")] == [
        str(folder / "a.mcap"), str(folder / "b.mcap")]
    empty = tmp_path / "empty"
    empty.mkdir()
    rc, out, err = _run(capsys, empty, str(folder / "zz*.mcap"), folder / "a.mcap")
    assert rc == 1 and out.count("log:") == 1
    assert f"{empty}: folder has no .mcap files" in err
    assert f"{folder / 'zz*.mcap'}: no file matches this pattern" in err


def test_json_fields_for_one_file_and_for_a_folder(log, folder, capsys):
    rc, out, _ = _run(capsys, "--json", log)
    doc = json.loads(out)
    assert rc == 0 and isinstance(doc, dict)
    assert doc["ok"] and doc["finalised"] and doc["checked"] and doc["problems"] == []
    assert doc["size_bytes"] == log.stat().st_size and doc["bytes_dropped"] == 0
    assert doc["session"]["teacher"] == "expert" and doc["metadata"] == ["kflog.session"]
    assert doc["chunk_count"] == len(_summary(log).chunk_indexes) and doc["compression"] == [
        "zstd"]
    assert doc["start_ns"] == 0 and doc["end_ns"] == PERIOD * N_POSES
    (ee,) = [t for t in doc["topics"] if t["topic"] == Topic.EE_POSE]
    assert ee == {
        "topic": Topic.EE_POSE, "channel_id": ee["channel_id"], "schema": "foxglove.PoseInFrame",
        "schema_version": 1, "encoding": "protobuf", "kflog": True, "count": N_POSES,
        "rate_hz": 10.0, "first_ns": PERIOD, "last_ns": PERIOD * N_POSES, "compression": ["zstd"],
        "chunks": _chunks_of(log, Topic.EE_POSE),
    }
    rc, out, _ = _run(capsys, "--json", "--fast", log)
    fast = json.loads(out)
    assert not fast["checked"] and fast["topics"] == doc["topics"]  # from the message indexes
    rc, out, err = _run(capsys, "--json", folder)
    docs = json.loads(out)
    assert rc == 1 and [d["path"].rsplit("/", 1)[1] for d in docs] == [
        "a.mcap", "b.mcap", "c_bad.mcap"]
    assert [d["ok"] for d in docs] == [True, True, False]
    (problem,) = docs[2]["problems"]
    assert problem["message"].startswith("corrupt chunk") and problem["offset"] > 0
    assert "corrupt chunk" in err  # still on stderr


def test_foreign_file_without_indexes_and_its_data_section_crc(tmp_path, capsys):
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh, index_types=IndexType.NONE, enable_data_crcs=True, chunk_size=256)
        w.start(profile="", library="someone-else")
        cid = w.register_channel("/json", "json", w.register_schema("T", "jsonschema", b"{}"))
        for i in range(40):
            w.add_message(cid, i * 50_000_000, json.dumps({"i": i}).encode(), i * 50_000_000)
        w.add_metadata("calibration", {"camera": "kinect-1"})
        w.finish()
    rc, out, err = _run(capsys, path)
    assert rc == 0 and err == "" and "foreign channels (not decoded by kflog):" in out
    assert _row(out, "/json")[1:5] == ["T", "[json]", "40", "20.00"]
    data, at = _patch(path.read_bytes(), b"kinect-1", b"kinect-7")  # no other CRC covers it
    path.write_bytes(data)
    rc, _, err = _run(capsys, path)
    assert rc == 1 and "data section CRC mismatch" in err


def test_info_rejects_whatever_the_reader_rejects(log, tmp_path):
    """Random byte changes: when LogReader (view, learn) fails on a file, info fails it."""
    data = log.read_bytes()
    rng = np.random.default_rng(7)
    bad = tmp_path / "random.mcap"
    reader_failed = info_failed = 0
    for pos in rng.integers(8, len(data), 40):
        corrupt = bytearray(data)
        corrupt[pos] ^= int(rng.integers(1, 256))
        bad.write_bytes(bytes(corrupt))
        info = inspect_log(bad)
        info_failed += not info.ok
        try:
            _read_all(bad)
        except LogFormatError:
            reader_failed += 1
            assert not info.ok, f"byte {pos}: the reader fails, info says ok"
    assert info_failed >= reader_failed > 0
