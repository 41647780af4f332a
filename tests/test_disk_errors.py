"""A write that fails (full disk, read-only file system, no permission) ends every command
with one line naming the file, exit status 1, and leaves the folder as it was.

"As it was": an earlier file under the output's name keeps its bytes (also with
``--overwrite``), the inputs too (``kflog recover NAME.partial`` keeps the partial), and
no new file is left: no 0-byte output, no ``.partial``, ``.part``, ``.recovering``,
``.tmp`` or ``.rrd``. The faults come from ``tests/disk_faults.py`` (the tests may run
as root, for whom a read-only folder is writable); the files are real.
"""

from __future__ import annotations

import errno
import shutil
from pathlib import Path

import pytest
from disk_faults import fail_writes, files
from small_inputs import IMPORT_ARGS, recorded_bag, write_demo, write_demos, write_skill

import schemas as s
from kflog._files import check_outputs, write_text
from kflog.app.cli import main
from kflog.constants import Topic
from kflog.errors import OutputError
from kflog.log import LogReader, LogWriter

REASON = {"full": "No space left on device (the disk is full",
          "read-only": "Read-only file system (the file system is read-only",
          "no-permission": "Permission denied (check the folder's permissions"}
FAULTS = sorted(REASON)


def _fails_cleanly(argv: list[str], folder: Path, capsys: pytest.CaptureFixture[str],
                   output: Path, fault: str) -> str:
    """``kflog argv`` exits 1 with one line naming ``output``; ``folder`` is unchanged."""
    before = files(folder)
    assert main(argv) == 1, argv
    printed = capsys.readouterr().err  # progress lines, then the error
    err = printed.splitlines()[-1]
    assert printed.count(": error: ") == 1 and "Traceback" not in printed, printed
    assert err.startswith(f"kflog {argv[0]}: error: {output}: cannot write "), err
    assert REASON[fault] in err, err
    assert files(folder) == before, sorted(set(files(folder)) ^ set(before))
    return err


# ----------------------------------------------------------------- kflog recover
def _partial(path: Path) -> Path:
    """A log left by an interrupted run: ``path.partial``, three poses."""
    w = LogWriter(path, fsync=False)
    for i in range(3):
        pose = s.Pose(position=[float(i), 0, 0], orientation=[0, 0, 0, 1])
        w.write(Topic.EE_POSE, s.EndEffectorPose(pose=pose), i)
    w.close(complete=False)
    return w.partial_path


@pytest.mark.parametrize("earlier", [False, True], ids=["new", "over-an-earlier-log"])
@pytest.mark.parametrize("fault", FAULTS)
def test_recover_in_place(tmp_path, monkeypatch, capsys, fault, earlier):
    partial = _partial(tmp_path / "run.mcap")
    if earlier:
        (tmp_path / "run.mcap").write_bytes(b"an earlier log")
    fail_writes(monkeypatch, tmp_path, fault)
    argv = ["recover", str(partial)] + (["--overwrite"] if earlier else [])
    _fails_cleanly(argv, tmp_path, capsys, tmp_path / "run.mcap", fault)
    monkeypatch.undo()  # space freed: the partial recovers as it would have
    assert main(argv) == 0 and len(list(LogReader(tmp_path / "run.mcap").messages())) == 3


# ------------------------------------------------------------------- kflog learn
@pytest.mark.parametrize("fault, after_bytes", [("full", 0), ("full", 40_000),
                                                ("read-only", 0)],
                         ids=["full", "full-after-the-learn-log", "read-only"])
def test_learn_out(tmp_path, monkeypatch, capsys, fault, after_bytes):
    demos = write_demos(tmp_path / "demos")
    out = tmp_path / "out"
    out.mkdir()
    (out / "skill.json").write_text("an earlier skill")
    (out / "skill.learn.mcap").write_text("its learn log")
    fail_writes(monkeypatch, out, fault, after_bytes=after_bytes)
    # 40 kB: the learn log (27 kB) is written, the skill file (120 kB) is not; the log is
    # published only with the skill, so the earlier pair stays as it was
    failed = out / ("skill.json" if after_bytes else "skill.learn.mcap")
    _fails_cleanly(["learn", *map(str, demos), "--out", str(out / "skill.json"),
                    "--goal-states", "2", "--overwrite"], out, capsys, failed, fault)


# ----------------------------------------------------------- execute and improve
@pytest.mark.slow
def test_execute_log_full_while_it_runs(tmp_path, monkeypatch, capsys):
    skill = write_skill(tmp_path / "skill.json")
    out = tmp_path / "out"
    out.mkdir()
    (out / "exec.mcap").write_bytes(b"an earlier execution log")
    disk = fail_writes(monkeypatch, out, "full", after_bytes=2_000)  # the header fits
    err = _fails_cleanly(["execute", str(skill), "--log", str(out / "exec.mcap"),
                          "--overwrite", "--width", "40", "--height", "30"], out, capsys,
                         out / "exec.mcap", "full")
    assert disk.failures >= 1 and err.endswith(
        f"(removed the incomplete {out / 'exec.mcap.partial'})")


