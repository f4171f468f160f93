"""The bundled sweeps: each loads by name from any folder, is named as its file, described,
and based on a bundled scenario; a file of that name wins; a relative `base` of a bundled sweep
starts inside the package; an unknown name is one problem naming the bundled sweeps. No
simulation (tests/test_packaging.py checks that the wheel ships them)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from phalanx.scenario._load import bundled_names
from phalanx.sweep._spec import (
    SweepFileError,
    bundled_sweep_dir,
    bundled_sweep_names,
    bundled_sweep_text,
    bundled_sweeps,
    is_sweep,
    is_sweep_text,
    load_sweep,
    plan_from_text,
    sweep_source,
)

from ._synthetic import gains_file


@pytest.mark.parametrize("name", bundled_sweep_names())
def test_every_bundled_sweep_loads_by_name_from_any_folder(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # not the checkout: nothing is read relative to the folder
    text = bundled_sweep_text(name)
    assert is_sweep_text(text) and is_sweep(name)
    data = tomllib.loads(text)
    assert data["name"] == name  # the store, summary and report are labelled by it
    assert bundled_sweeps()[name] == data["description"] != ""
    assert data["base"] in bundled_names()  # what a user has wherever phalanx is installed
    plan = load_sweep(name)
    assert plan.source == name and plan.spec.name == name and plan.n_runs >= 1
    assert not list(tmp_path.iterdir())


def test_a_file_of_that_name_wins_over_the_bundled_sweep(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper-mc").write_text(gains_file(tmp_path).read_text())
    plan = load_sweep("paper-mc")
    assert plan.source == "paper-mc" and plan.spec.name != "paper-mc"
    assert sweep_source("paper-mc")[2] == Path(".")  # a relative base starts beside it


def test_a_bundled_sweeps_relative_base_starts_inside_the_package(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    name, text, folder = sweep_source("paper-gains")
    assert (folder / "paper-gains.toml").read_text() == text == bundled_sweep_text(name)
    assert folder.samefile(str(bundled_sweep_dir()))
    relative = text.replace(
        'base = "paper-sine"', 'base = "../../scenario/bundled/paper-sine.toml"'
    )
    assert relative != text
    plan = plan_from_text(relative, name, folder)
    assert plan.base_toml == load_sweep("paper-gains").base_toml


@pytest.mark.parametrize(
    ("name", "fragment"),
    [
        ("nosuch", "no such sweep file, and not a bundled sweep (bundled sweeps: chattering, "),
        ("paper-mcc", "(did you mean 'paper-mc'?)"),
        ("sweeps/paper-mc.toml", "(did you mean 'paper-mc'?)"),  # the path of phalanx 0.1.0
        ("paper-sine", "is a bundled scenario, not a sweep"),
    ],
)
def test_an_unknown_sweep_is_one_problem_naming_the_bundled_sweeps(name, fragment, tmp_path,
                                                                   monkeypatch):  # fmt: skip
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SweepFileError) as exc:
        load_sweep(name)
    (line,) = str(exc.value).splitlines()
    assert line.startswith(f"{name}: ") and fragment in line
    assert all(n in line for n in bundled_sweep_names())
    assert not is_sweep(name)


def test_a_folder_is_not_a_sweep(tmp_path):
    with pytest.raises(SweepFileError, match="is not a regular file"):
        load_sweep(tmp_path)
