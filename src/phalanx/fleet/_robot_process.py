"""One robot as an OS process: its computer and its body (fleet/_robot.py), its keys, its
inbox, and the links to its followers.

    phalanx fleet-robot ID --connect tcp://HOST:PORT [--keys DIR | --insecure]

It says hello to the orchestrator (its id, its inbox, its pid), takes the run's configuration
(the scenario, the epoch, where each of its followers' frames go), loads the keys of its own
links (none: it refuses to start, exit 2), compiles its step, and then, in lockstep mode, runs
one event of the run's table per command of the orchestrator, which is the clock and the world
(it shows each follower its leader's true pose, as the sensor would see it). In realtime mode
it keeps the clock itself (fleet/_realtime.py).

Lockstep, per event k (the orchestrator's STEP k):
  a follower due at k takes the frames of its link until the sender's mark of event k (the
  lockstep clock's end of an event on that link: a real network has no such thing, and
  realtime mode sends none), checks each (fleet/_wire.Verifier), keeps the last valid one
  (none valid: it holds what it had), then senses, controls, records and moves its body;
  every robot then sends its own (theta, v, omega) at event k + 1 to its followers due then,
  and answers DONE with its truth at k + 1 and, at an output time, its row of the record.
"""

from __future__ import annotations

import os
import signal
import struct
import sys
import time
from typing import Any

import numpy as np

from ._lifeline import die_with_parent, pid_space
from ._transport import Inbox, Outbox, Station

MARK = b"PXMK"  # the lockstep mark: MARK | sender u16 | receiver u16 | event u64
_MARK = struct.Struct("!4sHHQ")
EXIT_REFUSED = 2


def mark(sender: int, receiver: int, k: int) -> bytes:
    return _MARK.pack(MARK, sender, receiver, k)


def read_mark(frame: bytes) -> tuple[int, int, int] | None:
    """(sender, receiver, event) of a mark; None for any other frame."""
    if len(frame) != _MARK.size or not frame.startswith(MARK):
        return None
    _, sender, receiver, k = _MARK.unpack(frame)
    return sender, receiver, k


def _floats(values) -> bytes:
    return np.ascontiguousarray(values, np.float64).tobytes()


def _array(data: bytes) -> np.ndarray:
    return np.frombuffer(data, np.float64)


