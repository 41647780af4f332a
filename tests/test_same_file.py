"""No output replaces an input of the same command, nor another of its outputs.

With or without ``--overwrite``, and whatever the spelling: ``./x``, ``sub/../x``, a
symbolic link, a hard link. Every command refuses before it writes anything (the files
are byte for byte what they were, and nothing new appears), with an error naming both
files. Real files in ``tmp_path``; each case stops before any simulation runs.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from small_inputs import IMPORT_ARGS, write_demos, write_skill

from kflog._files import check_new, check_outputs
from kflog.app.cli import main
from kflog.errors import InputError


def _snapshot(folder: Path) -> dict[str, tuple[bool, bytes | str]]:
    """Every entry under ``folder``: links as their target, files as their bytes."""
    out: dict[str, tuple[bool, bytes | str]] = {}
    for p in sorted(folder.rglob("*")):
        if p.is_symlink():
            out[str(p.relative_to(folder))] = (True, os.readlink(p))
        elif p.is_file():
            out[str(p.relative_to(folder))] = (False, p.read_bytes())
    return out


def _refused(argv: list[str], folder: Path, capsys: pytest.CaptureFixture[str],
             *fragments: str) -> str:
    """Run ``kflog argv``: exit 1, one error line with ``fragments``, nothing changed."""
    before = _snapshot(folder)
    assert main(argv) == 1, argv
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for f in fragments:
        assert f in err, (f, err)
    assert _snapshot(folder) == before, argv
    return err


@pytest.fixture
def work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """``tmp_path`` as the working folder, with demos/demo0..2.mcap and skill.json."""
    monkeypatch.chdir(tmp_path)
    write_demos(tmp_path / "demos")
    write_skill(tmp_path / "skill.json")
    os.symlink("skill.json", tmp_path / "link.json")
    os.link(tmp_path / "skill.json", tmp_path / "hard.json")
    return tmp_path


SAME_AS_INPUT = "an output never replaces an input of the same command (not even with " \
                "--overwrite)"


@pytest.mark.parametrize("log", ["demos/demo1.mcap", "./demos/demo1.mcap",
                                 "demos/../demos/demo1.mcap"])
def test_learn_log_over_a_demonstration_is_refused(work, capsys, log):
    _refused(["learn", "demos/demo0.mcap", "demos/demo1.mcap", "--out", "new.json",
              "--learn-log", log, "--overwrite"], work, capsys,
             f"--learn-log {Path(log)} is the same file as the demonstration log "
             "demos/demo1.mcap", SAME_AS_INPUT, "choose another --learn-log")
    assert not (work / "new.json").exists()


def test_learn_log_over_a_linked_demonstration_is_refused(work, capsys):
    os.symlink("demos/demo2.mcap", work / "sym.mcap")
    os.link(work / "demos" / "demo2.mcap", work / "hard.mcap")
    for link in ("sym.mcap", "hard.mcap"):
        _refused(["learn", "demos/demo0.mcap", "demos/demo2.mcap", "--out", "new.json",
                  "--learn-log", link, "--overwrite"], work, capsys,
                 f"--learn-log {link} is the same file as the demonstration log "
                 "demos/demo2.mcap")


def test_learn_with_the_skill_file_as_its_learn_log_writes_nothing(work, capsys):
    _refused(["learn", "demos/demo0.mcap", "demos/demo1.mcap", "--out", "a.json",
              "--learn-log", "a.json"], work, capsys,
             "--learn-log a.json and --out a.json are the same file; give each output its "
             "own name")
    assert not (work / "a.json").exists()


def test_learn_log_whose_partial_is_a_demonstration_is_refused(work, capsys):
    (work / "demos" / "demo1.mcap").rename(work / "demos" / "demo1.mcap.partial")
    _refused(["learn", "demos/demo0.mcap", "demos/demo1.mcap.partial", "--out", "new.json",
              "--learn-log", "demos/demo1.mcap", "--overwrite"], work, capsys,
             "--learn-log demos/demo1.mcap would be written as demos/demo1.mcap.partial, "
             "which is the demonstration log demos/demo1.mcap.partial")


@pytest.mark.parametrize("skill, log", [("skill.json", "skill.json"),
                                        ("skill.json", "./skill.json"),
                                        ("skill.json", "link.json"),
                                        ("link.json", "skill.json"),
                                        ("skill.json", "hard.json")])
def test_execute_log_over_its_skill_is_refused(work, capsys, skill, log):
    _refused(["execute", skill, "--log", log, "--overwrite"], work, capsys,
             f"--log {Path(log)} is the same file as the skill file {skill}", SAME_AS_INPUT)


def test_execute_log_and_live_recording_must_differ(work, capsys):
    _refused(["execute", "skill.json", "--log", "run.rrd", "--live", "run.rrd"], work, capsys,
             "--live run.rrd and --log run.rrd are the same file")


def test_improve_out_over_its_skill_is_refused(work, capsys):
    for out in ("skill.json", "hard.json", "link.json"):
        _refused(["improve", "--skill", "skill.json", "--out", out, "--overwrite"], work,
                 capsys, f"--out {out} is the same file as --skill skill.json", SAME_AS_INPUT)


def test_recover_onto_its_input_is_refused(work, capsys):
    os.link(work / "demos" / "demo0.mcap", work / "copy.mcap")
    for out in ("demos/demo0.mcap", "demos/../demos/demo0.mcap", "copy.mcap"):
        _refused(["recover", "demos/demo0.mcap", out, "--overwrite"], work, capsys,
                 f"output {Path(out)} is the same file as the input demos/demo0.mcap")


def test_view_and_replay_save_over_the_log_are_refused(work, capsys):
    (work / "demos" / "demo0.mcap").rename(work / "demo.rrd")  # an MCAP log named .rrd
    os.symlink("demo.rrd", work / "link.rrd")
    for save in ("demo.rrd", "link.rrd"):
        _refused(["view", "demo.rrd", "--save", save, "--overwrite"], work, capsys,
                 f"--save {save} is the same file as the log demo.rrd")
        _refused(["replay", "demo.rrd", "--in-sim", "--save", save, "--overwrite"], work,
                 capsys, f"--save {save} is the same file as the log demo.rrd")


def test_import_over_the_bag_itself_is_refused(work, capsys):
    bags = work / "bags"
    bags.mkdir()
    (bags / "demo0.mcap").write_bytes(b"a rosbag2 storage file (not read: refused first)")
    _refused(["import", "ros2", "bags/demo0.mcap", "--out", "bags", "--overwrite",
              *IMPORT_ARGS], work, capsys,
             "imported log of bags/demo0.mcap bags/demo0.mcap is the same file as the bag "
             "bags/demo0.mcap")


def test_import_into_a_bag_folder_over_one_of_its_files_is_refused(work, capsys):
    bag = work / "bags" / "demo0"
    bag.mkdir(parents=True)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (bag / "demo0.mcap").write_bytes(b"its storage file")
    _refused(["import", "ros2", "bags/demo0", "--out", "bags/demo0", "--overwrite",
              *IMPORT_ARGS], work, capsys,
             "bags/demo0/demo0.mcap is the same file as the bag (in folder bags/demo0) "
             "bags/demo0/demo0.mcap")


def test_export_over_its_log_is_refused(work, capsys):
    _refused(["export", "ros2", "demos/demo0.mcap", "--out", "./demos/demo0.mcap"], work,
             capsys, "--out demos/demo0.mcap is the same file as the log demos/demo0.mcap")


@pytest.mark.parametrize("argv", [
    ["execute", "skill.json", "--log", "/dev/null", "--overwrite"],
    ["view", "demos/demo0.mcap", "--save", "folder.rrd", "--overwrite"],
    ["learn", "demos/demo0.mcap", "demos/demo1.mcap", "--out", "new.json", "--learn-log",
     "folder.rrd", "--overwrite"],
])
def test_a_device_or_folder_is_never_replaced_even_with_overwrite(work, capsys, argv):
    (work / "folder.rrd").mkdir()
    err = _refused(argv, work, capsys, "not replacing", "even with --overwrite")
    assert "is a character device" in err or "is a folder" in err
    assert os.path.exists("/dev/null") and (work / "folder.rrd").is_dir()


def test_check_outputs_compares_files_not_names(tmp_path):
    a = tmp_path / "a.mcap"
    a.write_bytes(b"x")
    os.link(a, tmp_path / "b.mcap")
    os.symlink(tmp_path / "missing.mcap", tmp_path / "dangling.mcap")
    same = [(tmp_path / "b.mcap", a), (tmp_path / "sub" / ".." / "a.mcap", a),
            (tmp_path / "dangling.mcap", tmp_path / "missing.mcap")]
    for out, inp in same:
        with pytest.raises(InputError, match="is the same file as"):
            check_outputs([("the input", inp)], [("--out", out)])
    check_outputs([("the input", a)], [("--out", tmp_path / "c.mcap")])  # a new file
    check_outputs([("the input", a)], [("--out", None)])  # an option not given
    with pytest.raises(InputError, match="are the same file"):
        check_outputs([], [("--x", tmp_path / "c.mcap"), ("--y", tmp_path / "./c.mcap")])


def test_check_new_refuses_what_is_not_a_regular_file(tmp_path):
    with pytest.raises(InputError, match="is a folder, not a log"):
        check_new(tmp_path, overwrite=True, what="log")
    with pytest.raises(InputError, match="/dev/null: is a character device"):
        check_new("/dev/null", overwrite=True)
    check_new(tmp_path / "new.mcap")


@pytest.mark.parametrize("out", ["skill.json/x.json", "skill.json/sub/x.json"])
def test_an_output_under_a_file_is_refused_before_learning(work, capsys, out):
    _refused(["learn", "demos/demo0.mcap", "demos/demo1.mcap", "--out", out], work, capsys,
             f"{out}: cannot write the skill file there: {work / 'skill.json'} is a file, "
             "not a folder")


def test_a_missing_input_is_named_before_the_output(work, capsys):
    (work / "o.mcap").write_bytes(b"an earlier log")
    _refused(["recover", "missing.mcap", "o.mcap"], work, capsys,
             "missing.mcap: no such log (check the path)")