@pytest.mark.slow
def test_improve_out_in_a_read_only_folder(tmp_path, monkeypatch, capsys):
    skill = write_skill(tmp_path / "skill.json")
    out = tmp_path / "out"
    out.mkdir()
    fail_writes(monkeypatch, out, "read-only")
    _fails_cleanly(["improve", "--skill", str(skill), "--out", str(out / "bo.mcap"),
                    "--perturb", "none", "--max-episodes", "0", "--width", "40", "--height",
                    "30", "--no-progress"], out, capsys, out / "bo.mcap", "read-only")


# -------------------------------------------------------------------- kflog view
@pytest.mark.parametrize("fault", FAULTS)
def test_view_save(tmp_path, monkeypatch, capsys, fault):
    log = write_demo(tmp_path / "demo.mcap", 0)
    out = tmp_path / "out"
    out.mkdir()
    (out / "demo.rrd").write_bytes(b"a user's recording")
    fail_writes(monkeypatch, out, fault)
    _fails_cleanly(["view", str(log), "--save", str(out / "demo.rrd"), "--overwrite"], out,
                   capsys, out / "demo.rrd", fault)


# ------------------------------------------------------------------ kflog import
@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> list[Path]:
    """Two rosbag2 bags of one simulated demonstration: demo0/ and demo1/."""
    folder = tmp_path_factory.mktemp("bags")
    bag = recorded_bag(folder)
    shutil.copytree(bag, folder / "demo1")
    return [bag, folder / "demo1"]


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["full", "read-only"])
def test_import_ros2_reports_every_bag(tmp_path, monkeypatch, capsys, bags, fault):
    out = tmp_path / "imported"
    out.mkdir()
    fail_writes(monkeypatch, out, fault)
    assert main(["import", "ros2", *map(str, bags), "--out", str(out), *IMPORT_ARGS]) == 1
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 2 and "Traceback" not in captured.err, captured.err
    for bag, line in zip(bags, lines, strict=True):
        assert line.startswith(f"kflog import: error: {out / (bag.name + '.mcap')}: cannot "
                               "write log: "), line
        assert REASON[fault] in line
    assert "0/2 bags imported" in captured.out and files(out) == {}


@pytest.mark.slow
def test_a_bad_bag_in_a_batch_stops_none_of_the_good_ones(tmp_path, capsys, bags):
    magic = tmp_path / "magic.mcap"
    magic.write_bytes(b"\x89MCAP0\r\n")  # 8 bytes: the magic only
    out = tmp_path / "imported"
    assert main(["import", "ros2", str(magic), str(bags[0]), "--out", str(out),
                 *IMPORT_ARGS]) == 1
    captured = capsys.readouterr()
    assert captured.err == (f"kflog import: error: {magic} holds no records (8 bytes: the "
                            "MCAP magic bytes and nothing else, so not a recording): record "
                            "the demonstration again\n")
    assert "1/2 bags imported" in captured.out
    assert sorted(files(out)) == ["demo0.mcap"] and LogReader(out / "demo0.mcap").finalised


# --------------------------------------------------------------- the helpers
@pytest.mark.parametrize("fault", FAULTS)
def test_write_text_leaves_the_earlier_file_and_no_temporary(tmp_path, monkeypatch, fault):
    (tmp_path / "skill.json").write_text("mine")
    fail_writes(monkeypatch, tmp_path, fault)
    with pytest.raises(OutputError, match=f"skill.json: cannot write skill file: "
                                          f"{REASON[fault][:12]}"):
        write_text(tmp_path / "skill.json", "new", overwrite=True, what="skill file")
    assert files(tmp_path) == {"skill.json": b"mine"}


def test_a_bare_os_error_names_the_outputs_and_its_partial_is_removed(tmp_path, monkeypatch,
                                                                     capsys):
    import kflog.app.cli.cmd_recover as cmd

    out = tmp_path / "run.mcap"

    def recover(*_args: object, **_kw: object) -> None:
        check_outputs([], [("output", out)])
        (tmp_path / "run.mcap.partial").write_bytes(b"")  # what a failed open leaves
        raise OSError(errno.ENOSPC, "No space left on device")  # from write(2): no file

    monkeypatch.setattr(cmd, "recover", recover)
    assert main(["recover", str(tmp_path / "in.mcap"), str(out)]) == 1
    err = capsys.readouterr().err
    assert err == (f"kflog recover: error: {out}: cannot write output: No space left on "
                   "device (the disk is full: free some space or write to another disk) "
                   f"(removed the incomplete {out}.partial)\n")
    assert files(tmp_path) == {}


def test_an_os_error_reads_as_a_write_only_for_an_output():
    from kflog.app.cli import describe_os_error

    outs = [Path("out/a.mcap")]
    denied = "Permission denied"
    assert describe_os_error(OSError(errno.EACCES, denied, "in/demo.mcap"), outs) == \
        "in/demo.mcap: Permission denied"
    assert describe_os_error(OSError(errno.EACCES, denied, "out/a.mcap.partial"), outs) == \
        ("out/a.mcap.partial: cannot write output: Permission denied (check the folder's "
         "permissions, or write to another folder)")
    assert describe_os_error(OSError(errno.EIO, "Input/output error"), []) == \
        "Input/output error"