class RobotProcess:
    """A robot's side of a lockstep run, from its configuration on."""

    def __init__(self, rid: int, station: Station, inbox: Inbox, world: Inbox, ctx,
                 config: dict[str, Any], keys_dir: str | None) -> None:  # fmt: skip
        import jax

        jax.config.update("jax_enable_x64", True)
        from .. import _simulation
        from .._config import enable_compilation_cache
        from ..scenario._load import parse_toml, validate_scenario
        from ..sim._sampled import run_event_table
        from . import _robot as R
        from . import _wire as W

        self.rid, self.station, self.inbox, self.world = rid, station, inbox, world
        self.mode = str(config["mode"])
        started = time.monotonic()
        enable_compilation_cache()  # a robot's programs, compiled once for every later run
        scenario = validate_scenario(parse_toml(config["scenario"]), "<fleet>", warn=False)
        self.insecure = bool(config["insecure"])
        self.epoch = int(config["epoch"])
        edges = [(e.leader, e.follower) for e in scenario.formation.edges]
        my_links = [e for e in edges if rid in e]
        self.keys = None if self.insecure else _load_keys(keys_dir, my_links)  # before all else
        built = _simulation.build(scenario)
        loop = built.loop
        self.ids = list(built.robot_ids)
        self.index = self.ids.index(rid)
        self.is_root = self.index == loop.root
        self.slot = None if self.is_root else list(loop.followers).index(self.index)
        followers = [s for s, lead in enumerate(loop.leaders) if lead == self.index]
        self.followers = [(s, self.ids[loop.followers[s]]) for s in followers]  # (slot, id)
        if self.slot is not None:
            self.leader_id = self.ids[loop.leaders[self.slot]]
        assert built.hardware is not None  # check_runnable: sim.control_rate
        self.events = run_event_table(loop, built.hardware, built.t_final, built.sample_rate)
        if self.is_root or self.slot is None:
            self.program: Any = R.LeaderProgram(*R.leader_part(built))
        else:
            part, state = R.follower_part(built, self.slot)
            self.program = R.FollowerProgram(part, state, built.guards)
            self.initial_velocity = np.asarray(built.initial_velocities)[self.slot]
            self.verifier = W.Verifier(self.keys, rid, self.epoch, float(config["max_age"]),
                                       int(config["window"]), senders=[self.leader_id])  # fmt: skip
        self.R, self.W = R, W
        self.out = {fid: Outbox(ctx, config["routes"][str(fid)]) for _, fid in self.followers}
        # realtime: what each follower's sensor sees of this robot (the world's, not a link)
        self.world_out = {fid: Outbox(ctx, config["world"][str(fid)]) for _, fid in self.followers}
        self.rate = float(scenario.sim.control_rate or 0.0)
        self.t_final = float(built.t_final)
        self.sequence = dict.fromkeys(self.out, 0)
        self.sent = dict.fromkeys(self.out, 0)
        self.missing = 0  # due samples without a valid frame
        self.timeouts = 0  # due samples whose mark never came
        self.wait = float(config["timeout"])
        self.busy, self.n_events = 0.0, 0  # time spent on events (receiving included)
        print(f"robot {rid}: built and compiled in {time.monotonic() - started:.2f} s",
              file=sys.stderr)  # fmt: skip

    # --------------------------------------------------------------------------- the run
    def truth_at(self, k: int) -> np.ndarray:
        if self.is_root:
            return self.program.truth(float(self.events.time[k]))
        return self.program.truth()

    def send_for(self, k: int, truth: np.ndarray) -> None:
        """This robot's (theta, v, omega) at event k to each of its followers due then."""
        if k >= len(self.events.time):
            return
        t = float(self.events.time[k])
        payload = self.W.leader_state(self.R.transmitted(self.R.Truth(truth[:3], truth[3:])))
        for slot, fid in self.followers:
            if not self.events.control[k, slot]:
                continue
            self.sequence[fid] += 1
            message = self.W.Message(self.W.Kind.LEADER_STATE, self.rid, fid, self.epoch,
                                     self.sequence[fid], t, payload)  # fmt: skip
            key = None if self.keys is None else self.keys[(self.rid, fid)]
            self.out[fid].send(self.W.encode(message, key))
            self.out[fid].send(mark(self.rid, fid, k))
            self.sent[fid] += 1

    def receive(self, k: int, t: float, wait: bool):
        """(fresh, data, sent) of the last valid frame of event k to arrive; `wait`: for the
        mark (not for a link whose leader is lost: the sample counts as missing)."""
        fresh, data, sent = False, np.zeros(3), 0.0
        if not wait:
            self.missing += 1
            return fresh, data, sent
        deadline = time.monotonic() + self.wait
        while True:
            frame = self.inbox.receive(max(0.0, deadline - time.monotonic()))
            if frame is None:
                self.timeouts += 1
                break
            got = read_mark(frame)
            if got is not None:
                if got[2] >= k:
                    break
                continue  # a late mark of an earlier event
            checked = self.verifier.check(frame, t)
            if isinstance(checked, self.W.Message):
                fresh, data, sent = True, np.array(checked.values()), checked.sent
        if not fresh:
            self.missing += 1
        return fresh, data, sent

    def step(self, k: int, lead: np.ndarray | None, wait: bool) -> dict[str, Any]:
        e = self.events
        t, dt = float(e.time[k]), float(e.step[k])
        t_next = float(e.time[min(k + 1, len(e.time) - 1)])
        reply: dict[str, Any] = {"type": "done", "k": k}
        began = time.perf_counter()
        if self.is_root:
            truth = self.program.event(t, dt, t_next)
        else:
            assert lead is not None and self.slot is not None
            lead_truth = self.R.Truth(lead[:3], lead[3:])
            due = bool(e.control[k, self.slot])
            fresh, data, sent = (False, np.zeros(3), 0.0)
            if due:
                fresh, data, sent = self.receive(k, t, wait)
            if k == 0:
                first = data if fresh else self.R.transmitted(lead_truth)
                self.program.start(lead_truth, first, self.initial_velocity)
            row, truth = self.program.event(t, dt, due, int(e.number[k]), lead_truth, fresh,
                                            data, sent)  # fmt: skip
            # every event (its guards' alarms are in it), as named buffers
            reply["row"] = self.R.row_fields(self.program.row_layout.unpack(row))
            reply["counts"] = {**self.verifier.counts, "missing": self.missing,
                               "timeouts": self.timeouts}  # fmt: skip
        self.send_for(k + 1, truth)
        self.busy += time.perf_counter() - began
        self.n_events += 1
        reply["truth"] = _floats(truth)
        reply["sent"] = {str(f): n for f, n in self.sent.items()}
        return reply

    def serve(self) -> int:
        """Answer the orchestrator until it says stop (or goes away)."""
        self.station.send({"type": "ready", "truth": _floats(self.truth_at(0))})
        while True:
            msg = self.station.receive(self.wait * 10)
            if msg is None:
                print(f"phalanx fleet-robot {self.rid}: the orchestrator went quiet; stopping",
                      file=sys.stderr)  # fmt: skip
                return 1
            kind = msg.get("type")
            if kind == "start" and self.mode == "realtime":
                from ._realtime import serve_realtime

                serve_realtime(self, msg)
            elif kind == "start":
                self.send_for(0, self.truth_at(0))
                self.station.send({"type": "started"})
            elif kind == "step":
                lead = None if msg.get("lead") is None else _array(msg["lead"])
                self.station.send(self.step(int(msg["k"]), lead, bool(msg.get("wait", True))))
            elif kind == "stop":
                per = 1e6 * self.busy / max(1, self.n_events)
                print(f"robot {self.rid}: {self.n_events} events, {per:.0f} us each",
                      file=sys.stderr)  # fmt: skip
                return 0


