"""Sweep files: every problem reported at once, `--set` on the base scenario, recognising a
sweep file, and chunks that are blocks of one grid cell's samples. No simulation."""

from __future__ import annotations

import pytest

from phalanx.scenario._load import bundled_dir
from phalanx.sweep._spec import (
    SweepFileError,
    is_sweep_file,
    is_sweep_text,
    load_sweep,
    validate_sweep_file,
)

from ._synthetic import gains_file


def problems_of(path, **kwargs) -> dict[str, str]:
    with pytest.raises(SweepFileError) as exc:
        load_sweep(path, **kwargs)
    assert str(exc.value) == exc.value.render()
    assert all(line.startswith(f"{path}: ") for line in str(exc.value).splitlines())
    return {p.path: p.message for p in exc.value.problems}


def test_file_errors_and_base_errors_are_reported_together(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'base = "paper-sine"\nsamples = 0\nseed = -1\nset = ["sim.t_final=-5"]\n'
        '[random]\n"x.y" = { dist = "beta" }\n'
    )
    found = problems_of(bad)
    assert {"samples", "seed", "random.x.y"} <= set(found), found
    assert any(k.startswith("base paper-sine: sim.t_final") for k in found), found


def test_every_problem_of_the_plan_is_reported_together(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'base = "paper-sine"\nmetrics = ["rms_e1", "rms_e9"]\nfull_series = [99]\n'
        '[grid]\n"robots[4].params.d1" = [4.0, 6.0]\n'
        '[random]\n"robots[*].params.d1" = { dist = "relative", p = 0.2 }\n'
        '"robots[*].params.nothing" = { dist = "relative", p = 0.2 }\n'
        '[traces]\nvars = ["e1", "tau"]\nrate = 3.0\n'
    )
    found = problems_of(bad)
    assert "overlaps the grid axis robots[4].params.d1" in found["random.robots[*].params.d1"]
    assert "no numeric value" in found["random.robots[*].params.nothing"]
    assert "rms_e9" in found["metrics"] and "run 99" in found["full_series"]
    assert "does not divide" in found["traces.rate"]
    assert "tau" in found["traces.vars"] and "per follower" in found["traces.vars"]


def test_each_cells_first_run_is_checked_and_every_bad_cell_reported(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "paper-sine"\n[grid]\n"controller.k1" = [-1.0, 2.0, -3.0]\n')
    found = problems_of(bad)
    assert set(found) == {"run 0 (controller.k1=-1.0)", "run 2 (controller.k1=-3.0)"}
    assert all(m.startswith("controller.k1: ") for m in found.values())


def test_set_overrides_the_base_scenario_after_the_files_set(tmp_path):
    path = gains_file(tmp_path)  # its own set: sim.t_final=2.0
    plain = load_sweep(path)
    plan = load_sweep(path, set=["sim.t_final=3", "controller.k2=7"])
    assert plain.base_scenario.sim.t_final == 2.0
    assert plan.base_scenario.sim.t_final == 3.0 and plan.base_scenario.controller.k2 == 7
    assert plan.extra_set == ("sim.t_final=3", "controller.k2=7")
    assert plan.fingerprint() != plain.fingerprint()  # a resume must use the same --set
    assert plan.overrides(5) == plain.overrides(5)  # the runs' own overrides are unchanged
    found = problems_of(path, set=["nonsense", "controller.k1=-2"])
    assert "key=value" in found["--set"]
    found = problems_of(path, set=["controller.k1=-2"])
    assert any(k.startswith("base paper-sine: controller.k1") for k in found), found


def test_a_sweep_file_is_told_from_a_scenario_file(tmp_path):
    assert is_sweep_text(gains_file(tmp_path).read_text())
    assert is_sweep_text('grid = { "controller.k1" = [1.0] }\n')  # no base: still a sweep
    assert not is_sweep_text((bundled_dir() / "paper-sine.toml").read_text())
    assert not is_sweep_text("base = [unclosed")
    assert is_sweep_file(gains_file(tmp_path)) and not is_sweep_file("paper-sine")
    assert not is_sweep_file(tmp_path / "missing.toml")


def test_validate_checks_what_a_sweep_keeps_without_running(tmp_path):
    plan = validate_sweep_file(gains_file(tmp_path), set=["sim.t_final=3"])
    assert plan.n_runs == 24 and plan.base_scenario.sim.t_final == 3.0
    assert not (tmp_path / "store").exists()
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "paper-sine"\nsamples = 0\n[traces]\nvars = ["nope"]\n')
    with pytest.raises(SweepFileError) as exc:
        validate_sweep_file(bad)
    assert {p.path for p in exc.value.problems} == {"samples"}  # the file first, then the rest


@pytest.mark.parametrize(("samples", "chunk"), [(5, 2), (4, 4), (3, 8), (1, 1)])
def test_chunks_are_blocks_of_one_cells_samples(tmp_path, samples, chunk):
    text = (
        gains_file(tmp_path, samples).read_text().replace("chunk_size = 2", f"chunk_size = {chunk}")
    )
    (tmp_path / "c.toml").write_text(text)
    plan = load_sweep(tmp_path / "c.toml")
    seen = []
    for c in range(plan.n_chunks):
        runs = list(plan.chunk_runs(c))
        assert runs and len(runs) <= chunk
        assert len({plan.cell_of(r) for r in runs}) == 1  # never two cells
        assert all(plan.chunk_of(r) == c for r in runs)
        seen += runs
    assert seen == list(range(plan.n_runs))  # every run once, in order
