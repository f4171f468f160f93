"""What the attacker wants: one number from a run's formation errors, computed by the same
function on the differentiable rollout (attack/_rollout.py) and on a result Dataset, so that
`phalanx run attack.toml` reproduces the synthesis' value.

Every objective is a function of a `Trace` over its window [t0, t1] (samples t0 <= t <= t1, as
`phalanx metrics` selects them), for one follower or the fleet, with a sense (the attacker
maximises an error, minimises an exit time):

- `rms_e1`, `rms_e2`: sqrt(mean e^2) per follower; the fleet's is the mean over followers
  (paper-mc's "fleet RMS").
- `ise_e1`, `ise_e2`: int e^2 dt (trapezoid), summed over the followers.
- `max_e1`, `max_e2`: a smooth max of |e|, the power mean (mean |e|^p)^(1/p) over samples (and
  followers): at most the max, and tending to it as p grows (p = 16 by default).
- `exit_time`: when |e1| first leaves the band b, relaxed for gradients into the expected
  first exit of a discrete hazard: p_k = sigmoid((|e1_k| - b) / s), survival S_k =
  prod_{j<k} (1 - p_j), T = sum_k t_k p_k S_k + t1 S_K; the hard first-exit time is reported
  next to it. A formation that never leaves gives t1.
- `min_distance`: a crash. The least clearance (gap minus radii, docs/safety.md) of the
  follower (or of every follower) to any robot or obstacle over the window, which the attacker
  minimises; relaxed for gradients into the soft minimum -s log mean exp(-c / s) over samples
  (and followers), s = `softness` [m]: at least the hard minimum, at most s log(n) above it,
  and tending to it as s -> 0 (`Objective.hard_min_distance` gives the hard one).
- a function of your own: `objective=fn` (fn(trace) -> scalar, maximised; jax-traceable).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import xarray as xr
from jax import Array

from .._errors import AttackError

OBJECTIVES = ("rms_e1", "rms_e2", "ise_e1", "ise_e2", "max_e1", "max_e2", "exit_time",
              "min_distance")  # fmt: skip


class Trace(NamedTuple):
    """What an objective sees of a run: samples (T,), errors (T, F) in follower-slot order."""

    time: Array
    e1: Array
    e2: Array
    tau: Array  # (T, F, 2)
    attack: Array  # (T, F, 3) the false data received, fields (theta, v, omega)
    statistic: Array | None = None  # (T, F) the on-board detector's statistic, if one runs
    clearance: Array | None = None  # (T, F) each follower's least clearance to a robot or an
    # obstacle [m] (safety/), for `min_distance`


def trace_of_dataset(ds: xr.Dataset) -> Trace:
    """The Trace of a result Dataset (followers in robot order, as the engine's slots)."""
    f = ds.sel(robot=ds.robot[ds.leader >= 0])
    return Trace(
        jnp.asarray(ds.time.values),
        jnp.asarray(f.e1.transpose("time", "robot").values),
        jnp.asarray(f.e2.transpose("time", "robot").values),
        jnp.asarray(f.tau.transpose("time", "robot", "wheel").values),
        jnp.asarray(
            np.stack([f[f"attack_{n}"].transpose("time", "robot").values for n in _VARS], -1)
        ),
        None
        if "detector_statistic" not in ds
        else jnp.asarray(f.detector_statistic.transpose("time", "robot").values),
        None if "clearance_robots" not in ds else jnp.asarray(_least_clearance(f)),
    )


def _least_clearance(f: xr.Dataset) -> np.ndarray:
    gap = f.clearance_robots.transpose("time", "robot").values
    if "clearance_obstacles" in f:
        gap = np.fmin(gap, f.clearance_obstacles.transpose("time", "robot").values)
    return gap


def least_clearance(record) -> Array:
    """(F,) each follower's least clearance in an engine Record (safety/)."""
    gap = record.safety.clearance
    return jnp.minimum(gap.robots, gap.obstacles)


_VARS = ("theta", "v", "w")  # the result's attack_* variables, in network._attacks.FIELDS order


@dataclasses.dataclass(frozen=True)
class Objective:
    name: str  # one of OBJECTIVES, or "custom"
    t_start: float
    t_end: float
    follower: int | None = None  # a follower's slot; None: the fleet
    follower_id: int | None = None  # its robot id (for text)
    power: float = 16.0  # the smooth max's p
    band: float = 0.05  # exit_time: the band on |e1| [m]
    softness: float = 0.005  # exit_time: the sigmoid's width s [m]
    fn: Callable[[Trace], Array] | None = None

    @property
    def sense(self) -> float:
        """+1: the attacker maximises it; -1: minimises it (an exit time)."""
        return -1.0 if self.name in ("exit_time", "min_distance") else 1.0

    @property
    def unit(self) -> str:
        return {
            "rms_e1": "m",
            "rms_e2": "rad",
            "ise_e1": "m^2 s",
            "ise_e2": "rad^2 s",
            "max_e1": "m",
            "max_e2": "rad",
            "exit_time": "s",
            "min_distance": "m",
        }.get(self.name, "")

    def describe(self) -> str:
        who = "fleet" if self.follower is None else f"follower {self.follower_id}"
        extra = f", band {self.band:g} m" if self.name == "exit_time" else ""
        return f"{self.name} ({who}, t in [{self.t_start:g}, {self.t_end:g}] s{extra})"

    def __call__(self, trace: Trace) -> Array:
        if self.fn is not None:
            return jnp.asarray(self.fn(trace))
        t = trace.time
        inside = (t >= self.t_start) & (t <= self.t_end)
        idx = np.nonzero(np.asarray(inside))[0]
        pick = (lambda a: a[idx]) if self.follower is None else (lambda a: a[idx, self.follower])
        tw = t[idx]
        if self.name == "min_distance":
            if trace.clearance is None:
                raise AttackError("objective min_distance: the run records no clearances")
            c = pick(trace.clearance)
            return -self.softness * jax.nn.logsumexp(-c / self.softness, b=1.0 / c.size)
        quantity = self.name[-2:] if self.name != "exit_time" else "e1"
        e = pick(trace.e1 if quantity == "e1" else trace.e2)
        e = e[:, None] if e.ndim == 1 else e
        if self.name.startswith("rms"):
            return jnp.mean(jnp.sqrt(jnp.mean(e * e, axis=0)))
        if self.name.startswith("ise"):
            dt = jnp.diff(tw)[:, None]
            return jnp.sum(0.5 * dt * (e[1:] ** 2 + e[:-1] ** 2))
        if self.name.startswith("max"):
            return jnp.mean(jnp.abs(e) ** self.power) ** (1.0 / self.power)
        return soft_exit_time(tw, jnp.max(jnp.abs(e), axis=1), self.band, self.softness)

    def hard_min_distance(self, trace: Trace) -> float:
        """min_distance: the least clearance in the window (the objective is its soft form)."""
        t = np.asarray(trace.time)
        inside = (t >= self.t_start) & (t <= self.t_end)
        assert trace.clearance is not None  # min_distance runs record clearances
        c = np.asarray(trace.clearance)[inside]
        return float(c.min() if self.follower is None else c[:, self.follower].min())

    def hard_exit_time(self, trace: Trace) -> float:
        """exit_time: the first sample in the window at which |e1| > band (t_end if none)."""
        t = np.asarray(trace.time)
        inside = (t >= self.t_start) & (t <= self.t_end)
        e = np.abs(np.asarray(trace.e1)[inside])
        e = e.max(axis=1) if self.follower is None else e[:, self.follower]
        out = np.nonzero(e > self.band)[0]
        return float(t[inside][out[0]]) if len(out) else float(self.t_end)


def soft_exit_time(t: Array, e: Array, band: float, softness: float) -> Array:
    """The expected first exit time under hazards p_k = sigmoid((e_k - band) / softness)."""
    p = jax.nn.sigmoid((e - band) / softness)
    survive = jnp.concatenate([jnp.ones(1), jnp.cumprod(1.0 - p)])
    return jnp.sum(t * p * survive[:-1]) + t[-1] * survive[-1]


def make_objective(
    spec: str | Callable[[Trace], Array],
    t_start: float,
    t_end: float,
    follower_slot: int | None = None,
    follower_id: int | None = None,
    **options,
) -> Objective:
    if callable(spec):
        return Objective("custom", t_start, t_end, follower_slot, follower_id, fn=spec)
    if spec not in OBJECTIVES:
        import difflib

        close = difflib.get_close_matches(str(spec), OBJECTIVES, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise AttackError(f"objective: unknown {spec!r}{hint}; one of {', '.join(OBJECTIVES)}")
    for key, value in options.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise AttackError(f"objective: {key} = {value!r} must be a positive number")
    return Objective(spec, t_start, t_end, follower_slot, follower_id, **options)
