"""The package as users install it: every file phalanx reads at run time (the bundled scenarios
and sweeps, the report's template, the py.typed marker) is listed here and is in the wheel built
from this tree; every sweep and scenario the README, docs and examples name is bundled (a sweep
removed from the package fails here); the wheel's metadata carries the version of
`phalanx.__version__`, the license and the console script. `.ci/check-wheel` installs the wheel
into a fresh environment and runs it outside the checkout."""

from __future__ import annotations

import email.parser
import fnmatch
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import phalanx as px
from phalanx.scenario._load import bundled_names
from phalanx.sweep._spec import bundled_sweep_names

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "phalanx"

# Every file of the package that is not Python source, as a pattern under src/phalanx, and what
# reads it at run time.
RUNTIME_FILES = {
    "scenario/bundled/*.toml": "scenario/_load.py: bundled_dir (load_scenario, phalanx scenarios)",
    "sweep/bundled/*.toml": "sweep/_spec.py: bundled_sweep_dir (load_sweep, phalanx sweeps)",
    "reports/templates/report.html.j2": "reports/_page.py: the PackageLoader (phalanx report)",
    "py.typed": "type checkers (PEP 561): phalanx ships its annotations",
}
# How phalanx's code reaches those files: (package, folder) of each importlib.resources.files
# and jinja2.PackageLoader call. A new one needs its files above.
RESOURCE_FOLDERS = {
    ("phalanx.scenario", "bundled"),
    ("phalanx.sweep", "bundled"),
    ("phalanx.reports", "templates"),
}

DOCUMENTS = ("README.md", "docs/*.md", "examples/**/*.py", "src/phalanx/sweep/bundled/*.toml")
SWEEP_NAMES = re.compile(
    r"phalanx sweep (?!-)([\w./-]+)|phalanx sweeps --show ([\w.-]+)|load_sweep\(\s*\"([^\"]+)\""
)
SCENARIO_NAMES = re.compile(
    r"phalanx (?:run|compare|attack) (?!-)([\w./-]+)|phalanx scenarios --show ([\w.-]+)"
    r"|load_scenario\(\s*\"([^\"]+)\""
)


def _package_files() -> list[str]:
    """Every file under src/phalanx that is not Python source or its byte code."""
    return sorted(
        str(f.relative_to(SRC))
        for f in SRC.rglob("*")
        if f.is_file() and "__pycache__" not in f.parts and f.suffix not in (".py", ".pyc")
    )


def _runtime_files() -> list[str]:
    return sorted(f for f in _package_files() if any(fnmatch.fnmatch(f, p) for p in RUNTIME_FILES))


def _named(pattern: re.Pattern) -> set[str]:
    """What the documents name with `pattern`: names, not files of a user's (*.toml) nor
    placeholders (NAME, FILE, `...`)."""
    names = set()
    for glob in DOCUMENTS:
        for path in ROOT.glob(glob):
            for m in pattern.finditer(path.read_text()):
                name = next(g for g in m.groups() if g).rstrip(".")
                if name and not name.endswith(".toml") and not name.isupper():
                    names.add(name)
    return names


def test_every_data_file_of_the_package_is_a_listed_runtime_file():
    assert _package_files() == _runtime_files()  # nothing shipped that is not listed
    for pattern in RUNTIME_FILES:
        assert any(fnmatch.fnmatch(f, pattern) for f in _package_files()), pattern


def test_every_resource_folder_the_code_reads_is_listed():
    found = set()
    for path in SRC.rglob("*.py"):
        text = path.read_text()
        found |= set(re.findall(r"resources\.files\(\s*\"([\w.]+)\"\s*\)\s*/\s*\"([\w-]+)\"", text))
        found |= set(re.findall(r"PackageLoader\(\s*\"([\w.]+)\",\s*\"([\w-]+)\"", text))
    assert found == RESOURCE_FOLDERS
    for package, folder in RESOURCE_FOLDERS:
        prefix = f"{package.removeprefix('phalanx.').replace('.', '/')}/{folder}/"
        assert any(p.startswith(prefix) for p in RUNTIME_FILES), (package, folder)


def test_every_sweep_and_scenario_the_documents_name_is_bundled():
    sweeps = _named(SWEEP_NAMES)
    assert {"paper-mc", "paper-gains", "hardened-mc", "hardware-delay"} <= sweeps  # it parses
    assert sweeps <= set(bundled_sweep_names())
    scenarios = _named(SCENARIO_NAMES)
    assert {"paper-sine", "paper-impulse"} <= scenarios
    assert scenarios <= set(bundled_names())
    listing = (ROOT / "docs" / "sweeps.md").read_text()  # and every bundled sweep is documented
    assert [n for n in bundled_sweep_names() if f"`{n}`" not in listing] == []


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> zipfile.ZipFile:
    """The wheel of this tree, built as pip builds it (no network: hatchling, of the test
    extra, is used from this environment)."""
    pytest.importorskip("hatchling", reason="the test extra's hatchling builds the wheel")
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
         "--wheel-dir", str(out), str(ROOT)],
        check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    (path,) = out.glob("phalanx-*.whl")
    with zipfile.ZipFile(path) as zf:
        yield zf


def test_the_wheel_holds_every_runtime_file(wheel):
    names = set(wheel.namelist())
    missing = [f for f in _runtime_files() if f"phalanx/{f}" not in names]
    assert missing == []
    shipped = {n.removeprefix("phalanx/sweep/bundled/") for n in names}
    # the sweeps the documents name, not only those of this tree: removing one fails here too
    for name in _named(SWEEP_NAMES) | set(bundled_sweep_names()):
        assert f"{name}.toml" in shipped, name
    for name in _named(SCENARIO_NAMES) | set(bundled_names()):
        assert f"phalanx/scenario/bundled/{name}.toml" in names, name
    sources = {str(f.relative_to(SRC.parent)) for f in SRC.rglob("*.py")}
    assert sources <= names  # every module


def test_the_wheel_metadata_has_the_version_license_and_command(wheel):
    (info,) = {n.split("/")[0] for n in wheel.namelist() if ".dist-info/" in n}
    meta = email.parser.Parser().parsestr(wheel.read(f"{info}/METADATA").decode())
    assert meta["Name"] == "phalanx" and meta["Version"] == px.__version__
    assert info == f"phalanx-{px.__version__}.dist-info"
    assert meta["License-Expression"] == "MIT" and meta["License-File"] == "LICENSE"
    assert "MIT License" in wheel.read(f"{info}/licenses/LICENSE").decode()
    assert meta["Keywords"] and len(meta.get_all("Classifier") or []) >= 5
    entry_points = wheel.read(f"{info}/entry_points.txt").decode()
    assert "phalanx = phalanx.cli:main" in entry_points
