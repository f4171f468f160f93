"""The orchestrator of a fleet run: it starts one process per robot (and one per attacker),
configures them, keeps the clock and the world in lockstep mode, gathers what they record into
the layout of result.nc (docs/results.md) with the message counters of every link, and ends
every process it started, however the run ends.

    robots + attacker --hello--> orchestrator --config--> each (routes, epoch, scenario)
    orchestrator --start--> leaders send event 0's frames
    per event k: --step k (the leader's true pose for each follower's sensor)--> every robot
                 <--done k (its truth at k + 1, at an output time its row of the record)--
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import secrets
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from .._errors import FleetError, RunInterrupted, ScenarioError
from ._lifeline import PARENT, pid_alive, pid_space
from ._robot_process import EXIT_REFUSED
from ._transport import Control

ATTACKER = "attacker"


class RobotLost(FleetError):
    exit_code = 1


@dataclasses.dataclass(frozen=True)
class FleetOptions:
    """How a fleet run is made (`run_fleet`'s keywords)."""

    mode: str = "lockstep"  # or "realtime"
    keys: str | None = None  # the keys folder (None: `insecure` must be True)
    insecure: bool = False
    attacker: str | None = None  # forge, replay, delay, drop, flood, scenario
    stolen_key: bool = False  # the attacker has the links' keys
    delay: float = 0.1  # [s] the delay attacker's
    lag: float | None = None  # [s] the replay attacker's (None: the scenario's, or 1 s)
    logs: str | None = None  # a folder for each process's stderr


@dataclasses.dataclass
class _Child:
    name: str
    proc: subprocess.Popen | None  # None: started by hand (an external robot)
    log: Any = None


def _python_module(*args: str) -> list[str]:
    return [sys.executable, "-m", "phalanx.fleet", *args]


def robots_scenario(scenario):
    """The scenario as the robots run it: the attacks are not in the loop but on the wire
    (an attacker process), and the network is the real one."""
    return scenario.model_copy(update={"attacks": []})


def check_runnable(scenario) -> None:
    """What a fleet run needs of its scenario (one problem per line, exit 2)."""
    from .._errors import Problem

    problems = []
    if scenario.sim.control_rate is None:
        why = "a fleet runs sampled-data control: give the robots' computers a rate (100)"
        problems.append(Problem("sim.control_rate", why))
    if scenario.network is not None:
        why = "the fleet's network is the real one: a model of its delay and loss has no place"
        problems.append(Problem("network", why))
    if problems:
        raise ScenarioError(scenario._source, problems)


class Orchestrator:
    """One fleet run (`run`), its processes and what it gathered."""

    def __init__(self, scenario, options: FleetOptions) -> None:
        import zmq

        from .. import _simulation

        check_runnable(scenario)
        self.scenario, self.options = scenario, options
        self.fleet = scenario.fleet or _default_fleet()
        self.run_scenario = robots_scenario(scenario)
        self.built = _simulation.build(self.run_scenario)
        self.attacked_built = _simulation.build(scenario) if options.attacker else None
        self.loop = self.built.loop
        self.ids = list(self.built.robot_ids)
        self.epoch = secrets.randbits(32)
        self.ctx = zmq.Context()
        self.control = Control(self.ctx, self.fleet.host, self.fleet.control_port)
        self.children: dict[str, _Child] = {}
        self.inboxes: dict[str, str] = {}
        self.pids: dict[str, int] = {}
        self.local_pids: dict[str, int] = {}  # robots started by hand on this machine
        self.created = time.monotonic()

    # ------------------------------------------------------------------------- processes
    def _spawn(self, name: str, args: list[str]) -> None:
        log = None
        if self.options.logs is not None:
            Path(self.options.logs).mkdir(parents=True, exist_ok=True)
            log = open(Path(self.options.logs) / f"{name}.log", "wb")
        env = {**os.environ, "PYTHONUNBUFFERED": "1", PARENT: str(os.getpid())}
        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=log or subprocess.DEVNULL,
                                stderr=log or subprocess.DEVNULL, start_new_session=True,
                                env=env)  # fmt: skip
        self.children[name] = _Child(name, proc, log)

    def start_processes(self) -> None:
        endpoint = self.control.endpoint
        security = ["--insecure"] if self.options.insecure else ["--keys", str(self.options.keys)]
        for rid in self.ids:
            name = f"robot-{rid}"
            if rid in self.fleet.external:
                self.children[name] = _Child(name, None)
                how = "--insecure" if self.options.insecure else f"--keys {self.options.keys}"
                command = f"phalanx fleet-robot {rid} --connect {endpoint} {how}"
                print(f"phalanx fleet: waiting for robot {rid}: start it with `{command}`",
                      file=sys.stderr)  # fmt: skip
                continue
            self._spawn(name, _python_module("robot", str(rid), "--connect", endpoint,
                                             "--host", self.fleet.host, *security))  # fmt: skip
        if self.options.attacker:
            self._spawn(ATTACKER, _python_module("attacker", "--connect", endpoint,
                                                 "--host", self.fleet.host))  # fmt: skip

    def stop_processes(self) -> None:
        """Every process this run started ends: asked, then terminated, then killed."""
        for name in list(self.children):
            with contextlib.suppress(Exception):
                self.control.send(name, {"type": "stop"})
        deadline = time.monotonic() + 2.0
        for child in self.children.values():
            if child.proc is None:
                continue
            with contextlib.suppress(subprocess.TimeoutExpired):
                child.proc.wait(max(0.01, deadline - time.monotonic()))
            if child.proc.poll() is None:
                child.proc.terminate()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    child.proc.wait(2.0)
            if child.proc.poll() is None:
                child.proc.kill()
                child.proc.wait()
            if child.log is not None:
                child.log.close()
        self.ctx.destroy(linger=0)

    def _dead(self) -> list[str]:
        """The processes that ended: the children, and the robots started by hand on this
        machine and in this pid namespace (their pid is checked, so that their end is seen at
        once, not after `timeout`)."""
        out = []
        for n, c in self.children.items():
            if c.proc is not None:
                if c.proc.poll() is not None:
                    out.append(n)
            elif n in self.local_pids and not pid_alive(self.local_pids[n]):
                out.append(n)
        return out

    def _exit_code(self, name: str) -> int | str:
        proc = self.children[name].proc
        return "unknown: started by hand" if proc is None else proc.returncode

    def receive(self, wanted: set[str], kind: str, t: float, lossy: bool = False
                ) -> dict[str, dict]:  # fmt: skip
        """The answers of kind `kind` from every process in `wanted`. `lossy`: a process that
        ended or went quiet is left out of the answers (the caller sees who is missing)
        instead of ending the run."""
        got: dict[str, dict] = {}
        deadline = time.monotonic() + self.fleet.timeout
        while len(got) < len(wanted):
            msg = self.control.receive(min(0.25, max(0.0, deadline - time.monotonic())))
            if msg is not None:
                name, body = msg
                if body.get("type") == "refused":
                    raise FleetError(f"{name} refused to start: {body.get('why', '')}")
                if name in wanted and body.get("type") == kind:
                    got[name] = body
                continue
            dead = [n for n in self._dead() if n in wanted and n not in got]
            if dead and lossy and ATTACKER not in dead:
                wanted = wanted - set(dead)
                continue
            if dead:
                codes = {n: self._exit_code(n) for n in dead}
                if any(c == EXIT_REFUSED for c in codes.values()):
                    raise FleetError(f"{', '.join(dead)} refused to start (see its log)")
                raise RobotLost(f"{', '.join(dead)} ended (exit {codes})")
            if time.monotonic() > deadline:
                missing = sorted(wanted - set(got))
                if lossy and ATTACKER not in missing:
                    for name in missing:  # quiet: as good as lost, and made so
                        child = self.children.get(name)
                        if child is not None and child.proc is not None:
                            child.proc.kill()
                    return got
                raise RobotLost(f"{', '.join(missing)} did not answer within "
                                f"{self.fleet.timeout:g} s")  # fmt: skip
        return got

    # -------------------------------------------------------------------------- set up
    def configure(self) -> dict[str, np.ndarray]:
        """Hello from every process, their configuration, their truth at t = 0."""
        from ..scenario._load import scenario_to_toml

        names = {f"robot-{rid}" for rid in self.ids}
        if self.options.attacker:
            names.add(ATTACKER)
        hellos = self.receive(names, "hello", 0.0)
        self.worlds: dict[str, str] = {}
        for name, body in hellos.items():
            self.inboxes[name] = body["inbox"]
            self.worlds[name] = body.get("world", "")
            self.pids[name] = int(body["pid"])
            space = body.get("pid_space")
            if self.children[name].proc is None and space and space == pid_space():
                self.local_pids[name] = int(body["pid"])
        attacked = self.attacked_links()
        routes = {}
        for s, lead in enumerate(self.loop.leaders):
            fid = self.ids[self.loop.followers[s]]
            routes[(self.ids[lead], fid)] = (
                self.inboxes[ATTACKER] if (self.ids[lead], fid) in attacked
                else self.inboxes[f"robot-{fid}"]
            )  # fmt: skip
        toml = scenario_to_toml(self.run_scenario)
        for rid in self.ids:
            mine = {str(f): e for (lead, f), e in routes.items() if lead == rid}
            world = {str(f): self.worlds[f"robot-{f}"] for (lead, f) in routes if lead == rid}
            self.control.send(f"robot-{rid}", {
                "type": "config", "scenario": toml, "epoch": self.epoch, "routes": mine,
                "world": world,
                "insecure": self.options.insecure, "max_age": self.fleet.max_age,
                "window": self.fleet.window, "timeout": self.fleet.timeout,
                "mode": self.options.mode,
            })  # fmt: skip
        if self.options.attacker:
            self.control.send(ATTACKER, self.attacker_config(routes, attacked))
        ready = self.receive(names, "ready", 0.0)
        return {n: np.frombuffer(b["truth"], np.float64) for n, b in ready.items() if "truth" in b}

    def attacked_links(self) -> set[tuple[int, int]]:
        """The links the attacker sits on: those of the scenario's [[attacks]]."""
        if not self.options.attacker:
            return set()
        out = set()
        fids = {self.ids[self.loop.followers[s]]: self.ids[lead]
                for s, lead in enumerate(self.loop.leaders)}  # fmt: skip
        for a in self.scenario.attacks:
            for f, lead in fids.items():
                if lead == a.transmitter and (a.receiver is None or a.receiver == f):
                    out.add((lead, f))
        if not out:
            raise FleetError(f"--attacker {self.options.attacker}: the scenario attacks no link "
                             "(add [[attacks]] entries that name the links)")  # fmt: skip
        return out

    def attacker_config(self, routes, attacked) -> dict[str, Any]:
        from ..scenario._load import scenario_to_toml

        o = self.options
        return {
            "type": "config", "scenario": scenario_to_toml(self.scenario), "kind": o.attacker,
            "links": [[lead, f, self.inboxes[f"robot-{f}"]] for lead, f in sorted(attacked)],
            "epoch": self.epoch, "stolen_key": o.stolen_key,
            "keys": None if o.keys is None else str(o.keys), "delay": o.delay, "lag": o.lag,
            "flood_rate": self.fleet.flood_rate, "mode": o.mode,
        }  # fmt: skip

    # -------------------------------------------------------------------------- lockstep
    def run_lockstep(self, on_progress=None):
        """The run, one event at a time; (Trajectory, counters) of what was gathered."""
        from ..sim._sampled import run_event_table
        from ._gather import Gatherer

        truths0 = self.configure()
        built, loop = self.built, self.loop
        events = run_event_table(loop, built.hardware, built.t_final, built.sample_rate)
        gather = Gatherer(self, events)
        truth = np.stack([truths0[f"robot-{rid}"] for rid in self.ids])
        names = {f"robot-{rid}" for rid in self.ids}
        gather.note_truth(0, truth)
        self.broadcast(names, {"type": "start"})
        self.receive(names, "started", 0.0)
        n = len(events.time)
        last_progress = time.monotonic()
        gather.started = time.monotonic()
        lossy = self.fleet.on_robot_loss == "continue"
        alive = set(names)
        try:
            for k in range(n):
                t = float(events.time[k])
                for s, lead in enumerate(loop.leaders):
                    name = f"robot-{self.ids[loop.followers[s]]}"
                    if name in alive:  # a follower of a lost robot waits for no frame
                        wait = f"robot-{self.ids[lead]}" in alive
                        self.control.send(name, {"type": "step", "k": k, "wait": wait,
                                                 "lead": truth[lead].tobytes()})  # fmt: skip
                root = f"robot-{self.ids[loop.root]}"
                if root in alive:
                    self.control.send(root, {"type": "step", "k": k})
                done = self.receive(alive, "done", t, lossy)
                for name in sorted(alive - set(done)):
                    alive.discard(name)
                    gather.robot_lost(name, t)
                done = gather.stand_ins(done, truth)
                stop = gather.add(k, truth, done)
                truth = np.stack([np.frombuffer(done[f"robot-{rid}"]["truth"], np.float64)
                                  for rid in self.ids])  # fmt: skip
                if k + 1 < n:
                    gather.note_truth(k + 1, truth)
                if on_progress is not None and time.monotonic() - last_progress > 0.2:
                    on_progress(min(1.0, t / built.t_final))
                    last_progress = time.monotonic()
                if stop:
                    break
            if on_progress is not None:
                on_progress(min(1.0, gather.reached / built.t_final))
            gather.stepped = time.monotonic() - gather.started
        except KeyboardInterrupt:
            gather.interrupted = True
        except RobotLost as exc:
            gather.lost = str(exc)
        return gather.trajectory(), gather

    def broadcast(self, names, message) -> None:
        for name in names:
            self.control.send(name, message)


