"""What a fleet run records: the robots' rows and truths laid out as the in-process engines
lay out their Record (sim/_closed_loop.py), so that the same `to_dataset` makes result.nc, plus
each link's message counters.

The false data in what a follower used (`attack`) is what it received less what its leader
sent (the orchestrator keeps every robot's transmitted (theta, v, omega) per event time, the
time stamp of a frame names the one it carried)."""

from __future__ import annotations

import dataclasses
import sys
from typing import Any

import jax
import numpy as np
import xarray as xr

from ..sim._closed_loop import LinkRecord, Record
from ..sim._driver import Failure, Trajectory
from ..sim._simulate import GUARD_TEXT
from . import _robot as R

GUARDS = ("distance", "speed", "position", "finite")
TIMING = ("lateness", "latency", "busy", "missed")  # realtime, per robot and period
REASONS = ("forged", "replayed", "stale", "malformed")


class Gatherer:
    """The records of one fleet run, event by event."""

    def __init__(self, orchestrator, events, realtime: bool = False) -> None:
        self.o, self.events, self.realtime = orchestrator, events, realtime
        self.timing: list[np.ndarray] = []  # realtime, per output time (N, 4): TIMING
        self.finished: dict[str, dict] = {}
        self.lost_at: dict[int, float] = {}  # robot index -> when its process was lost
        self._last: dict[str, dict] = {}  # each robot's last answer
        self.started = float("nan")  # [s] monotonic: the first event's start
        self.stepped = float("nan")  # [s] from the first event to the last
        loop = orchestrator.loop
        self.n_f = len(loop.followers)
        self.history: list[dict[float, np.ndarray]] = [{} for _ in orchestrator.ids]
        self.ts: list[float] = []
        self.records: list[Record] = []
        self.counts: list[np.ndarray] = []  # per output time (F, 6): accepted, REASONS, missing
        self.failure: Failure | None = None
        self.lost: str | None = None
        self.reached = 0.0
        self.interrupted = False
        self._sent = np.zeros(self.n_f)
        self._attack_sent = self._wire_false_data()

    def robot_lost(self, name: str, t: float) -> None:
        """`[fleet] on_robot_loss = "continue"`: the robot's process is gone at t; its body
        stays where it was, at rest, and its followers hold their data (and grow stale)."""
        index = self.o.ids.index(int(name.removeprefix("robot-")))
        self.lost_at[index] = t
        print(f"phalanx fleet: {name} lost at t = {t:g} s; the run goes on without it",
              file=sys.stderr)  # fmt: skip

    def stand_ins(self, done: dict[str, dict], truth: np.ndarray) -> dict[str, dict]:
        """The answers of the lost robots made up: their last, with the body at rest where it
        was and a record row of NaN (and no alarm)."""
        for name, body in done.items():
            self._last[name] = body
        out = dict(done)
        for index in self.lost_at:
            name = f"robot-{self.o.ids[index]}"
            last = dict(self._last.get(name, {}))
            frozen = truth[index].copy()
            frozen[3:] = 0.0
            last["truth"] = frozen.tobytes()
            if "row" in last:
                last["row"] = {k: None if v is None else
                               np.full(len(v) // 8, 0.0 if k == "alarms" else np.nan).tobytes()
                               for k, v in last["row"].items()}  # fmt: skip
            out[name] = last
        return out

    def note_truth(self, k: int, truth: np.ndarray) -> None:
        """Every robot's truth (N, 5) at event k: what each transmits then."""
        t = float(self.events.time[k])
        for i in range(truth.shape[0]):
            self.history[i][t] = np.array([truth[i, 2], truth[i, 3], truth[i, 4]])

    def add(self, k: int, truth: np.ndarray, done: dict[str, dict]) -> bool:
        """Event k's answers (`truth` (N, 5) at t_k); True if the run stops here."""
        o, loop, e = self.o, self.o.loop, self.events
        t = float(e.time[k])
        self.reached = t
        followers = [done[f"robot-{o.ids[loop.followers[s]]}"] for s in range(self.n_f)]
        for s, lead in enumerate(loop.leaders):
            sent = done[f"robot-{o.ids[lead]}"].get("sent", {})
            self._sent[s] = sent.get(str(o.ids[loop.followers[s]]), self._sent[s])
        rows = [R.row_of(body["row"]) for body in followers]
        if e.record[k]:
            self._record(k, t, truth, rows, followers, done)
        return self._check(t, truth, rows)

    def _check(self, t: float, truth: np.ndarray, rows) -> bool:
        """The guards (sim/_simulate.violations_of) on what the robots said at event k."""
        loop = self.o.loop
        for s, row in enumerate(rows):
            alarms = np.asarray(row.alarms)
            for name, on in zip(GUARDS, alarms, strict=True):
                if on:
                    self.failure = Failure(t, loop.followers[s], *GUARD_TEXT[name])
                    return True
        if not np.all(np.isfinite(truth[loop.root])):
            self.failure = Failure(t, loop.root, *GUARD_TEXT["finite"])
            return True
        return False

    def _record(self, k, t, truth, rows, followers, answers) -> None:
        loop = self.o.loop
        stack = lambda get: np.stack([np.asarray(get(r)) for r in rows])  # noqa: E731
        received = stack(lambda r: r.received)
        used_sent = stack(lambda r: r.used_sent)
        transmitted = np.stack([
            self.history[loop.leaders[s]].get(self._key(float(used_sent[s])), np.full(3, np.nan))
            for s in range(self.n_f)
        ])  # fmt: skip
        counts = np.array([
            [f["counts"].get("accepted", 0)] + [f["counts"].get(r, 0) for r in REASONS]
            + [f["counts"].get("missing", 0)]
            for f in followers
        ], float)  # fmt: skip
        accepted = counts[:, 0]
        windows = self._windows(t)
        link: dict[str, Any] = dict(
            age=t - used_sent,
            sent=self._sent.copy(),
            lost=np.maximum(self._sent - accepted, 0.0),
            dos=windows["drop"],
            replay=windows["replay"],
            attack_sent=self._attack_sent(t),
        )
        fields: dict[str, Any] = dict(
            pose=truth[:, :3].copy(),
            velocity=truth[:, 3:].copy(),
            controller=jax.tree.map(lambda *a: np.stack([np.asarray(x) for x in a]),
                                    *[r.controller for r in rows]),
            attack=received - transmitted,
            received=received,
            tau_applied=None if rows[0].tau_applied is None else stack(lambda r: r.tau_applied),
            measured=None if rows[0].measured is None else stack(lambda r: r.measured),
            link=LinkRecord(**link),
        )  # fmt: skip
        for name in ("l", "phi", "psi", "l_d", "psi_d", "e1", "e2", "tau", "tau_d"):
            fields[name] = stack(lambda r, name=name: getattr(r, name))
        self.records.append(Record(**fields))
        self.ts.append(t)
        self.counts.append(counts)
        if self.realtime:
            names = [f"robot-{rid}" for rid in self.o.ids]
            self.timing.append(np.array([
                [float(answers[n].get(k, np.nan)) for k in TIMING] for n in names
            ]))  # fmt: skip

    def _key(self, sent: float) -> float:
        """The event time whose data a frame stamped `sent` carried: that time itself in
        lockstep; in realtime the period it was sent in (a stamp is the wall time of the
        sending, a fraction of a millisecond after the period's start)."""
        if not self.realtime:
            return sent
        p = int(np.clip(round(sent * float(self.o.scenario.sim.control_rate)), 0,
                        len(self.events.time) - 1))  # fmt: skip
        return float(self.events.time[p])

    # ------------------------------------------------------------------ the attacker's side
    def _windows(self, t: float) -> dict[str, np.ndarray]:
        """1.0 on the followers whose link the attacker drops or replays on at t."""
        from ._attacker import windows_at

        out = {"drop": np.zeros(self.n_f), "replay": np.zeros(self.n_f)}
        if self.o.options.attacker:
            for kind, slots in windows_at(self.o, t).items():
                if kind in out:
                    out[kind][slots] = 1.0
        return out

    def _wire_false_data(self):
        """t -> (F, 3): the false data of eq. (5) a forging attacker puts on each link."""
        o = self.o
        if not o.options.attacker or o.attacked_built is None:
            return lambda t: np.zeros((self.n_f, 3))
        from ._attacker import forged_links

        attacks = o.attacked_built.loop.attacks
        mask = np.zeros((self.n_f, 1))
        mask[forged_links(o)] = 1.0
        attack_at = R.time_program(attacks)

        def at(t: float) -> np.ndarray:
            return attack_at(t) * mask

        return at

    # --------------------------------------------------------------------------- results
    def trajectory(self) -> Trajectory:
        failure = self.failure
        if self.interrupted:
            failure = Failure(self.reached, None, "run", "interrupted by the user")
        elif self.lost is not None and failure is None:
            failure = Failure(self.reached, None, "fleet", self.lost)
        if not self.records:
            record = None
        else:
            record = jax.tree.map(lambda *a: np.stack(a), *self.records)
        return Trajectory(np.array(self.ts), record, failure, len(self.ts), 0)

    def dataset(self, traj: Trajectory) -> xr.Dataset:
        """result.nc's layout, the fleet's counters and what the run was."""
        from ..io._results import to_dataset

        o = self.o
        # the scenario as given (its [[attacks]] are the attacker's to carry out, or nobody's:
        # fleet_attacker says which), so that result.nc's scenario is scenario.toml
        built = dataclasses.replace(o.built, scenario=o.scenario)
        ds = to_dataset(built, traj)
        n = len(o.ids)
        fol = np.array(o.loop.followers)
        counts = np.full((len(self.ts), n, 6), np.nan)
        if self.counts:
            counts[:, fol] = np.stack(self.counts)
        ds["messages_accepted"] = (("time", "robot"), counts[..., 0],
                                   {"long_name": "valid frames received on the robot's "
                                    "incoming link so far", "units": "1"})  # fmt: skip
        ds = ds.assign_coords(reason=list(REASONS))
        ds["messages_rejected"] = (("time", "robot", "reason"), counts[..., 1:5],
                                   {"long_name": "frames dropped on the robot's incoming link "
                                    "so far, by reason", "units": "1"})  # fmt: skip
        ds["messages_missing"] = (("time", "robot"), counts[..., 5],
                                  {"long_name": "samples at which no valid frame had arrived "
                                   "(the last one held)", "units": "1"})  # fmt: skip
        if "packet_age" in ds:
            stale = (ds["packet_age"] > o.fleet.max_age).astype(float)
            ds["stale_alarm"] = stale.where(ds["packet_age"].notnull())
            ds["stale_alarm"].attrs = {"long_name": "1 while the leader data the robot uses is "
                                       "older than fleet.max_age", "units": "1"}  # fmt: skip
        if self.realtime and self.timing:
            timing = np.stack(self.timing)
            for j, (name, long_name, units) in enumerate([
                ("period_lateness", "how late the robot's period started (wall clock)", "s"),
                ("latency", "one-way latency of the leader frame used (receive - send)", "s"),
                ("compute_time", "wall time of the robot's period: receive, step, send", "s"),
                ("deadline_missed", "1 where the period's work ended after the next period's "
                 "start", "1"),
            ]):  # fmt: skip
                ds[name] = (("time", "robot"), timing[..., j], {"long_name": long_name,
                                                                "units": units})  # fmt: skip
            ds["latency"] = ds["latency"].where(ds["leader"] >= 0)
            ds.attrs.update(realtime_summary(ds, self.finished, o.ids))
        if self.lost_at:
            lost = np.zeros((len(self.ts), n))
            for index, when in self.lost_at.items():
                lost[:, index] = np.asarray(self.ts) >= when
            attrs = {"long_name": "1 once the robot's process was lost", "units": "1"}
            ds["robot_lost"] = (("time", "robot"), lost, attrs)
            ds.attrs["fleet_lost"] = "; ".join(
                f"robot {o.ids[i]} at t = {t:g} s" for i, t in sorted(self.lost_at.items())
            )
        ds.attrs.update(fleet_attrs(o))
        ds.attrs["fleet_startup_seconds"] = float(self.started - o.created)
        ds.attrs["fleet_stepping_seconds"] = float(self.stepped)
        return ds


def fleet_attrs(o) -> dict[str, Any]:
    opt = o.options
    if opt.insecure:
        security = "INSECURE: messages not authenticated (--insecure)"
    else:
        security = (
            f"HMAC-SHA256 with the keys of {opt.keys}, an anti-replay window of "
            f"{o.fleet.window} messages, a maximum age of {o.fleet.max_age:g} s"
        )
    attacker = "none"
    if opt.attacker:
        attacker = opt.attacker + (
            " with the stolen keys" if opt.stolen_key else " without the keys"
        )
    return {
        "fleet_mode": opt.mode,
        "fleet_security": security,
        "fleet_attacker": attacker,
        "fleet_max_age": float(o.fleet.max_age),
        "fleet_epoch": int(o.epoch),
    }


def realtime_summary(ds: xr.Dataset, finished: dict[str, dict], ids) -> dict[str, Any]:
    """The realtime run's figures: latency percentiles over every follower's frames, deadline
    misses, CPU per process."""
    latency = ds["latency"].values
    latency = latency[np.isfinite(latency)]
    cpu = [float(finished.get(f"robot-{rid}", {}).get("cpu", np.nan)) for rid in ids]
    out: dict[str, Any] = {
        "fleet_deadline_misses": int(np.nansum(ds["deadline_missed"].values)),
        "fleet_cpu_seconds": ", ".join(
            f"robot {rid}: {c:.2f}" for rid, c in zip(ids, cpu, strict=True)
        ),
    }
    if latency.size:
        out["fleet_latency_p50_us"] = float(np.percentile(latency, 50) * 1e6)
        out["fleet_latency_p99_us"] = float(np.percentile(latency, 99) * 1e6)
        out["fleet_latency_max_us"] = float(latency.max() * 1e6)
    return out
