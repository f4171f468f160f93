"""The fleet: one OS process per robot on loopback, with authenticated messages.

Lockstep runs are the in-process sampled runs of the same scenario (every shared variable to
1e-12), with no attacker and with the paper's false data forged with a stolen key; the
attacks a MAC does not stop (replay, delay, denial of service) and those it does (forgery,
flooding) leave their marks in the message counters and the data's age; every process ends,
however the run ends. Each run starts five robot processes (about 15 s on two cores)."""

from __future__ import annotations

import numpy as np
import pytest

import phalanx as px
from phalanx.fleet._keys import links_of

pytestmark = pytest.mark.slow

T_FINAL = 3.0
SETTINGS = {"sim.t_final": T_FINAL, "sim.control_rate": 100.0}
LEVEL = {"accepted": 0}


@pytest.fixture(scope="module")
def scenario():
    return px.load_scenario("paper-sine", set=SETTINGS)


@pytest.fixture(scope="module")
def keys(tmp_path_factory, scenario):
    folder = tmp_path_factory.mktemp("fleet") / "keys"
    px.write_keys(folder, links_of(scenario), scenario_name=scenario.name)
    return str(folder)


@pytest.fixture(scope="module")
def clean_run(scenario, keys):
    """The fleet without an attacker (and the in-process run of the scenario without attacks)."""
    px.enable_compilation_cache()
    ds = px.run_fleet(scenario, keys=keys)
    return ds, px.simulate(scenario.model_copy(update={"attacks": []}))


def assert_same_run(ds, ref, atol: float, scaled: bool = False) -> None:
    """Every variable of both within `atol` (`scaled`: times the variable's largest value)."""
    shared = sorted(set(ds.data_vars) & set(ref.data_vars))
    assert len(shared) > 30, shared
    np.testing.assert_array_equal(ds.time, ref.time)
    for name in shared:
        want = ref[name].values
        scale = float(np.nanmax(np.abs(want), initial=1.0)) if scaled else 1.0
        np.testing.assert_allclose(ds[name].values, want, rtol=0.0, atol=atol * scale,
                                   err_msg=name)  # fmt: skip


def test_lockstep_equals_the_in_process_sampled_run(clean_run):
    ds, ref = clean_run
    assert ds.attrs["status"] == "ok" and ds.attrs["fleet_attacker"] == "none"
    assert_same_run(ds, ref, atol=1e-12)
    fol = ds.leader >= 0
    last = ds.isel(time=-1).where(fol, drop=True)
    due = T_FINAL * 100 + 1  # every sample has its leader's frame
    np.testing.assert_array_equal(last.messages_accepted, due)
    np.testing.assert_array_equal(last.packets_sent, due)
    np.testing.assert_array_equal(last.messages_rejected, 0)
    assert float(ds.packet_age.max()) == 0.0


def test_a_mujoco_body_in_its_own_process_is_the_in_process_one():
    """A host-stepped body (MuJoCo) moves in its robot's process by a world of its own. Each
    follower here is a plant group of its own in process too (a timestep or an integrator of
    its own), so both runs step the same one-robot worlds: equal to 1e-12 of each variable's
    scale. (Robots sharing a group share one MuJoCo model in process, whose solver stops at
    its tolerance, 1e-8, over the group: a one-robot world differs from it by that much per
    step, docs/fleet.md.)"""
    pytest.importorskip("mujoco", reason="the mujoco plant needs pip install -e '.[mujoco]'")
    per_robot = {
        "plant.kind": "mujoco",
        "robots[2].plant.timestep": 5e-4,
        "robots[3].plant.integrator": "rk4",
        "robots[4].plant.integrator": "euler",
    }
    scenario = px.load_scenario("paper-sine", set={**SETTINGS, "sim.t_final": 0.5, **per_robot})
    scenario = scenario.model_copy(update={"attacks": []})
    ds = px.run_fleet(scenario, insecure=True)
    assert ds.attrs["status"] == "ok" and "INSECURE" in ds.attrs["fleet_security"]
    assert_same_run(ds, px.simulate(scenario), atol=1e-12, scaled=True)


