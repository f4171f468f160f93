"""Realtime mode: every robot keeps the wall clock itself, at the control rate.

Each robot's period p starts at t0 + p / control_rate on CLOCK_MONOTONIC: one clock for every
process of one machine, and only of that machine (its origin is the machine's boot), so
realtime mode runs on one machine; across machines it would need a shared clock (PTP) and t0
on it, which it does not have yet. The time axis is nominal (p / control_rate): a frame's age
is that less its wall-clock stamp, a fraction of a millisecond below zero when it is fresh.

At its start a robot sends its (theta, v, omega) to its followers (a frame stamped with the
wall time since t0) and shows its true pose to their sensors (the world's frames: physics, not
a link under attack). A follower samples a quarter period later (the frames of this period have
had time to arrive), takes the last valid frame to arrive (none: it holds), runs its step, and
its body moves one period of simulated time. Each tick's row goes to the orchestrator as it is
made; it records, per robot and period, the lateness of the period's start, the one-way
latency of the frame used (receive time less its stamp), the compute time and whether the
period's deadline was missed (the step ended after the next period's start).
"""

from __future__ import annotations

import resource
import struct
import time
from typing import Any

import numpy as np

WORLD = b"PXWD"  # WORLD | period u64 | pose (3) and velocity (2) f64
_WORLD = struct.Struct("!4sQ5d")
SAMPLE_AT = 0.25  # a follower samples this fraction of a period after the period's start


def _sleep_until(target_ns: int) -> None:
    remaining = target_ns - time.monotonic_ns()
    if remaining > 0:
        time.sleep(remaining / 1e9)


def periods(t_final: float, rate: float) -> int:
    return int(np.floor(t_final * rate + 1e-9)) + 1


def serve_realtime(robot, start: dict[str, Any]) -> None:
    """A robot's realtime run, from the orchestrator's start to its last period."""
    rate = robot.rate
    period_ns = round(1e9 / rate)
    t0 = int(start["t0"])
    n = periods(robot.t_final, rate)
    R, W = robot.R, robot.W
    lead = None if robot.is_root else np.frombuffer(start["lead"], np.float64).copy()
    truth = robot.truth_at(0)
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    for p in range(n):
        target = t0 + p * period_ns
        _sleep_until(target)
        began = time.monotonic_ns()
        t = p / rate
        _send(robot, p, truth, (began - t0) / 1e9)
        reply: dict[str, Any] = {"type": "tick", "p": p, "truth": truth.tobytes(),
                                 "lateness": (began - target) / 1e9}  # fmt: skip
        if robot.is_root:
            truth = robot.program.event(t, 1.0 / rate, (p + 1) / rate)
        else:
            fresh, data, sent, latency = False, np.zeros(3), 0.0, float("nan")
            # frames are checked as they arrive, until the sampling instant: the arrival time
            # is the one the latency is measured at
            sample = target + round(SAMPLE_AT * period_ns)
            while True:
                frames = robot.inbox.drain()
                arrived = (time.monotonic_ns() - t0) / 1e9
                for frame in frames:
                    checked = robot.verifier.check(frame, arrived)
                    if isinstance(checked, W.Message):
                        fresh, data, sent = True, np.array(checked.values()), checked.sent
                        latency = arrived - sent
                left = sample - time.monotonic_ns()
                if left <= 0:
                    break
                robot.inbox.wait(max(1e-3, left / 1e9))
            for frame in robot.world.drain():
                if len(frame) == _WORLD.size and frame.startswith(WORLD):
                    lead = np.array(_WORLD.unpack(frame)[2:])
            if not fresh:
                robot.missing += 1
            assert lead is not None
            lead_truth = R.Truth(lead[:3], lead[3:])
            if p == 0:
                robot.program.start(lead_truth, data if fresh else R.transmitted(lead_truth),
                                    robot.initial_velocity)  # fmt: skip
            row, truth = robot.program.event(t, 1.0 / rate, True, p, lead_truth, fresh, data,
                                             sent)  # fmt: skip
            reply["row"] = R.row_fields(robot.program.row_layout.unpack(row))
            reply["counts"] = {**robot.verifier.counts, "missing": robot.missing}
            reply["latency"] = latency
        done = time.monotonic_ns()
        reply["busy"] = (done - began) / 1e9
        reply["missed"] = done > target + period_ns
        reply["sent"] = {str(f): c for f, c in robot.sent.items()}
        robot.station.send(reply)
    cpu = resource.getrusage(resource.RUSAGE_SELF)
    robot.station.send({
        "type": "finished",
        "cpu": (cpu.ru_utime - cpu0.ru_utime) + (cpu.ru_stime - cpu0.ru_stime),
        "wall": (time.monotonic_ns() - t0) / 1e9,
    })  # fmt: skip


