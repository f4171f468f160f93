"""An attack synthesis problem: the scenario with the reach's channels as its attacks, the
budget and basis that turn parameters z into admissible signals, the objective, and the
differentiable rollout. Everything the optimiser and the comparisons evaluate goes through
here, so they all score attacks the same way."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable
from typing import Any

import jax.numpy as jnp
import numpy as np
import xarray as xr
from jax import Array

from .._errors import AttackError
from .._signals import Signal
from ..scenario._build import BuiltScenario, build
from ..scenario._schema import Scenario
from ..sweep._compare import controller_table
from ._basis import Basis
from ._budget import Budget
from ._objective import Objective, Trace, trace_of_dataset
from ._reach import Reach
from ._rollout import GradientOptions, Rollout, RunStatus
from ._sampled_rollout import SampledRollout
from ._stealth import Stealth


def with_controller(scn: Scenario, kind: str) -> Scenario:
    """`scn` with every follower on `kind` (the scenario's own gains for its own kind, the
    kind's defaults for any other, as `phalanx compare` does)."""
    changes: dict[str, Any] = {"controller": controller_table(scn, kind)}
    for k, robot in enumerate(scn.robots):
        if robot.controller:
            changes[f"robots[{k}].controller"] = {}
    return scn.replace(changes)


def with_attack_tables(scn: Scenario, reach: Reach, tables: list[dict]) -> Scenario:
    """`scn` whose attacks are exactly the reach's channels carrying `tables` (its own
    attacks are replaced: the attacker's signals are the only false data)."""
    attacks = []
    for channel, table in zip(reach.channels, tables, strict=True):
        entry: dict[str, Any] = {"transmitter": channel.transmitter, "field": channel.field}
        if channel.receiver is not None:
            entry["receiver"] = channel.receiver
        entry["signal"] = table
        attacks.append(entry)
    return scn.replace({"attacks": attacks})


@dataclasses.dataclass(frozen=True)
class SignalMaker:
    """z -> the attack signals; hashable by value, so that compiled programs that take it as a
    static argument are shared by problems that differ only in their objective."""

    basis: Basis
    reach: Reach
    budget: Budget

    def __call__(self, z: Array) -> tuple[Signal, ...]:
        return self.basis.signals(z, self.reach, self.budget)


@dataclasses.dataclass(frozen=True)
class Loss:
    """-sense x objective, what the optimiser minimises; hashable by value (a static argument
    of the sampled loop's compiled gradient)."""

    objective: Objective
    stealth: Stealth | None = None  # the detector's statistic kept below its threshold

    def __call__(self, trace: Trace) -> Array:
        loss = -self.objective.sense * self.objective(trace)
        if self.stealth is not None:
            assert trace.statistic is not None  # the scenario runs the detector
            loss = loss + self.stealth.penalty(trace.statistic)
        return loss


@dataclasses.dataclass(frozen=True, eq=False)
class AttackProblem:
    original: Scenario  # the scenario as given (resolved), its own attacks
    base: Scenario  # resolved, its attacks the reach's channels (placeholder signals)
    built: BuiltScenario
    reach: Reach
    budget: Budget
    basis: Basis
    objective: Objective
    rollout: Rollout | SampledRollout  # differentiated settings (checkpoints)
    forward: Rollout | SampledRollout  # the scenario's own settings
    stealth: Stealth | None = None  # an attack no alarm of the scenario's [detector] sees

    @classmethod
    def create(
        cls,
        scn: Scenario,
        reach: Reach,
        budget: Budget,
        basis: Basis,
        objective_fn: Callable[[BuiltScenario], Objective],
        gradient: GradientOptions,
        stealthy: bool = False,
    ) -> AttackProblem:
        basis.check(budget)
        z0 = np.zeros((len(reach.channels), basis.n_params(reach)))
        signals = basis.signals(jnp.asarray(z0), reach, budget)
        original = scn.resolved()
        base = with_attack_tables(original, reach, [basis.table(s) for s in signals])
        built = build(base)
        host = sorted({type(g.plant).__name__ for g in built.loop.plants
                       if type(g.plant).stepping == "host"})  # fmt: skip
        if host:  # the gradient runs through JAX; a host body is stepped outside it
            raise AttackError(
                f"{scn.name}: the attack synthesis differentiates the closed loop, and "
                f"{', '.join(host)} is stepped on the host, outside JAX (no gradient): "
                "synthesize on the analytic body (--set plant.kind=torque) and replay the "
                "written attack.toml on this scenario with phalanx run"
            )
        objective = objective_fn(built)
        custom = objective.name == "custom"
        crash = objective.name == "min_distance"
        if crash and built.loop.safety is None:
            raise AttackError(
                f"{scn.name}: objective min_distance needs the robots' clearances: give the "
                "scenario [[obstacles]], a robot radius or [safety] (docs/safety.md)"
            )
        engine = SampledRollout if built.hardware is not None else Rollout
        rollout = engine(built, reach, gradient, full_trace=custom, clearance=crash)
        forward = engine(built, reach, None, full_trace=custom, clearance=crash)
        stealth = None
        if stealthy:
            assert built.hardware is not None and built.hardware.detection is not None
            assert base.detector is not None
            threshold = float(built.hardware.detection.detector.threshold)
            stealth = Stealth(base.detector.kind, threshold)
        return cls(original, base, built, reach, budget, basis, objective, rollout, forward,
                   stealth)  # fmt: skip

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.reach.channels), self.basis.n_params(self.reach)

    @property
    def make_signals(self) -> SignalMaker:
        return SignalMaker(self.basis, self.reach, self.budget)

    def signals(self, z: Array | np.ndarray) -> tuple[Signal, ...]:
        return self.make_signals(jnp.asarray(z))

    def scenario(self, z: np.ndarray, description: str | None = None) -> Scenario:
        """The complete scenario of the attack z (what attack.toml holds)."""
        tables = [self.basis.table(s) for s in self.signals(z)]
        scn = with_attack_tables(self.base, self.reach, tables)
        if description is not None:
            scn = scn.replace({"description": description})
        return scn

    def loss_and_grad(self, z: Array) -> tuple[Array, Array, RunStatus, Trace]:
        """(-sense x objective: what the optimiser minimises, its gradient in z, how the run
        ended, the trace)."""
        loss = Loss(self.objective, self.stealth)
        return self.rollout.value_and_grad(jnp.asarray(z), self.make_signals, loss)

    def evaluate_signals(self, signals: tuple[Signal, ...]) -> tuple[float, RunStatus, Trace]:
        """The objective of any signals on the reach's channels (forward only)."""
        trace, status = self.forward(signals)
        return float(self.objective(trace)), status, trace

    def scenario_of_tables(self, tables: list[dict]) -> Scenario:
        """The base scenario with these signal tables on the reach's channels."""
        return with_attack_tables(self.base, self.reach, tables)

    def replay(self, scn: Scenario) -> tuple[float | None, xr.Dataset, str | None]:
        """The objective of a complete scenario, simulated as `phalanx run` does: (value, its
        Dataset, the failure if the run stopped early (value None then))."""
        from .._errors import SimulationError
        from .._simulation import simulate

        try:
            ds = simulate(scn)
        except SimulationError as exc:
            return None, exc.dataset, str(exc)
        return float(self.objective(trace_of_dataset(ds))), ds, None

    def fingerprint(self, options: dict) -> str:
        """A hash of everything that defines the problem (a resume must match it)."""
        payload = json.dumps(
            {
                "scenario": self.base.to_toml(),
                "reach": dataclasses.asdict(self.reach),
                "budget": {
                    **dataclasses.asdict(self.budget),
                    "amplitude": dict(self.budget.amplitude),
                },
                "basis": [self.basis.name, dataclasses.asdict(self.basis)],
                "objective": {
                    k: v for k, v in dataclasses.asdict(self.objective).items() if k != "fn"
                },
                "options": options,
                **({} if self.rollout.horizon is None else {"horizon": self.rollout.horizon}),
            },
            sort_keys=True,
            default=str,
        )
        return hashlib.sha256(payload.encode()).hexdigest()[:16]


def check_custom(objective: Objective) -> None:
    if objective.name == "custom" and objective.fn is None:
        raise AttackError("objective: a custom objective needs a function")