def _default_fleet():
    from ..scenario._fleet import FleetSpec

    return FleetSpec()


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM ends a run as Ctrl-C does (what was gathered is kept), unless someone (the
    command line) already handles it."""
    if signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def terminated(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def run_fleet(
    scenario,
    *,
    keys: str | os.PathLike | None = None,
    insecure: bool = False,
    mode: str = "lockstep",
    attacker: str | None = None,
    stolen_key: bool = False,
    delay: float = 0.1,
    lag: float | None = None,
    logs: str | os.PathLike | None = None,
    progress=False,
) -> xr.Dataset:
    """Run `scenario` with one OS process per robot on a real network (docs/fleet.md); the
    result Dataset (result.nc's layout plus each link's message counters).

    `keys`: the folder `phalanx keys` wrote (or `insecure=True`: no authentication, said in
    the result). `mode`: "lockstep" (simulated time; without an attacker the in-process
    sampled run exactly) or "realtime" (the wall clock at the control rate). `attacker`: a
    process on the links of the scenario's [[attacks]]: "forge" (with `stolen_key`, the keys),
    "replay" (frames `lag` s old), "delay" (held `delay` s), "drop", "flood", or "scenario".
    `logs`: a folder for each process's stderr. Every process it starts has ended when it
    returns or raises: a run stopped by a guard or a lost robot raises SimulationError, Ctrl-C
    (or SIGTERM) RunInterrupted, both with the Dataset of what was gathered."""
    from ._attacker import KINDS

    if (keys is None) == (not insecure):
        raise FleetError("give keys (a folder written by `phalanx keys`) or insecure=True")
    if mode not in ("lockstep", "realtime"):
        raise FleetError(f"mode {mode!r}: choose lockstep or realtime")
    if attacker is not None and attacker not in KINDS:
        raise FleetError(f"attacker {attacker!r}: choose one of {', '.join(KINDS)}")
    if stolen_key and (attacker is None or keys is None):
        raise FleetError("stolen_key needs an attacker and keys")
    if getattr(scenario, "detector", None) is not None:
        raise FleetError(
            f"{scenario.name}: [detector]: a fleet robot does not run an on-board detector yet; "
            "run the scenario in process (`phalanx run`), or remove [detector]"
        )
    options = FleetOptions(mode, None if keys is None else str(keys), insecure, attacker,
                           stolen_key, delay, lag, None if logs is None else str(logs))  # fmt: skip
    return _run(scenario, options, progress)


def _run(scenario, options: FleetOptions, progress=False) -> xr.Dataset:
    from .._config import float64
    from .._errors import SimulationError
    from .._progress import run_bar

    orchestrator = Orchestrator(scenario, options)
    with _sigterm_as_interrupt():
        try:
            orchestrator.start_processes()
            with run_bar(scenario.name, orchestrator.built.t_final, progress) as on_progress:
                if options.mode == "realtime":
                    from ._realtime import run_realtime

                    traj, gather = float64(run_realtime)(orchestrator, on_progress)
                else:
                    traj, gather = float64(orchestrator.run_lockstep)(on_progress)
        finally:
            orchestrator.stop_processes()
    ds = None if traj.record is None else gather.dataset(traj)
    if gather.interrupted:
        exc = RunInterrupted(gather.reached, traj)
        exc.dataset = ds
        raise exc
    failure = traj.failure
    if ds is None:
        raise FleetError(f"{scenario.name}: the fleet recorded nothing ({failure})")
    if failure is not None:
        ids = orchestrator.built.robot_ids
        raise SimulationError(
            f"{scenario.name}: fleet run stopped — {failure.message(ids)}",
            dataset=ds,
            robot=ids[failure.robot] if failure.robot is not None else None,
            quantity=failure.quantity,
            time=failure.time,
            reason=failure.reason,
        )
    return ds
