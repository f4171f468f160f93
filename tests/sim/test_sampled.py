"""The sampled-data engine (sim/_sampled.py): it converges to the continuous controller as the
rate grows (first order: a zero-order hold and forward Euler), its plant integration has the
order of the chosen solver, options set to "no effect" give the bits of the options left out,
and the same seed gives the same bits."""

from __future__ import annotations

import numpy as np
import pytest

import phalanx as px
from phalanx.sim._sampled import event_table, substeps

VARS = ("x", "y", "theta", "v", "omega", "e1", "e2", "tau", "received_v", "received_w")


def _paper(*changes: str, t_final: float = 4.0):
    return px.load_scenario("paper-sine", [f"sim.t_final={t_final}", *changes])


def _max_error(a, b, var: str = "e1") -> float:
    return float(np.nanmax(np.abs(a[var].values - b[var].values)))


def _same_bits(a, b) -> bool:
    return all(np.array_equal(a[v].values, b[v].values, equal_nan=True) for v in VARS)


@pytest.mark.slow
def test_converges_to_the_continuous_controller_at_first_order():
    continuous = px.simulate(_paper())
    rates = (125.0, 250.0, 500.0, 1000.0)
    errors = [_max_error(px.simulate(_paper(f"sim.control_rate={r}")), continuous) for r in rates]
    slopes = -np.diff(np.log(errors)) / np.diff(np.log(rates))
    assert np.all((slopes > 0.85) & (slopes < 1.15)), (errors, slopes)
    assert errors[-1] < 0.01  # [m] at 1 kHz, against an initial distance error of ~1 m


@pytest.mark.slow
@pytest.mark.parametrize(("solver", "order"), [("rk4", 4), ("heun", 2)])
def test_the_plant_integration_has_its_solvers_order(solver: str, order: int):
    """At 10 Hz (and outputs at 10 Hz) the controller samples at the same instants whatever the
    plant step, so the difference between plant steps is the plant solver's error alone."""
    common = ("sim.control_rate=10", "sim.sample_rate=10", f"sim.plant_solver={solver}")
    reference = px.simulate(_paper(*common, "sim.plant_step=0.0005", t_final=2.0))
    errors = [
        _max_error(px.simulate(_paper(*common, f"sim.plant_step={h}", t_final=2.0)), reference, "x")
        for h in (0.01, 0.005)
    ]
    observed = np.log2(errors[0] / errors[1])
    assert abs(observed - order) < 0.5, (errors, observed)


NO_EFFECT = (
    "sensors.noise={l=0.0, phi=0.0, theta=0.0, v=0.0, omega=0.0}",
    "sensors.quantum={l=0.0, phi=0.0, theta=0.0, v=0.0, omega=0.0}",
    "actuators.torque_limit=1e9",
    "network.delay=0.0",
    "network.jitter=0.0",
    "network.loss=0.0",
)


def test_options_without_effect_give_the_bits_of_the_options_left_out():
    """Exact sensors, an unlimited motor and a perfect network are not built (the program is
    the one of the options left out); that the models are exact at these values is checked
    on the models themselves (tests/hardware)."""
    plain = px.simulate(_paper("sim.control_rate=100", t_final=1.0))
    neutral = px.simulate(_paper("sim.control_rate=100", *NO_EFFECT, t_final=1.0))
    assert _same_bits(plain, neutral)


NOISY = (
    "sim.control_rate=100",
    'sensors.preset="small-robot"',
    "network.jitter=0.02",
    'network.loss={model="gilbert-elliott", rate=0.2, burst=4}',
)


def test_same_seed_same_bits_another_seed_other_noise():
    first = px.simulate(_paper(*NOISY, "sim.seed=3", t_final=1.0))
    again = px.simulate(_paper(*NOISY, "sim.seed=3", t_final=1.0))
    other = px.simulate(_paper(*NOISY, "sim.seed=4", t_final=1.0))
    assert _same_bits(first, again)
    assert not np.array_equal(first.e1.values, other.e1.values)


def test_the_continuous_scenario_is_not_touched_by_the_new_keys():
    """The paper's run goes through the continuous engine (no hardware is built)."""
    built = px.build(_paper())
    assert built.hardware is None and built.sampled is None and built.loop.actuators is None


