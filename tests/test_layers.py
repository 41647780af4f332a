"""The package layers: who may import whom, public names across packages, own docs cited."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("kflog", "learners", "replay", "schemas")


def _imports(path: Path) -> list[str]:
    """Every module a file imports (absolute names), including lazy imports."""
    names = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names += [node.module] + [f"{node.module}.{a.name}" for a in node.names]
    return names


def _files(package: str):
    return sorted((ROOT / package).rglob("*.py"))


def _top(name: str) -> str:
    return name.split(".")[0]


@pytest.mark.parametrize("path", _files("kflog"), ids=lambda p: str(p.relative_to(ROOT)))
def test_kflog_core_imports_neither_replay_nor_the_app_layer(path):
    rel = path.relative_to(ROOT / "kflog")
    if rel.parts[0] == "app" or rel.name == "__main__.py":  # python -m kflog runs the CLI
        return
    bad = [n for n in _imports(path) if _top(n) == "replay" or n.startswith("kflog.app")]
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


@pytest.mark.parametrize("path", _files("replay"), ids=lambda p: str(p.relative_to(ROOT)))
def test_replay_does_not_import_the_app_layer(path):
    assert not [n for n in _imports(path) if n.startswith("kflog.app")]


@pytest.mark.parametrize("path", _files("learners"), ids=lambda p: str(p.relative_to(ROOT)))
def test_learners_stay_pure(path):
    bad = [n for n in _imports(path) if _top(n) in ("kflog", "replay", "schemas", "rerun")]
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


@pytest.mark.parametrize("package", PACKAGES)
def test_only_public_names_cross_packages(package):
    bad = []
    for path in _files(package):
        for name in _imports(path):
            parts = name.split(".")
            if parts[0] in PACKAGES and parts[0] != package and any(
                    p.startswith("_") and p != "__version__" for p in parts[1:]):
                bad.append(f"{path.relative_to(ROOT)}: {name}")
    assert not bad


def test_code_cites_the_projects_own_algorithms_document():
    doc = (ROOT / "docs" / "algorithms.md").read_text()
    sections = set(re.findall(r"^#+ §(\d+(?:\.\d+)*) ", doc, flags=re.M))
    cited = []
    for folder in (*PACKAGES, "tests", "benchmarks", "scripts", "docs"):
        for path in sorted((ROOT / folder).rglob("*")):
            if path.suffix not in (".py", ".md", ".sh") or path.name == "test_layers.py":
                continue
            text = path.read_text()
            assert "ALGORITHMS" + ".md" not in text, path
            cited += [(path, s) for s in re.findall(r"algorithms\.md §(\d+(?:\.\d+)*)", text)]
    assert cited
    missing = [(str(p.relative_to(ROOT)), s) for p, s in cited if s not in sections]
    assert not missing, missing
