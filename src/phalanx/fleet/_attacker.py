"""The attacker on the wire: a process every frame of its links passes through (the
orchestrator gives its inbox as those links' destination, as ARP spoofing would on a switched
network), which forwards, forges, drops, replays, delays or floods them.

    forge   each frame replaced by one whose (theta, v, omega) carry the scenario's false data
            (eq. 5); without the keys its tag is wrong (an authenticating follower drops it:
            the attack becomes loss), with `--stolen-key` it is right (the paper's threat: the
            secure controller is the last line)
    drop    denial of service: no frame passes in the window
    replay  in the window each frame is replaced by the link's frame of `lag` seconds before
    delay   each frame held `delay` seconds
    flood   the frames pass, and garbage at fleet.flood_rate frames per second besides
    scenario each [[attacks]] entry as the kind the wire can carry: false-data as forge, dos as
             drop, replay as replay

Windows: an entry of kind dos or replay gives its [start, end); every other action lasts the
whole run (a false-data signal is zero where it is off). In lockstep mode the attacker acts on
the sender's mark of each event (fleet/_robot_process.py) and passes the mark on.
"""

from __future__ import annotations

import collections
import os
import secrets
import signal
import sys
import time
from dataclasses import dataclass

import numpy as np

from ._lifeline import die_with_parent
from ._robot_process import read_mark
from ._transport import Inbox, Outbox, Station

KINDS = ("forge", "replay", "delay", "drop", "flood", "scenario")
_ENTRY_ACTION = {"false-data": "forge", "dos": "drop", "replay": "replay"}


@dataclass(frozen=True)
class Action:
    """What the attacker does on one link from `start` to `end` [s]."""

    kind: str  # forge, drop, replay, delay, flood
    start: float = -np.inf
    end: float = np.inf
    lag: float = 0.0  # [s] replay: how old the resent frame is; delay: how long a frame waits

    def on(self, t: float) -> bool:
        return self.start <= t < self.end


def plan(scenario, kind: str, links, lag: float | None, delay: float) -> dict[tuple, list[Action]]:
    """Each attacked link's actions, from the scenario's [[attacks]] and the chosen kind."""
    out: dict[tuple, list[Action]] = {tuple(link): [] for link in links}
    for (lead, f), actions in out.items():
        entries = [
            a for a in scenario.attacks
            if a.transmitter == lead and a.receiver in (None, f)
        ]  # fmt: skip
        windows = [
            (a.start, a.end, getattr(a, "lag", None)) for a in entries if a.kind != "false-data"
        ]
        if kind == "scenario":
            for a in entries:
                action = _ENTRY_ACTION[a.kind]
                if action == "forge":
                    actions.append(Action("forge"))
                else:
                    actions.append(Action(action, a.start, a.end, getattr(a, "lag", 0.0) or 0.0))
        elif kind in ("drop", "replay") and windows:
            for start, end, entry_lag in windows:
                actions.append(Action(kind, start, end, lag or entry_lag or 1.0))
        elif kind == "replay":
            actions.append(Action("replay", lag=lag or 1.0))
        elif kind == "delay":
            actions.append(Action("delay", lag=delay))
        else:
            actions.append(Action(kind))
        # a window's action comes before one that lasts the whole run: the first open acts
        actions.sort(key=lambda a: np.isinf(a.start) and np.isinf(a.end))
    return out


def _follower_slots(o) -> dict[int, int]:
    return {o.ids[k]: s for s, k in enumerate(o.loop.followers)}


def windows_at(o, t: float) -> dict[str, list[int]]:
    """The follower slots whose link has a drop or replay window open at t."""
    slots = _follower_slots(o)
    out: dict[str, list[int]] = {"drop": [], "replay": []}
    for (_, f), actions in _plan_of(o).items():
        for a in actions:
            if a.kind in out and a.on(t):
                out[a.kind].append(slots[f])
    return out


def forged_links(o) -> list[int]:
    """The follower slots whose frames the attacker forges."""
    slots = _follower_slots(o)
    return [
        slots[f] for (lead, f), acts in _plan_of(o).items() if any(a.kind == "forge" for a in acts)
    ]


def _plan_of(o):
    cached = getattr(o, "_attack_plan", None)
    if cached is None:
        cached = plan(o.scenario, o.options.attacker, o.attacked_links(), o.options.lag,
                      o.options.delay)  # fmt: skip
        o._attack_plan = cached
    return cached