def _send(robot, p: int, truth: np.ndarray, stamp: float) -> None:
    """The robot's frames of period p: its data to each follower, its pose to their sensors."""
    R, W = robot.R, robot.W
    payload = W.leader_state(R.transmitted(R.Truth(truth[:3], truth[3:])))
    world = _WORLD.pack(WORLD, p, *truth)
    for _, fid in robot.followers:
        robot.sequence[fid] += 1
        message = W.Message(W.Kind.LEADER_STATE, robot.rid, fid, robot.epoch,
                            robot.sequence[fid], stamp, payload)  # fmt: skip
        key = None if robot.keys is None else robot.keys[(robot.rid, fid)]
        robot.out[fid].send(W.encode(message, key))
        robot.world_out[fid].send(world)
        robot.sent[fid] += 1


# ------------------------------------------------------------------------- the orchestrator
def run_realtime(o, on_progress=None):
    """The orchestrator's side of a realtime run: start every robot at one instant, gather
    their ticks; (Trajectory, Gatherer)."""
    from ..sim._sampled import Events
    from ._gather import Gatherer
    from ._orchestrator import ATTACKER, RobotLost

    truths0 = o.configure()
    built, loop = o.built, o.loop
    rate = float(o.scenario.sim.control_rate)
    n = periods(built.t_final, rate)
    n_f = len(loop.followers)
    time_axis = np.arange(n) / rate
    events = Events(time_axis, np.full(n, 1.0 / rate), np.ones((n, n_f), bool), np.ones(n, bool),
                    np.ones(n, bool), np.arange(n), np.arange(n))  # fmt: skip
    gather = Gatherer(o, events, realtime=True)
    names = {f"robot-{rid}" for rid in o.ids}
    t0 = time.monotonic_ns() + 1_000_000_000  # a second for the start to reach everyone
    for s, lead in enumerate(loop.leaders):
        rid = o.ids[loop.followers[s]]
        lead_truth = truths0[f"robot-{o.ids[lead]}"].tobytes()
        o.control.send(f"robot-{rid}", {"type": "start", "t0": t0, "lead": lead_truth})
    o.control.send(f"robot-{o.ids[loop.root]}", {"type": "start", "t0": t0})
    if o.options.attacker:
        o.control.send(ATTACKER, {"type": "start", "t0": t0})
    gather.started = t0 / 1e9
    ticks: dict[int, dict[str, dict]] = {}
    finished: dict[str, dict] = {}
    end = t0 / 1e9 + built.t_final + o.fleet.timeout
    reached = -1
    try:
        while len(finished) < len(names):
            msg = o.control.receive(0.25)
            if msg is not None:
                name, body = msg
                if body.get("type") == "tick":
                    ticks.setdefault(int(body["p"]), {})[name] = body
                    reached = max(reached, int(body["p"]))
                elif body.get("type") == "finished":
                    finished[name] = body
                if on_progress is not None and reached % 20 == 0:
                    on_progress(min(1.0, reached / max(1, n - 1)))
                continue
            dead = [d for d in o._dead() if d in names and d not in finished]
            if dead:
                raise RobotLost(f"{', '.join(dead)} ended")
            if time.monotonic() > end:
                raise RobotLost(f"{', '.join(sorted(names - set(finished)))} did not finish")
    except KeyboardInterrupt:
        gather.interrupted = True
    except RobotLost as exc:
        gather.lost = str(exc)
    for p in range(n):
        got = ticks.get(p, {})
        if len(got) < len(names):
            break
        truth = np.stack([np.frombuffer(got[f"robot-{rid}"]["truth"], np.float64)
                          for rid in o.ids])  # fmt: skip
        gather.note_truth(p, truth)
        if gather.add(p, truth, got):
            break
    gather.finished = finished
    gather.stepped = time.monotonic() - gather.started
    if on_progress is not None:
        on_progress(min(1.0, gather.reached / built.t_final))
    return gather.trajectory(), gather
