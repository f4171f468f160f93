"""What a sampled run records of its network and sensors (issue 26): the age of the packet each
controller used, the packets sent and lost, the denial-of-service and replay windows, the false
data that reached the follower beside the false data on the wire, and what the sensors measured
beside the truth."""

from __future__ import annotations

import numpy as np
import pytest

import phalanx as px

RATE = 100.0
BASE = {"sim.t_final": 4.0, "sim.control_rate": RATE, "sim.sample_rate": RATE}
DOS = {"kind": "dos", "transmitter": 0, "receiver": 2, "start": 1.0, "end": 2.0}
REPLAY = {"kind": "replay", "transmitter": 1, "receiver": 3, "start": 2.5, "end": 3.5, "lag": 1.0}


@pytest.fixture(scope="module")
def attacked() -> px.Result:
    """paper-sine's false data on every link, a DoS on 0 -> 2 over [1, 2) and a replay of
    packets 1 s old on 1 -> 3 over [2.5, 3.5), a 30 ms delay."""
    sc = px.load_scenario("paper-sine", set={**BASE, "network.delay": 0.03})
    raw = sc.model_dump(mode="json", exclude_none=True)
    raw["attacks"] = [*raw.get("attacks", []), DOS, REPLAY]
    return px.simulate(px.load_scenario(raw))


def _at(ds, name, robot, t0, t1):
    return ds[name].sel(robot=robot, time=slice(t0, t1)).values


def test_during_a_denial_of_service_the_attack_shown_is_what_the_follower_holds(attacked):
    ds = attacked
    t = ds.time.values
    inside = (t >= 1.05) & (t < 2.0)
    held = ds.attack_v.sel(robot=2).values[inside]
    sent = ds.attack_sent_v.sel(robot=2).values[inside]
    # the receiver holds the last packet from before the window: its false data, frozen
    assert np.ptp(held) == 0.0
    assert np.ptp(sent) > 1e-3  # while the attacker's signal on the wire goes on changing
    np.testing.assert_array_equal(ds.dos.sel(robot=2).values, ((t >= 1.0) & (t < 2.0)) * 1.0)
    assert np.all(ds.dos.sel(robot=3).values == 0.0)
    # every packet of the window is lost: 100 of them
    lost = ds.packets_lost.sel(robot=2)
    assert float(lost.sel(time=2.2) - lost.sel(time=0.9)) == 100.0
    # and the data grows old through it, by one period per period
    age = _at(ds, "packet_age", 2, 1.5, 1.9)
    np.testing.assert_allclose(np.diff(age), 1.0 / RATE, atol=1e-12)
    assert age[-1] > 0.8


def test_the_received_data_is_the_clean_data_plus_the_false_data_it_carries(attacked):
    ds = attacked
    t = ds.time.values
    for robot in (1, 2, 3, 4):
        age = ds.packet_age.sel(robot=robot).values
        ok = (t > 0.1) & (ds.replay.sel(robot=robot).values == 0.0) & (t < 0.9)
        # outside the windows each packet is 30 ms old: the delay
        np.testing.assert_allclose(age[ok], 0.03, atol=1e-9)
        lead = int(ds.leader.sel(robot=robot))
        v_then = ds.v.sel(robot=lead).values[np.searchsorted(t, t[ok] - 0.03 - 1e-12)]
        got = ds.received_v.sel(robot=robot).values[ok]
        np.testing.assert_allclose(got, v_then + ds.attack_v.sel(robot=robot).values[ok],
                                   atol=1e-9)  # fmt: skip


def test_a_replayed_packet_is_as_old_as_its_data_and_carries_no_false_data(attacked):
    ds = attacked
    t = ds.time.values
    on = ds.replay.sel(robot=3).values
    np.testing.assert_array_equal(on, ((t >= 2.5) & (t < 3.5)) * 1.0)
    window = (t >= 2.6) & (t < 3.5)
    np.testing.assert_allclose(ds.packet_age.sel(robot=3).values[window], 1.03, atol=1e-9)
    assert np.all(ds.attack_v.sel(robot=3).values[window] == 0.0)
    assert np.all(ds.attack_sent_v.sel(robot=3).values[window] != 0.0)


def test_the_measured_values_are_recorded_beside_the_true_ones():
    sc = px.load_scenario("paper-sine", set={**BASE, "sensors.preset": "small-robot"})
    ds = px.simulate(sc)
    for name, noise in (("l", 0.01), ("phi", 0.002), ("theta", 0.005)):
        err = (ds[f"measured_{name}"] - ds[name]).sel(robot=[1, 2, 3, 4], time=slice(0.0, None))
        # the sample's own measurement at the control instants (output = control rate here)
        assert 0.3 * noise < float(err.std()) < 3.0 * noise, name
    assert ds.measured_l.attrs["units"] == "m"
    assert "packet_age" not in ds  # no network: nothing of one is written
    assert np.all(np.isnan(ds.measured_l.sel(robot=0)))  # the root measures nothing


def test_an_ideal_sampled_run_writes_none_of_the_hardware_variables():
    ds = px.simulate(px.load_scenario("paper-sine", set=BASE))
    for name in ("measured_l", "packet_age", "packets_lost", "dos", "attack_sent_v"):
        assert name not in ds