def test_a_delay_shifts_what_the_receiver_gets_by_exactly_the_delay():
    """paper-sine's leader speeds up along a ramp and its links are attacked: with a 50 ms
    delay (5 periods) each follower holds at t what its leader sent at t - 50 ms, the leader's
    velocity plus the false data of that instant."""
    scn = _paper("sim.control_rate=100", "network.delay=0.05", t_final=2.0)
    ds = px.simulate(scn)
    built = px.build(scn)
    followers = list(built.follower_ids)
    leaders = [built.robot_ids[k] for k in built.loop.leaders]
    leader_v = np.stack([ds.v.sel(robot=lead).values for lead in leaders], -1)
    sent_v = leader_v + ds.attack_sent_v.sel(robot=followers).values
    got_v = ds.received_v.sel(robot=followers).values
    np.testing.assert_allclose(got_v[5:], sent_v[:-5], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got_v[:5], np.broadcast_to(sent_v[0], got_v[:5].shape), atol=1e-12)
    # attack_v is the false data that arrived: the wire's of 50 ms before
    got_false = ds.attack_v.sel(robot=followers).values
    wire = ds.attack_sent_v.sel(robot=followers).values
    np.testing.assert_allclose(got_false[5:], wire[:-5], rtol=0, atol=1e-12)


def test_staggered_followers_sample_at_their_own_instants():
    events = event_table(0.1, 100.0, (0.0, 0.0025, 0.005, 0.0075), 100.0)
    for j, offset in enumerate((0.0, 0.0025, 0.005, 0.0075)):
        times = events.time[events.control[:, j]]
        np.testing.assert_allclose(times, np.arange(len(times)) / 100.0 + offset, atol=1e-12)
    assert events.record.sum() == 11 and events.broadcast.sum() == 11
    ds = px.simulate(_paper("sim.control_rate=100", 'sim.control_offsets="staggered"', t_final=1.0))
    assert np.all(np.isfinite(ds.e1.values[:, 1:]))


def test_no_plant_step_crosses_a_discontinuity():
    """A jump at 0.0123 s becomes an event; the step into it ends one float before it."""
    events = event_table(0.05, 100.0, (0.0,), 100.0, jumps=np.array([0.0123, 0.03]))
    k = int(np.nonzero(events.time == 0.0123)[0][0])
    assert events.time[k - 1] + events.step[k - 1] == np.nextafter(0.0123, -np.inf)
    assert not events.control[k].any() and not events.record[k]
    j = int(np.nonzero(np.isclose(events.time, 0.03))[0][0])  # on the grid: one event
    assert events.control[j].all() and events.record[j]
    assert events.time[j - 1] + events.step[j - 1] < events.time[j]
    assert len(events.time) == 7


def test_a_guard_failure_keeps_the_samples_up_to_it():
    scn = _paper("sim.control_rate=100", "sim.max_speed=2.0", t_final=2.0)
    with pytest.raises(px.SimulationError) as info:
        px.simulate(scn)
    exc = info.value
    assert exc.quantity == "velocity (v, omega)" and exc.robot is not None
    assert 0.0 < exc.time < 2.0
    ds = exc.dataset
    assert float(ds.time[-1]) == pytest.approx(exc.time)  # the samples up to the failure
    speeds = np.maximum(np.abs(ds.v.values), np.abs(ds.omega.values))
    assert np.all(speeds[:-1] <= 2.0) and np.any(speeds[-1] > 2.0)


@pytest.mark.slow
@pytest.mark.parametrize(
    "changes",
    [
        ('controller={kind="sliding-mode"}',),
        ('controller={kind="kinematic"}',),
        ('plant="kinematic"', "robots[1].velocity=[0.0, 0.0]", "robots[2].velocity=[0.0, 0.0]",
         "robots[3].velocity=[0.0, 0.0]", "robots[4].velocity=[0.0, 0.0]"),
    ],
    ids=["sliding-mode", "kinematic", "velocity-plant"],
)  # fmt: skip
def test_every_controller_and_plant_runs_sampled_close_to_continuous(changes):
    """At 1 kHz each kind's sampled run stays within 2 cm of its continuous run over 0.5 s: the
    baselines' filtered velocity (`filtered_velocity_update`, shared by exact-model), and the
    velocity plant, whose command is held with the controller's state (the secure controller's
    own update is tested above; dsc-rbfn and secure-hardened are the same class)."""
    continuous = px.simulate(_paper(*changes, t_final=0.5))
    sampled = px.simulate(_paper(*changes, "sim.control_rate=1000", t_final=0.5))
    assert _max_error(sampled, continuous) < 0.02


def test_a_stiff_motor_lag_gets_plant_steps_of_its_own():
    """A 2 ms lag in one 10 ms RK4 step (h/T = 5) diverges at once; the plant steps are cut
    to half the lag, and the run follows the lag-free one closely."""
    lagged = _paper("sim.control_rate=100", "actuators.motor_lag=0.002", t_final=1.0)
    built = px.build(lagged)
    events = event_table(1.0, 100.0, built.hardware.offsets, 100.0)
    assert substeps(events, built.sampled, built.loop) == 16  # 10 ms / 1 ms, up to 2^4
    free = px.simulate(_paper("sim.control_rate=100", t_final=1.0))
    assert _max_error(px.simulate(lagged), free) < 0.01