def _load_keys(keys_dir: str | None, links):
    from ._keys import load_keys

    if keys_dir is None:
        from .._errors import KeyFileError

        raise KeyFileError("no --keys folder given (or run the fleet with --insecure)")
    return load_keys(keys_dir, links)


def run_robot(rid: int, connect: str, keys_dir: str | None, host: str = "127.0.0.1") -> int:
    """The robot process's body: connect, configure, serve; its exit status."""
    import zmq

    from .._errors import PhalanxError

    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the orchestrator handles Ctrl-C for all
    ctx = zmq.Context()
    station = Station(ctx, connect, f"robot-{rid}")
    inbox, world = Inbox(ctx, host), Inbox(ctx, host)
    linger = 0  # [ms] how long unsent messages may hold the exit up
    try:
        station.send({"type": "hello", "robot": rid, "inbox": inbox.endpoint,
                      "world": world.endpoint, "pid": os.getpid(),
                      "pid_space": pid_space()})  # fmt: skip
        config = station.receive(120.0)
        if config is None or config.get("type") != "config":
            print(f"phalanx fleet-robot {rid}: no configuration from {connect}", file=sys.stderr)
            return 1
        try:
            robot = RobotProcess(rid, station, inbox, world, ctx, config, keys_dir)
        except PhalanxError as exc:
            line = str(exc).splitlines()[0]
            station.send({"type": "refused", "robot": rid, "why": line})
            linger = 2000  # the refusal is the one message that must reach the orchestrator
            print(f"phalanx fleet-robot {rid}: refused to start: {line}", file=sys.stderr)
            return EXIT_REFUSED
        return robot.serve()
    finally:
        ctx.destroy(linger=linger)
