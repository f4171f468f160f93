"""The architecture holds: layers import downwards only (the import-linter contract in
pyproject.toml, which `.ci/run` runs as `lint-imports`), and no private name crosses a package.

A module's private names (a leading underscore) are for its own package: `phalanx.env` may use
`phalanx.sim`'s public step (sense, control, advance), not `phalanx.sim._sampled._event`.
Private *modules* are how every package is laid out (diffrax's convention), so importing a
public name from `phalanx.control._base` is fine; importing `_something` from another package
is not.
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "phalanx"


def _package_of(module: str) -> str:
    """phalanx.sim._step -> phalanx.sim; phalanx._errors -> phalanx (the top-level modules)."""
    parts = module.split(".")
    if len(parts) >= 2 and (SRC / parts[1]).is_dir():
        return ".".join(parts[:2])
    return "phalanx"


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _resolve(module: str, node: ast.ImportFrom, is_package: bool) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def private_crossings() -> list[str]:
    found = []
    for path in sorted(SRC.rglob("*.py")):
        module = _module_name(path)
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if not isinstance(node, ast.ImportFrom):
                continue
            target = _resolve(module, node, path.name == "__init__.py")
            if not target.startswith("phalanx"):
                continue
            for alias in node.names:
                name = alias.name
                if not name.startswith("_") or name.startswith("__"):
                    continue
                where = SRC.parent / Path(*f"{target}.{name}".split("."))
                if where.with_suffix(".py").exists() or where.is_dir():
                    continue  # a private module, imported as a module: the package layout
                if _package_of(target) != _package_of(module):
                    found.append(f"{module} (line {node.lineno}) imports {target}.{name}")
    return found


def test_no_private_name_crosses_a_package():
    assert private_crossings() == []


def test_the_checker_sees_a_crossing(tmp_path, monkeypatch):
    """The check is not vacuous: a private name imported across packages is found."""
    fake = tmp_path / "phalanx"
    (fake / "sim").mkdir(parents=True)
    (fake / "env").mkdir()
    (fake / "__init__.py").write_text("")
    (fake / "sim" / "__init__.py").write_text("")
    (fake / "sim" / "_sampled.py").write_text("def _event(): pass\n")
    (fake / "env" / "__init__.py").write_text("from ..sim._sampled import _event\n")
    monkeypatch.setattr(sys.modules[__name__], "SRC", fake)
    assert private_crossings() == ["phalanx.env (line 1) imports phalanx.sim._sampled._event"]


def test_the_layers_contract_holds():
    """import-linter's layers contract of pyproject.toml (CI runs it too, as `lint-imports`)."""
    exe = shutil.which("lint-imports") or str(Path(sys.executable).parent / "lint-imports")
    if not Path(exe).exists():
        pytest.skip("import-linter is not installed (pip install -e '.[test]')")
    root = SRC.parents[1]
    done = subprocess.run([exe], cwd=root, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-3000:]
