"""Every ``--help`` example of every ``kflog`` subcommand runs, in order, in one folder.

The examples are what ``kflog COMMAND --help`` prints under its ``examples:`` heading
(any heading line starting with "example" and ending with ":"), up to the next blank
line: each line indented by two spaces is a command, a trailing backslash continues it
on the next line and ``#`` starts a comment, as in a shell. They run in one temporary
folder, command after command in the order of :data:`ORDER` (record, info, learn, ...),
so each finds the files the earlier ones wrote. A command the same as one already run
(the ``kflog record`` line other commands repeat, to say where their files come from;
comments aside) runs once. ``kflog`` lines run in-process through
:func:`kflog.app.cli.main`, after bash has split and expanded their words (quotes,
globs) as a shell does; other lines (the ``head -c`` of recover's example) run in bash.

The only changes made to what the help prints, to keep the test fast, are the values of
:data:`SMALLER`: an option given there is lowered to that value (or added with it when
the line does not give it), e.g. two demonstrations at 80 x 60 instead of six at
160 x 120; two repair episodes of three rollouts (one episode makes no update for
``kflog reupdate`` to recompute, nor do two of two rollouts); one task and one seed in the
experiment, its repairs of two rollouts an episode (``--set``, given once per value:
:data:`REPEATED`).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
import subprocess
from pathlib import Path

import pytest

from kflog.app.cli import build_parser, main

#: The commands, in the order their examples run (each needs the files of earlier ones).
ORDER = ["", "record", "info", "learn", "execute", "improve", "reupdate", "view", "replay",
         "recover", "export ros2", "import ros2", "experiment", "compare"]

#: Per command, options whose values are lowered (or added) to keep the test fast.
SMALLER: dict[str, dict[str, list[str]]] = {
    "record": {"--demos": ["2"], "--width": ["80"], "--height": ["60"]},
    "improve": {"--max-episodes": ["2"], "--rollouts": ["3"]},
    "experiment": {"--seeds": ["1"], "--tasks": ["close-box-1"], "--max-episodes": ["1"],
                   "--demos": ["2"], "--jobs": ["1"],
                   "--set": ["bo-pi2.rollouts_per_episode=2",
                             "pi2-es-cov.rollouts_per_episode=2"]},
}

#: Options given once per value (argparse "append"): each of their :data:`SMALLER` values
#: is added as ``OPTION VALUE``.
REPEATED = {"--set"}

#: Exit codes an example may end with besides 0: `kflog execute` exits 3 when the
#: (perturbed) skill fails the task, `kflog replay --check` when the outcome differs.
OTHER_EXIT = {"execute": {3}, "replay": {3}}


def parsers(parser: argparse.ArgumentParser, name: str = "") -> dict[str, argparse.ArgumentParser]:
    """Every parser under ``parser`` by command name ('' the top level, 'export ros2')."""
    out = {name: parser}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                out |= parsers(sub, f"{name} {sub_name}".strip())
    return out


def help_examples(help_text: str) -> list[str]:
    """The example command lines of one ``--help`` text (continuations joined)."""
    lines: list[str] = []
    in_block = False
    for raw in help_text.splitlines():
        if re.fullmatch(r"[Ee]xamples?\b.*:", raw):
            in_block = True
        elif not raw.strip():
            in_block = False
        elif in_block and lines and lines[-1].endswith("\\"):
            lines[-1] = lines[-1][:-1].rstrip() + " " + raw.strip()
        elif in_block and re.match(r"  \S", raw):
            lines.append(raw.strip())
    return lines


def shell_words(line: str, cwd: Path) -> list[str]:
    """The arguments bash gives ``kflog`` for ``line`` (quotes, globs, comments)."""
    script = "kflog() { printf '%s\\0' \"$@\"; }\n" + line
    done = subprocess.run(["bash", "-c", script], cwd=cwd, capture_output=True, check=True)
    return done.stdout.decode().split("\0")[:-1]


def smaller(command: str, argv: list[str]) -> list[str]:
    """``argv`` with the :data:`SMALLER` values of ``command``."""
    argv = list(argv)
    for option, values in SMALLER.get(command, {}).items():
        if option in REPEATED:
            for value in values:
                argv += [option, value]
            continue
        if option not in argv:
            argv += [option, *values]
            continue
        i = argv.index(option) + 1
        j = i
        while j < len(argv) and not argv[j].startswith("--"):
            j += 1
        given = argv[i:j]
        if len(values) == 1 and len(given) == 1 and given[0].isdigit():
            values = [str(min(int(given[0]), int(values[0])))]
        argv[i:j] = values
    return argv


@pytest.mark.slow
def test_every_command_has_runnable_examples(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """Run every example, in order, in one folder; each must succeed."""
    by_name = parsers(build_parser())
    commands = [n for n in by_name if n not in ("export", "import")]  # their targets count
    assert sorted(commands) == sorted(ORDER), "add the new command to ORDER"
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("COLUMNS", "100")
    done: set[str] = set()
    printed: list[str] = []
    for name in ORDER:
        examples = help_examples(by_name[name].format_help())
        assert examples, f"kflog {name} --help shows no example"
        for line in examples:
            if not line.startswith("kflog "):
                if line not in done:
                    subprocess.run(["bash", "-c", line], cwd=tmp_path, check=True)
                done.add(line)
                continue
            words = shell_words(line, tmp_path)
            if shlex.join(words) in done:
                continue
            done.add(shlex.join(words))
            command = next((n for n in sorted(ORDER, key=len, reverse=True)
                            if n and " ".join(words).startswith(n)), "")
            argv = smaller(command, words)
            out = io.StringIO()
            with contextlib.redirect_stdout(out):
                try:
                    code = main(argv)
                except SystemExit as exc:  # --help
                    code = exc.code
            printed.append(out.getvalue())
            assert code in {0} | OTHER_EXIT.get(command, set()), (
                f"`{line}` (run as kflog {' '.join(argv)}) exited {code}:\n{out.getvalue()}")
    assert (tmp_path / "results" / "results.md").is_file()
    assert (tmp_path / "crashed.mcap").is_file()  # recovered from the cut log
    assert not (tmp_path / "crashed.mcap.partial").exists()
    assert "bo-pi2" in "".join(printed) and "bo_pi2" not in "".join(printed)  # one spelling
    assert (tmp_path / "compare.rrd").stat().st_size > 0


#: Options whose value is a file or folder a command writes.
WRITES = ("--out", "--learn-log")


def _written(words: list[str]) -> set[str]:
    """The paths a kflog example line writes (``--out``-like options, ``> FILE``)."""
    out = {words[i + 1] for i, w in enumerate(words[:-1]) if w in WRITES}
    return out


def _read(words: list[str], parser: argparse.ArgumentParser) -> list[str]:
    """The positional arguments of a kflog example line that name files or folders."""
    takes_value = {o for a in parser._actions if a.nargs != 0 for o in a.option_strings}
    out, skip = [], False
    for w in words:
        if skip:
            skip = False
        elif w.startswith("-"):
            skip = w in takes_value
        elif "/" in w or re.search(r"\.(json|mcap|rrd|partial)$", w):
            out.append(w)
    return out


def _made_by(path: str, written: set[str]) -> bool:
    """``path`` (or glob) is one of ``written`` or lies in a written folder."""
    return any(path == w or (w.endswith("/") and path.startswith(w)) for w in written)


@pytest.mark.parametrize("name", [n for n in ORDER if n])
def test_every_help_block_makes_the_files_it_reads(name: str) -> None:
    """Each ``--help``'s examples run pasted into an empty folder: every file or folder
    a kflog line reads is written by an earlier line of the same block (``--out``, a
    shell redirection), so no block needs another command's files."""
    by_name = parsers(build_parser())
    written: set[str] = set()
    for line in help_examples(by_name[name].format_help()):
        code = line.split("#")[0]
        if not code.startswith("kflog "):  # e.g. `head -c N IN > OUT`
            written |= set(re.findall(r">\s*(\S+)", code))
            continue
        words = shlex.split(code)[1:]
        command = next(n for n in sorted(ORDER, key=len, reverse=True)
                       if n and " ".join(words).startswith(n))
        for path in _read(words[len(command.split()):], by_name[command]):
            assert _made_by(path, written), (
                f"kflog {name} --help: `{line}` reads {path}, which no earlier line of the "
                "block writes")
        written |= _written(words)
