"""The documentation is true: every `file: name` that docs/equations.md points to exists, and
every code block of docs/python.md runs, in order, in one namespace (the tour a user follows)."""

from __future__ import annotations

import ast
import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "phalanx"
DOCS = ROOT / "docs"


def _defined(path: Path) -> set[str]:
    """Top-level names of a module and `Class.member` names of its classes."""
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.ClassDef):
            names.add(node.name)
        if isinstance(node, ast.ClassDef):
            for item in node.body:
                if isinstance(item, ast.FunctionDef):
                    names.add(f"{node.name}.{item.name}")
                elif isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
                    names.add(f"{node.name}.{item.target.id}")
        elif isinstance(node, ast.Assign):
            names |= {t.id for t in node.targets if isinstance(t, ast.Name)}
    return names


def _references(text: str) -> list[tuple[str, list[str]]]:
    """(`file.py`, [names]) of every `path/file.py: name, name` in code spans of `text`."""
    refs = []
    for span in re.findall(r"`([^`]+\.py: [^`]+)`", text):
        path, _, names = span.partition(": ")
        listed = [re.sub(r"\s*\(.*?\)", "", n).strip() for n in names.split(",")]
        refs.append((path, [n for n in listed if n]))
    return refs


def test_every_file_and_name_of_equations_md_exists():
    refs = _references((DOCS / "equations.md").read_text())
    assert len(refs) >= 15  # the table is parsed
    for path, names in refs:
        module = SRC / path
        assert module.is_file(), path
        defined = _defined(module)
        for name in names:
            assert name in defined or name.split(".")[0] in defined, (path, name)


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def _run_blocks(page: str) -> int:
    """Run every code block of docs/`page`, in order, in one namespace, naming the block that
    fails; returns how many there were."""
    blocks = _python_blocks((DOCS / page).read_text())
    namespace: dict = {"__name__": "__docs__"}
    for k, block in enumerate(blocks):
        try:
            exec(compile(block, f"docs/{page} block {k + 1}", "exec"), namespace)
        except Exception as exc:  # name the block that failed
            raise AssertionError(f"docs/{page}, code block {k + 1}: {exc!r}") from exc
    return len(blocks)


@pytest.mark.slow
def test_python_guide_runs_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _run_blocks("python.md") >= 8
    assert os.path.isfile("run.nc") and os.path.isdir("gains.zarr")


@pytest.mark.slow
def test_results_guide_loading_prints_what_it_shows(tmp_path, monkeypatch, capsys):
    """docs/results.md "Loading": the command it names, then its code block as written (the
    result's path aside), prints the output the page shows."""
    from typer.testing import CliRunner

    from phalanx.cli._commands import app

    text = (DOCS / "results.md").read_text()
    section = text[text.index("## Loading") :]
    (block,) = _python_blocks(section[: section.index("```text")])
    shown = section[section.index("```text") + len("```text\n") :].split("```")[0]
    run = tmp_path / "docs-run"
    args = ["run", "paper-sine", "--out", str(run), "--set", "sim.t_final=2", "--no-figures", "-q"]
    assert CliRunner().invoke(app, args).exit_code == 0
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    code = compile(block.replace("/tmp/docs-run", str(run)), "docs/results.md Loading", "exec")
    exec(code, {})
    printed = [line.rstrip() for line in capsys.readouterr().out.splitlines()]
    assert printed == shown.splitlines()  # pandas pads the index header with spaces


@pytest.mark.slow
@pytest.mark.parametrize("page", ["hardware.md"])
def test_guide_code_blocks_run_as_written(page, tmp_path, monkeypatch):
    """Every code block of a guide page runs, in order, in one namespace."""
    monkeypatch.chdir(tmp_path)
    assert _run_blocks(page) >= 1
