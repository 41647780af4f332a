"""The ``kflog`` command is consistent: defaults in help, one method spelling, the task
taken from the skill everywhere, keyframes numbered from 1 in input and output."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
from pathlib import Path

import pytest

from kflog.app.cli import build_parser, main
from kflog.app.cli.cmd_experiment import parse_settings
from learners.policy_search import ALPHA, N_CANDIDATES, SearchConfig

DATA = Path(__file__).parent / "data" / "repair_558b771.json"


def _parsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    out = {parser.prog: parser}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                out |= _parsers(sub)
    return out


def _option_help(help_text: str, option: str) -> str:
    """The help of ``option`` in a ``--help`` text, on one line."""
    lines = help_text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"  {option}"))
    end = next((i for i in range(start + 1, len(lines))
                if re.match(r"  -", lines[i]) or not lines[i].strip()), len(lines))
    return " ".join(line.strip() for line in lines[start:end])


def _run(argv: list[str]) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    return code, out.getvalue()


@pytest.fixture
def skill(tmp_path: Path) -> Path:
    """The recorded repair run's skill file (task open-box-2, camera 80 x 60)."""
    path = tmp_path / "skill.json"
    path.write_text(json.loads(DATA.read_text())["skill"])
    return path


def test_help_shows_the_defaults_of_improve() -> None:
    text = _parsers(build_parser())["kflog improve"].format_help()
    cfg = SearchConfig()
    expected = {"--method": "bo-pi2", "--rollouts": str(cfg.rollouts_per_episode),
                "--max-episodes": str(cfg.max_episodes), "--alpha": str(ALPHA),
                "--candidates": str(N_CANDIDATES), "--seed": "0", "--perturb": "none"}
    for option, value in expected.items():
        shown = _option_help(text, option)
        assert re.search(rf"\(default:? {re.escape(value)}\b", shown), (option, shown)
    text = _parsers(build_parser())["kflog experiment"].format_help()
    assert f"(default {cfg.max_episodes}," in _option_help(text, "--max-episodes")


def test_every_option_with_a_default_shows_it() -> None:
    for prog, parser in _parsers(build_parser()).items():
        text = parser.format_help()
        for action in parser._actions:
            default = action.default
            if (not action.option_strings or default in (None, False, [], "")
                    or default is argparse.SUPPRESS):
                continue
            shown = _option_help(text, action.option_strings[0])
            assert "default" in shown, f"{prog} {action.option_strings[0]}: {shown}"


def test_epilog_examples_are_kept_as_written() -> None:
    text = _parsers(build_parser())["kflog improve"].format_help()
    assert "\n  kflog improve skill.json --perturb paper --method bo-pi2" in text


def test_both_method_spellings_are_read_and_one_is_printed(skill: Path, tmp_path: Path) -> None:
    code, out = _run(["improve", str(skill), "--method", "bo_pi2", "--perturb",
                      "none", "--max-episodes", "0", "--out", str(tmp_path / "run.mcap")])
    assert code == 0
    assert out.startswith("bo-pi2 ") and "bo_pi2" not in out
    assert parse_settings(["bo_pi2.alpha=2", "pi2_es_cov.h=5"]) == {
        "bo-pi2": {"alpha": 2.0}, "pi2-es-cov": {"h": 5}}


def test_improve_takes_the_task_from_the_skill(skill: Path, tmp_path: Path) -> None:
    code, out = _run(["improve", str(skill), "--perturb", "none",
                      "--max-episodes", "0", "--json", "--out", str(tmp_path / "a.mcap")])
    assert code == 0
    result = json.loads(out)
    assert result["task"] == "open-box-2" and result["method"] == "bo-pi2"


def test_improve_refuses_another_task_than_the_skills(skill: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "b.mcap"
    assert main(["improve", str(skill), "--task", "close-box-1", "--out",
                 str(out)]) == 1
    err = capsys.readouterr().err
    assert "learned for 'open-box-2', not 'close-box-1'" in err and str(skill) in err
    assert not out.exists()


def test_keyframes_are_numbered_from_1_in_and_out(skill: Path) -> None:
    code, out = _run(["execute", str(skill), "--perturb", "2:0,0,0", "--json"])
    assert code in (0, 3)
    numbers = [k["keyframe"] for k in json.loads(out)["keyframes"]]
    assert numbers == list(range(1, len(numbers) + 1))
    code, text = _run(["execute", str(skill), "--perturb", f"{len(numbers)}:0,0,0"])
    assert code in (0, 3)
    table = text.split("keyframe  expected goal", 1)[1].splitlines()[1:]
    assert [int(row.split()[0]) for row in table if row.strip()] == numbers
    for k in (0, len(numbers) + 1):  # K counts from 1: 0 and K + 1 are refused
        assert main(["execute", str(skill), "--perturb", f"{k}:0,0,0.01"]) == 1