class Attacker:
    """The attacker's process from its configuration on."""

    def __init__(self, station: Station, inbox: Inbox, ctx, config: dict) -> None:
        import jax

        jax.config.update("jax_enable_x64", True)
        from .. import _simulation
        from .._config import enable_compilation_cache
        from ..scenario._load import parse_toml, validate_scenario
        from ..sim._sampled import run_event_table
        from . import _wire as W
        from ._robot import time_program

        self.W, self.station, self.inbox = W, station, inbox
        enable_compilation_cache()
        scenario = validate_scenario(parse_toml(config["scenario"]), "<fleet>", warn=False)
        built = _simulation.build(scenario)
        self.built = built
        loop = built.loop
        ids = list(built.robot_ids)
        assert built.hardware is not None and scenario.sim.control_rate is not None
        self.events = run_event_table(loop, built.hardware, built.t_final, built.sample_rate)
        self.period = 1.0 / float(scenario.sim.control_rate)
        links = [(int(a), int(b)) for a, b, _ in config["links"]]
        self.out = {(int(a), int(b)): Outbox(ctx, e) for a, b, e in config["links"]}
        self.slot = {(ids[loop.leaders[s]], ids[k]): s for s, k in enumerate(loop.followers)}
        self.plan = plan(scenario, config["kind"], links, config["lag"], config["delay"])
        self.keys = None
        if config["stolen_key"]:
            from ._keys import load_keys

            self.keys = load_keys(config["keys"], links)
        self.own_key = secrets.token_bytes(32)  # what a forger without the keys signs with
        self.attacks = time_program(loop.attacks)  # compiled once, as the record's
        self.flood = round(float(config["flood_rate"]) * self.period)
        self.captured: dict[tuple, collections.deque] = {
            k: collections.deque(maxlen=100_000) for k in links
        }
        self.held: dict[tuple, list] = {k: [] for k in links}
        self.pending: dict[tuple, list] = {k: [] for k in links}
        self.counts: collections.Counter[str] = collections.Counter()
        self.rng = np.random.default_rng(secrets.randbits(64))

    def false_data(self, link, t: float) -> np.ndarray:
        return self.attacks(t)[self.slot[link]]

    def _forge(self, link, frame: bytes, t: float) -> bytes | None:
        W = self.W
        parsed = _parse(W, frame)
        if parsed is None:
            return None
        values = np.array(parsed.values()) + self.false_data(link, parsed.sent)
        forged = W.Message(parsed.kind, parsed.sender, parsed.receiver, parsed.epoch,
                           parsed.sequence, parsed.sent, W.leader_state(values))  # fmt: skip
        key = self.keys[link] if self.keys is not None else self.own_key
        self.counts["forged"] += 1
        return W.encode(forged, key)

    def act(self, link, frames: list[bytes], t: float) -> list[bytes]:
        """What the attacker sends on `link` at time t in place of the genuine `frames`."""
        for f in frames:
            self.captured[link].append((t, f))
        action = next((a for a in self.plan[link] if a.on(t)), None)
        if action is None:
            return frames
        if action.kind == "forge":
            return [g for f in frames if (g := self._forge(link, f, t)) is not None]
        if action.kind == "drop":
            self.counts["dropped"] += len(frames)
            return []
        if action.kind == "replay":
            old = [f for (s, f) in self.captured[link] if s <= t - action.lag + 1e-9]
            self.counts["replayed"] += 1 if old else 0
            return old[-1:] if old else []
        if action.kind == "delay":
            self.held[link].extend((t + action.lag, f) for f in frames)
            due = [f for (when, f) in self.held[link] if when <= t + 1e-9]
            self.held[link] = [(w, f) for (w, f) in self.held[link] if w > t + 1e-9]
            return due
        if action.kind == "flood":
            garbage = [self.rng.bytes(int(self.rng.integers(1, 200))) for _ in range(self.flood)]
            self.counts["flooded"] += len(garbage)
            return garbage + frames
        return frames

    def serve(self) -> int:
        """Relay until the orchestrator says stop. Lockstep: each link's frames of an event are
        acted on at the sender's mark; realtime (after the start's t0): as they arrive, with
        held (delayed) frames released as their time comes."""
        self.station.send({"type": "ready"})
        self.t0: int | None = None
        while True:
            frame = self.inbox.receive(0.002 if self.t0 is not None else 0.05)
            if frame is not None:
                self.on_frame(frame)
            if self.t0 is not None:
                self.release((time.monotonic_ns() - self.t0) / 1e9)
            if frame is not None:
                continue
            msg = self.station.receive(0.0)
            if msg is not None and msg.get("type") == "stop":
                return 0
            if msg is not None and msg.get("type") == "start" and msg.get("t0") is not None:
                self.t0 = int(msg["t0"])

    def release(self, now: float) -> None:
        """Realtime: the held frames whose delay is over, sent."""
        for link, held in self.held.items():
            due = [f for (when, f) in held if when <= now]
            if due:
                self.held[link] = [(w, f) for (w, f) in held if w > now]
                for f in due:
                    self.out[link].send(f)

    def on_frame(self, frame: bytes) -> None:
        got = read_mark(frame)
        if got is not None:
            sender, receiver, k = got
            link = (sender, receiver)
            if link not in self.out:
                return
            t = float(self.events.time[min(k, len(self.events.time) - 1)])
            for f in self.act(link, self.pending[link], t):
                self.out[link].send(f)
            self.pending[link] = []
            self.out[link].send(frame)
            return
        parsed = _parse(self.W, frame)
        if parsed is None or (parsed.sender, parsed.receiver) not in self.pending:
            return
        link = (parsed.sender, parsed.receiver)
        if self.t0 is None:  # lockstep: until the sender's mark
            self.pending[link].append(frame)
            return
        for f in self.act(link, [frame], (time.monotonic_ns() - self.t0) / 1e9):
            self.out[link].send(f)


def _parse(W, frame: bytes):
    """A frame's fields read without its tag checked (the frames are signed, not secret)."""
    try:
        v = W.Verifier(None, _receiver(frame), _epoch(frame), max_age=float("inf"))
        out = v.check(frame, 0.0)
        return out if isinstance(out, W.Message) else None
    except Exception:
        return None


def _receiver(frame: bytes) -> int:
    return int.from_bytes(frame[6:8], "big")


def _epoch(frame: bytes) -> int:
    return int.from_bytes(frame[8:12], "big")


def run_attacker(connect: str, host: str = "127.0.0.1") -> int:
    import zmq

    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    ctx = zmq.Context()
    station = Station(ctx, connect, "attacker")
    inbox = Inbox(ctx, host)
    try:
        station.send({"type": "hello", "inbox": inbox.endpoint, "pid": os.getpid()})
        config = station.receive(120.0)
        if config is None or config.get("type") != "config":
            print("phalanx fleet attacker: no configuration", file=sys.stderr)
            return 1
        return Attacker(station, inbox, ctx, config).serve()
    finally:
        ctx.destroy(linger=0)
