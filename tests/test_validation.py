"""Complete validation of skill files and command-line numbers (issue 17).

Every bad input ends in a clear error naming the file (or option), the field and the
value; a valid skill file is the one recorded in tests/data.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import pytest

from kflog.app.cli import _types as ty
from kflog.app.cli import build_parser, main
from kflog.errors import InputError
from kflog.execution import parse_perturbations
from kflog.skill import MAX_JSON_DEPTH, load_skill, skill_from_json
from learners.features import GridDescriptor, make_encoder

SKILL = json.loads((Path(__file__).parent / "data" / "repair_558b771.json").read_text())["skill"]


def _edit(edit) -> str:
    raw = json.loads(SKILL)
    edit(raw)
    return json.dumps(raw)


def _scale(name: str, factor: float):
    def edit(raw):
        t = raw["dbn"][name]
        t["data"] = [v * factor for v in t["data"]]
    return edit


def _set(path: str, value):
    def edit(raw):
        *parents, last = path.split(".")
        node = raw
        for p in parents:
            node = node[int(p)] if isinstance(node, list) else node[p]
        node[int(last) if isinstance(node, list) else last] = value
    return edit


# (what, edit, every fragment the error must contain)
BAD_SKILLS = [
    ("unknown encoder key", _set("encoder.config.bins", 4),
     ["field encoder.config", "no option 'bins'", "n_height_bins"]),
    ("null where a number is needed", _set("encoder.config.n_height_bins", None),
     ["field encoder.config", "n_height_bins must be an integer (got None)"]),
    ("a string where a number is needed", _set("encoder.config.moment_weight", "3"),
     ["field encoder.config", "moment_weight must be a finite number (got '3')"]),
    ("a huge grid", _set("encoder.config.shape", [4096, 4096, 4096]),
     ["field encoder.config", "at most 1048576 cells"]),
    ("schema_version as a string", _set("schema_version", "1"),
     ["field schema_version", "valid integer", "(got '1')"]),
    ("schema_version as a boolean", _set("schema_version", True),
     ["field schema_version", "(got True)"]),
    ("schema_version too new", _set("schema_version", 99),
     ["field schema_version", "99 is newer"]),
    ("a path as the task", _set("task", "../../etc/passwd"),
     ["field task", "task name", "(got '../../etc/passwd')"]),
    ("covariances scaled by 1e300", _scale("covars_action", 1e300),
     ["field dbn", "covars_action", "must lie in [1e-12, 1e+06]", "1e+296"]),
    ("covariances scaled by 1e-300", _scale("covars_goal", 1e-300),
     ["field dbn", "covars_goal", "must lie in [1e-12, 1e+06]"]),
    ("a covariance that is not positive definite", _scale("covars_action", -1.0),
     ["field dbn", "covars_action", "positive definite"]),
    ("action means 1e6 m away", _set("dbn.means_action.data.0", 1e6),
     ["field dbn", "means_action", "within 10 m", "1e+06 m"]),
    ("a zero quaternion mean", lambda r: r["dbn"]["means_action"]["data"].__setitem__(
        slice(3, 7), [0.0, 0.0, 0.0, 0.0]),
     ["field dbn", "means_action", "near unit norm"]),
    ("a transition row that does not sum to 1", _set("dbn.transmat_action.data.0", 0.5),
     ["field dbn", "transmat_action", "sum to 1", "row [0, 0]"]),
    ("a negative start probability", _set("dbn.startprob_goal.0", -0.1),
     ["field dbn", "startprob_goal"]),
    ("NaN in a tensor", _set("dbn.means_goal.data.0", float("nan")),
     ["field dbn.means_goal.data.0", "finite number"]),
    ("a boolean where a number is needed", _set("dbn.means_goal.data.0", True),
     ["field dbn.means_goal.data.0", "(got True)"]),
    ("too many action states", _set("dbn.n_action_states", 10_000),
     ["field dbn.n_action_states", "less than or equal to 256", "(got 10000)"]),
    ("a wrong shape", _set("dbn.means_action.shape", [7, 6]),
     ["field dbn", "means_action", "shape"]),
    ("an unknown top-level field", _set("extra", 1), ["field extra", "Extra inputs"]),
]


@pytest.mark.parametrize("what, edit, fragments", BAD_SKILLS, ids=[b[0] for b in BAD_SKILLS])
def test_a_bad_skill_file_names_the_file_the_field_and_the_value(tmp_path, what, edit,
                                                                fragments):
    path = tmp_path / "skill.json"
    path.write_text(_edit(edit))
    with pytest.raises(InputError) as err:
        load_skill(path)
    msg = str(err.value)
    assert msg.startswith(str(path)), msg
    for f in fragments:
        assert f in msg, (f, msg)


def test_the_recorded_skill_is_valid_and_the_bounds_are_not_reached():
    skill = skill_from_json(SKILL, source="repair_558b771.json")
    assert skill.task == "open-box-2" and skill.dbn.n_action_states_ == 7


@pytest.mark.parametrize("text, fragment", [
    ("[" * 200_000, f"nested more than {MAX_JSON_DEPTH} levels"),
    ('{"a": ' * 40 + "1" + "}" * 40, "nested more than"),
    (SKILL[: len(SKILL) // 2], "not valid JSON (line"),
    ("", "not valid JSON"),
    ("[1, 2]", "field format: not a kflog skill file"),
    (json.dumps({"format": "kflog.skill"}), "field schema_version: missing"),
    (json.dumps({"format": "kflog.skill", "schema_version": 2}),
     "field software_version: Field required"),
])
def test_parse_errors_name_the_file(text, fragment):
    with pytest.raises(InputError) as err:
        skill_from_json(text, source="bad.json")
    assert str(err.value).startswith("bad.json: ") and fragment in str(err.value)


def test_brackets_inside_strings_do_not_count_as_nesting():
    text = _edit(_set("notes", "[" * 100 + '\\"{' * 50))
    assert skill_from_json(text).notes.startswith("[[[")


def test_unreadable_and_oversized_files(tmp_path, monkeypatch):
    import kflog.skill.model as ks  # where load_skill reads MAX_SKILL_BYTES

    with pytest.raises(InputError, match="cannot read skill file"):
        load_skill(tmp_path / "missing.json")
    (tmp_path / "bin.json").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(InputError, match="not a text"):
        load_skill(tmp_path / "bin.json")
    monkeypatch.setattr(ks, "MAX_SKILL_BYTES", 1000)
    (tmp_path / "big.json").write_text(SKILL)
    with pytest.raises(InputError, match=r"big.json: \d+ bytes, more than a skill file may"):
        load_skill(tmp_path / "big.json")


def test_the_encoder_config_is_checked_key_by_key():
    assert make_encoder(GridDescriptor.name, GridDescriptor().get_config()).dim == 1049
    with pytest.raises(ValueError, match="no option 'colour'"):
        make_encoder(GridDescriptor.name, {"colour": 1})
    with pytest.raises(ValueError, match=r"lower must be 3 finite numbers \(got \[0, 0\]\)"):
        GridDescriptor(lower=[0, 0])


@pytest.mark.parametrize("text, fragment", [
    ("3:0,0,0.1;3:0,0,0.2", "gives keyframe 3 twice"),
    ("3:1e5,0,0", "at most 1 m long"),
    ("3:1e150,0,0", "at most 1 m long (got 1e+150 m)"),  # the real length, not a clamp
    ("3:0,-3e200,4e200", "(got 5e+200 m)"),
    ("1001:0,0,0", "K must be at most 1000"),
    ("0:0,0,0", "need K >= 1"),
    ("3:nan,0,0", "three finite offsets"),
    ("3:0,0", "three finite offsets"),
    ("three:0,0,0", "must look like 'K:dx,dy,dz'"),
    ("3:0,0,0;" * 3000, "characters long"),
])
def test_bad_perturbations_are_refused(text, fragment):
    with pytest.raises(InputError, match="--perturb") as err:
        parse_perturbations(text)
    assert fragment in str(err.value)


# (command line, option, message fragment); each ends in exit status 2 and one line
BAD_NUMBERS = [
    ("improve --skill s --task close-box-1 --out o --alpha nan", "--alpha", "finite number"),
    ("improve --skill s --task close-box-1 --out o --rollouts 0", "--rollouts", "from 1 to"),
    ("improve --skill s --task close-box-1 --out o --max-episodes -1", "--max-episodes",
     "from 0 to"),
    ("improve --skill s --task close-box-1 --out o --candidates 0", "--candidates", "from 1"),
    ("improve --skill s --task close-box-1 --out o --width 100000", "--width", "from 1 to 2048"),
    ("improve --skill s --task close-box-1 --out o --seed -3", "--seed", "a seed"),
    ("record --task close-box-1 --noise nan", "--camera-noise/--noise", "finite number"),
    ("record --task close-box-1 --noise -0.1", "--camera-noise/--noise", "from 0 to 0.1"),
    ("record --task close-box-1 --demos 0", "--demos", "from 1 to 1000"),
    ("record --task close-box-1 --redo-failed x", "--redo-failed", "integer (got 'x')"),
    ("experiment --out o --max-episodes -1", "--max-episodes", ">= 1"),
    ("experiment --out o --jobs 0", "--jobs", "from 1 to 256"),
    ("execute s.json --height 0", "--height", "from 1 to 2048"),
    ("view a.mcap --web-port 70000", "--web-port", "TCP port"),
    ("view a.mcap --serve-seconds inf", "--serve-seconds", "finite number"),
    ("replay a.mcap --episode -1", "--episode", ">= 0"),
    ("learn a.mcap --out s.json --seed 1e3", "--seed", "integer (got '1e3')"),
]


@pytest.mark.parametrize("argv, option, fragment", BAD_NUMBERS, ids=[b[0] for b in BAD_NUMBERS])
def test_every_numeric_option_is_validated_with_a_message(capsys, argv, option, fragment):
    with pytest.raises(SystemExit) as exc:
        main(argv.split())
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"argument {option}: must be" in err and fragment in err, err


def test_every_numeric_option_uses_a_type_function_of_the_shared_module():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    checked = 0
    for name, p in sub.choices.items():
        for action in p._actions:
            if action.type in (int, float):
                pytest.fail(f"kflog {name} {action.option_strings}: plain {action.type}")
            if action.type is not None and getattr(action.type, "__module__", "") == ty.__name__:
                checked += 1
    assert checked >= 30


def test_type_functions_accept_what_they_should():
    assert ty.positive_int(" 7 ") == 7 and ty.nonneg_int("0") == 0
    assert ty.probability("1") == 1.0 and ty.finite_float("-2.5") == -2.5
    assert ty.positive_float("1e-3") == 1e-3 and ty.port("9090") == 9090
    for f, bad in [(ty.positive_int, "0"), (ty.nonneg_float, "-1"), (ty.probability, "1.5"),
                   (ty.positive_float, "0"), (ty.finite_float, "-inf"), (ty.seed, "2**40")]:
        with pytest.raises(argparse.ArgumentTypeError, match=f"got '{bad}'".replace("*", r"\*")):
            f(bad)


def test_learn_refuses_the_same_log_given_twice_under_any_spelling(tmp_path, capsys,
                                                                   monkeypatch):
    log = tmp_path / "demo.mcap"
    log.write_bytes(b"not read: the duplicate is refused first")
    (tmp_path / "sub").mkdir()
    os.symlink(log, tmp_path / "link.mcap")
    monkeypatch.chdir(tmp_path)
    for spelling in ["demo.mcap", "./demo.mcap", "sub/../demo.mcap", str(log), "link.mcap"]:
        assert main(["learn", "demo.mcap", spelling, "--out", "s.json"]) == 1
        err = capsys.readouterr().err
        assert f"{Path(spelling)} is the same file as demo.mcap; give each file once" in err
    assert not (tmp_path / "s.json").exists()


# ------------------------------------------------ skill JSON beyond the schema
def _cli_error(capsys, argv: list[str]) -> str:
    """``kflog argv`` fails with exit 1 and exactly one error line (no traceback)."""
    assert main(argv) == 1, argv
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("where, text", [
    ("field generation_seed", SKILL.replace('"generation_seed": ', '"generation_seed": '
                                            + "9" * 4999, 1)),
    ("field data", SKILL.replace('"data": [', '"data": [-' + "1" * 5000 + ", ", 1)),
])
def test_a_5000_digit_integer_is_refused_naming_its_field(tmp_path, capsys, where, text):
    assert text != SKILL
    (tmp_path / "big.json").write_text(text)
    err = _cli_error(capsys, ["execute", str(tmp_path / "big.json")])
    assert f"big.json: {where}: an integer of 5000 digits (at most 40)" in err


def test_a_key_given_twice_is_refused_naming_it(tmp_path, capsys):
    raw = SKILL.replace('"task": ', '"task": "close-box-1", "task": ', 1)
    (tmp_path / "dup.json").write_text(raw)
    err = _cli_error(capsys, ["execute", str(tmp_path / "dup.json")])
    assert "dup.json: key 'task' appears twice in one JSON object" in err
    nested = SKILL.replace('"encoder": {', '"encoder": {"dim": 1, ', 1)
    with pytest.raises(InputError, match="key 'dim' appears twice"):
        skill_from_json(nested, "n.json")


def test_a_skill_file_without_schema_version_is_refused(tmp_path, capsys):
    (tmp_path / "old.json").write_text(_edit(lambda r: r.pop("schema_version")))
    err = _cli_error(capsys, ["improve", str(tmp_path / "old.json"),
                              "--out", str(tmp_path / "o.mcap")])
    assert "old.json: field schema_version: missing" in err
    assert not (tmp_path / "o.mcap").exists()


def test_control_characters_from_a_file_are_escaped_in_errors(tmp_path, capsys):
    (tmp_path / "esc.json").write_text(_edit(lambda r: r.__setitem__("\x1b[2J\u202ekey", 1)))
    err = _cli_error(capsys, ["execute", str(tmp_path / "esc.json")])
    assert "field \\x1b[2J\\u202ekey: Extra inputs are not permitted" in err
    assert "\x1b" not in err and "\u202e" not in err


def test_printable_keeps_text_and_line_breaks():
    from kflog.errors import printable

    assert printable("a.json: field é ünï\nnext line") == "a.json: field é ünï\nnext line"
    assert printable("\x1b[2J\r\x00\u200f\U000e0001") == "\\x1b[2J\\x0d\\x00\\u200f\\U000e0001"


def test_an_import_config_with_a_duplicate_key_or_huge_number_is_refused(tmp_path):
    from kflog.ros2 import load_config

    (tmp_path / "c.json").write_text('{"teacher": "a", "teacher": "b"}')
    with pytest.raises(InputError, match=r"c.json: key 'teacher' appears twice"):
        load_config(tmp_path / "c.json")
    (tmp_path / "n.json").write_text('{"crop_min": [' + "1" * 5000 + ", 0, 0]}")
    with pytest.raises(InputError, match=r"n.json: field crop_min: an integer of 5000 digits"):
        load_config(tmp_path / "n.json")


def test_a_nan_translation_is_reported_as_the_translation():
    import numpy as np

    from kflog.ros2.tf_buffer import TfBuffer

    tf = TfBuffer(source="bag0")
    with pytest.raises(InputError) as err:
        tf.add("base", "hand", 5, np.array([np.nan, 0.0, 0.1]), np.array([0.0, 0, 0, 1]),
               static=False)
    assert str(err.value) == ("bag0: /tf: transform base -> hand at 5 ns: translation "
                              "[nan, 0.0, 0.1] is not finite")
    with pytest.raises(InputError, match=r"rotation \[0.0, 0.0, 0.0, 0.0\] is not finite or a "
                                         "zero quaternion"):
        tf.add("base", "hand", 5, np.zeros(3), np.zeros(4), static=False)


def test_names_from_a_log_are_escaped_when_printed(tmp_path, capsys):
    import schemas as s
    from kflog.log import LogWriter

    with LogWriter(tmp_path / "esc.mcap", fsync=False) as w:
        pose = s.Pose(position=[0.0, 0, 0], orientation=[0, 0, 0, 1])
        w.write("/ee\x1b[2J\x07", s.EndEffectorPose(pose=pose), 1)
    assert main(["info", str(tmp_path / "esc.mcap")]) == 0
    out = capsys.readouterr().out
    assert "/ee\\x1b[2J\\x07" in out and "\x1b" not in out and "\x07" not in out