def test_a_stolen_key_forges_the_paper_attack(scenario, keys):
    """With the keys the forger's frames verify: the followers get eq. (5)'s false data, as
    in the in-process run of the attacked scenario (the secure controller is the last line).
    The attacker evaluates the attack signal in a program of its own, which rounds its last
    bit otherwise than the fused in-process program: the loop carries that to 1e-12 of each
    variable's scale (a torque of 200 N m differs by 2e-12 N m at one sample in 3010)."""
    ds = px.run_fleet(scenario, keys=keys, attacker="forge", stolen_key=True)
    ref = px.simulate(scenario)
    assert ds.attrs["fleet_attacker"] == "forge with the stolen keys"
    assert_same_run(ds, ref, atol=1e-12, scaled=True)
    assert float(np.abs(ds.attack_v).max()) > 0.5


def test_flooding_changes_nothing_but_the_counters(scenario, keys, clean_run):
    """10^4 garbage frames per second on every link: all dropped as malformed, and the run is
    the clean run, sample for sample (the robots kept their rate: lockstep waits for none)."""
    ds = px.run_fleet(scenario, keys=keys, attacker="flood")
    clean, _ = clean_run
    for name in ("x", "y", "theta", "e1", "e2", "tau"):
        np.testing.assert_array_equal(ds[name].values, clean[name].values, err_msg=name)
    last = ds.isel(time=-1).where(ds.leader >= 0, drop=True)
    per_event = round(1e4 / 100)
    np.testing.assert_array_equal(last.messages_rejected.sel(reason="malformed"),
                                  per_event * (T_FINAL * 100 + 1))  # fmt: skip
    np.testing.assert_array_equal(last.messages_accepted, T_FINAL * 100 + 1)


def _mixed(scenario):
    """Denial of service on 0 -> 1, replay on 0 -> 2 in [1, 2) s, false data forged on 1 -> 3
    (without the key), 2 -> 4 untouched."""
    entries = [
        {"kind": "dos", "transmitter": 0, "receiver": 1, "start": 1.0, "end": 2.0},
        {"kind": "replay", "transmitter": 0, "receiver": 2, "start": 1.0, "end": 2.0,
         "lag": 0.3},
        {"transmitter": 1, "field": "v", "signal": {"kind": "sine", "amplitude": 1.0,
                                                    "frequency": 0.1}},
    ]  # fmt: skip
    return px.load_scenario("paper-sine", set={**SETTINGS, "attacks": entries})


def test_the_attacks_a_mac_does_and_does_not_stop(scenario, keys):
    ds = px.run_fleet(_mixed(scenario), keys=keys, attacker="scenario")
    t = ds.time.values
    age, rej = ds.packet_age, ds.messages_rejected.isel(time=-1)
    # 0 -> 1: nothing arrives in [1, 2): the data ages by one period per period, then is fresh
    a1 = age.sel(robot=1).values
    inside = (t >= 1.0) & (t < 2.0)
    np.testing.assert_allclose(a1[inside], t[inside] - 0.99, atol=1e-9)
    assert a1[t >= 2.0].max() == 0.0 and a1[t < 1.0].max() == 0.0
    assert int(ds.messages_missing.isel(time=-1).sel(robot=1)) == 100
    # 0 -> 2: in [1, 1.3) the 0.3 s old frames were seen: dropped as replayed (data held);
    # from 1.3 s on they are frames the attacker kept back, never seen, younger than
    # max_age: the window cannot tell them from late ones, and they are used 0.3 s old
    assert int(rej.sel(robot=2, reason="replayed")) == 30
    a2 = age.sel(robot=2).values
    early, late = inside & (t < 1.3 - 1e-9), inside & (t > 1.3 - 1e-9)
    np.testing.assert_allclose(a2[early], t[early] - 0.99, atol=1e-9)
    np.testing.assert_allclose(a2[late], 0.3, atol=1e-9)
    assert ds.replay.sel(robot=2).values[inside].min() == 1.0
    assert ds.dos.sel(robot=1).values[inside].min() == 1.0
    # 1 -> 3: every frame forged without the key: dropped; the follower holds t = 0's data
    assert int(rej.sel(robot=3, reason="forged")) == T_FINAL * 100 + 1
    assert int(ds.messages_accepted.isel(time=-1).sel(robot=3)) == 0
    np.testing.assert_allclose(age.sel(robot=3).values, t, atol=1e-12)
    # 2 -> 4: untouched
    assert int(rej.sel(robot=4).sum()) == 0 and float(age.sel(robot=4).max()) == 0.0


