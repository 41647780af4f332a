"""Every subcommand follows one grammar (kflog/app/cli/_grammar.py).

The test walks the parser of every subcommand: the main input is positional with a
metavar naming its kind; every written output is ``--out``; old spellings are hidden;
``--overwrite``, ``--json``, ``--seed`` and ``--quiet`` are where they apply; every
``--help`` that can exit 3 says so.
"""

from __future__ import annotations

import argparse

import pytest

from kflog.app.cli import build_parser

#: Metavars of main inputs.
INPUT_KINDS = {"LOG", "SKILL", "BAG", "DIR"}
#: Options that write a file or folder (only --out, plus a named second output).
OUTPUT_OPTIONS = {"--out", "--learn-log"}
#: Old spellings, hidden.
DEPRECATED = {"--log", "--save", "--skill", "--no-progress"}
#: Commands without a positional input, and why.
NO_INPUT = {"record": "it makes demonstrations", "experiment": "it makes whole cases"}
#: Commands without --out, and why.
NO_OUTPUT = {"info": "it only reads", "reupdate": "it only reads and recomputes",
             "compare": "it only reads results folders"}
#: Commands whose --out is not replaced by --overwrite, and why.
NO_OVERWRITE = {"experiment": "its --out folder is resumed, never replaced"}
#: Long-running commands, which show progress and take --quiet.
LONG = {"record", "improve", "experiment"}
#: Commands that take a seed.
SEEDED = {"record", "execute", "improve", "learn", "replay"}
#: Commands that can exit 3, and so list the exit codes in --help.
EXIT_3 = {"execute", "replay"}


def _leaves(parser: argparse.ArgumentParser, prefix: str = "",
            ) -> dict[str, argparse.ArgumentParser]:
    out = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.update(_leaves(sub, f"{prefix}{name} "))
    return out or {prefix.strip(): parser}


LEAVES = _leaves(build_parser())


def _options(p: argparse.ArgumentParser, *, hidden: bool | None = None) -> set[str]:
    return {o for a in p._actions for o in a.option_strings
            if hidden is None or (a.help == argparse.SUPPRESS) == hidden}


def test_there_are_commands_to_check():
    assert {"record", "learn", "execute", "improve", "view", "replay", "info", "recover",
            "reupdate", "experiment", "import ros2", "export ros2"} <= set(LEAVES)


@pytest.mark.parametrize("name", sorted(LEAVES))
def test_the_grammar(name: str) -> None:
    p = LEAVES[name]
    top = name.split()[0]
    positional = [a for a in p._actions if not a.option_strings and a.help != argparse.SUPPRESS]
    if top in NO_INPUT:
        assert not positional, name
    else:
        assert positional and positional[0].metavar in INPUT_KINDS, (
            name, [(a.dest, a.metavar) for a in positional])
    shown = _options(p, hidden=False)
    writes = {o for o in shown if o in OUTPUT_OPTIONS}
    assert not shown & DEPRECATED, f"{name}: old spellings must be hidden"
    assert not {o for o in shown if o in ("--save", "--log", "--output")}, name
    if top in NO_OUTPUT:
        assert "--out" not in shown, name
    else:
        assert "--out" in writes, f"{name}: its output must be --out"
        if top not in NO_OVERWRITE:
            assert "--overwrite" in shown, f"{name}: --out needs --overwrite"
    if top not in ("experiment",):
        assert "--json" in shown or top in ("view",), f"{name}: --json"
    if top in LONG:
        assert "--quiet" in shown, f"{name}: long commands take --quiet"
    if top in SEEDED:
        assert "--seed" in shown, f"{name}: --seed"
    for action in p._actions:  # one spelling of metavars for files
        if action.metavar and action.metavar.lower() in ("log", "logs", "input", "skill"):
            assert action.metavar.isupper(), (name, action.metavar)
    if top in EXIT_3:
        assert "exit codes:" in p.format_help(), f"{name}: --help must list the exit codes"


def test_the_main_help_lists_the_exit_codes():
    assert "exit codes:" in build_parser().format_help()


def test_a_deprecated_spelling_still_works_and_says_so(capsys):
    p = LEAVES["execute"]
    args = p.parse_args(["skill.json", "--log", "x.mcap"])
    assert str(args.out) == "x.mcap"
    assert "--log is deprecated" in capsys.readouterr().err