def test_a_delayed_frame_is_stale_beyond_the_maximum_age(scenario, keys):
    slow = scenario.replace({"fleet.max_age": 0.2})
    ds = px.run_fleet(slow, keys=keys, attacker="delay", delay=0.3)
    last = ds.isel(time=-1).where(ds.leader >= 0, drop=True)
    np.testing.assert_array_equal(last.messages_accepted, 0)
    assert (last.messages_rejected.sel(reason="stale") > 200).all()
    assert float(ds.stale_alarm.isel(time=-1).sel(robot=1)) == 1.0


def test_realtime_keeps_the_wall_clock_and_records_its_timing(scenario, clean_run):
    """Realtime at 100 Hz: every period recorded, each frame's one-way latency measured, and
    the formation as the in-process run holds it (the data is at most a period old)."""
    ds = px.run_fleet(scenario, insecure=True, mode="realtime")
    _, ref = clean_run
    assert ds.attrs["fleet_security"].startswith("INSECURE")
    assert ds.sizes["time"] == T_FINAL * 100 + 1
    fol = ds.where(ds.leader >= 0, drop=True)
    latency = fol.latency.values[1:]  # the first period may have none yet
    # a shared machine's scheduler may hold a frame past its period (the benchmark measures
    # the figures on a quiet one): some periods have none, none is older than max_age
    assert np.isfinite(latency).mean() > 0.5 and np.nanmin(latency) > 0.0
    assert np.nanmax(latency) < ds.attrs["fleet_max_age"]
    assert set(np.unique(ds.deadline_missed.values)) <= {0.0, 1.0}
    assert float(ds.compute_time.min()) > 0.0
    assert ds.attrs["fleet_latency_p99_us"] >= ds.attrs["fleet_latency_p50_us"] > 0.0
    rms = float(np.sqrt((fol.e1**2).mean()))
    rms_ref = float(np.sqrt((ref.e1**2).mean()))
    assert abs(rms - rms_ref) < 0.05 * rms_ref


def test_a_robot_started_by_hand_and_lost_midway(scenario, keys, tmp_path):
    """[fleet] external: robot 1 is started by hand (`phalanx fleet-robot`), then killed while
    the run steps. With on_robot_loss = "continue" the run goes on: the loss is recorded with
    its time, robot 1's body stays where it was, its follower 3 holds its last data, which
    grows stale (the alarm rises after max_age), and the other links carry on."""
    import os
    import signal
    import socket
    import subprocess
    import sys
    import threading
    import time
    from pathlib import Path

    with socket.socket() as s:  # a free port for the orchestrator, known in advance
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    lossy = scenario.replace({
        "sim.t_final": 20.0, "fleet.external": [1], "fleet.control_port": port,
        "fleet.on_robot_loss": "continue",
    })  # fmt: skip
    phalanx = str(Path(sys.executable).with_name("phalanx"))
    hand = subprocess.Popen([phalanx, "fleet-robot", "1", "--connect", f"tcp://127.0.0.1:{port}",
                             "--keys", keys], stderr=subprocess.PIPE, text=True)  # fmt: skip
    lines: list[str] = []

    def kill_when_stepping():
        assert hand.stderr is not None
        for line in hand.stderr:
            lines.append(line)
            if "built and compiled" in line:
                time.sleep(2.0)
                os.kill(hand.pid, signal.SIGKILL)
                return

    killer = threading.Thread(target=kill_when_stepping, daemon=True)
    killer.start()
    try:
        ds = px.run_fleet(lossy, keys=keys)
    finally:
        if hand.poll() is None:
            hand.kill()
        hand.wait(10)
    assert ds.attrs["status"] == "ok", ds.attrs["failure"]
    assert ds.attrs["fleet_lost"].startswith("robot 1 at t = ")
    lost_at = float(ds.attrs["fleet_lost"].split("= ")[1].split(" s")[0])
    assert 0.0 < lost_at < 20.0
    t = ds.time.values
    after = t >= lost_at
    np.testing.assert_array_equal(ds.robot_lost.sel(robot=1).values, after.astype(float))
    x1 = ds.x.sel(robot=1).values[after]
    assert np.all(x1 == x1[0])  # at rest where it was
    age3 = ds.packet_age.sel(robot=3).values
    assert age3[-1] > 20.0 - lost_at - 0.02
    stale = ds.stale_alarm.sel(robot=3).values
    assert stale[-1] == 1.0 and stale[~after].max() == 0.0
    assert float(ds.packet_age.sel(robot=2).max()) == 0.0  # 0 -> 2 carries on
    assert np.isfinite(ds.e1.sel(robot=3).values).all()
