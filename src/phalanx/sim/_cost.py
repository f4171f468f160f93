"""What a run will cost, known before it starts, and what this machine cannot do.

A scenario can be valid key by key and still ask for the impossible: `t_final = 1e9` s at
100 Hz is 1e11 output samples (115 TiB for paper-sine's result), a pulse train with a 1 us
period over 80 s is 1.6e8 integration chunks (each one call of the compiled program), a 1 ns
filter time makes every explicit method take at least 2e10 steps. `estimate` computes, from
counts the builder knows without integrating, the output samples, the chunks, the memory of the
result and of the solver, and the fewest steps the run's time scales allow; `problems` says which of
them this machine cannot afford, with the key that asks for it.

Every number is a float (1e308 samples is a number, not an OverflowError) and every count is an
upper bound of what the run allocates and a lower bound of the steps it takes, so a refusal is
never wrong about a run that would have fitted, and an admitted run never allocates more than
`peak_bytes`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

BYTES_PER_FLOAT = 8  # the result is float64
# Peak memory of a run over its recorded floats (the chunks' pieces, their concatenation, the
# Dataset, the NetCDF encoder's buffers, the metrics of `phalanx run`), on top of the
# process's own (JAX, the compiled program: about 1 GiB). Measured with paper-sine 80 s at
# 2000 Hz (docs/scenario-format.md, "What a run may cost"): simulate + save 2.45x the Dataset,
# `phalanx run` 3.6x (the recorded floats are ~0.9x the Dataset); 5 keeps a margin.
RESULT_MULTIPLE = 5.0
PROCESS_BYTES = 1 << 30
MAX_CHUNKS = 100_000  # each chunk is a host round trip of ~1-10 ms besides its steps
MAX_STEPS = 100_000_000  # 1e8 steps of the paper's 5 robots: hours
# The longest step an explicit method can take on a mode of time constant tau is about
# factor * tau (the stability interval on the negative real axis: RK4 2.785, Euler/Heun 2,
# Dormand-Prince/Tsitouras 5(4) about 3.3-3.5, DOP853 about 6), rounded up here so that the
# steps derived from it are a lower bound.
STABILITY = {"tsit5": 4.0, "dopri5": 4.0, "dopri8": 7.0, "rk4": 2.8, "heun": 2.0, "euler": 2.0}
FIXED_STEP = ("rk4", "heun", "euler")


@dataclass(frozen=True)
class TimeScale:
    """A fastest dynamic of the run: no step longer than `longest_step` seconds resolves it,
    over `span` seconds of the run; `key` is the scenario key that sets it."""

    key: str
    longest_step: float
    span: float
    what: str  # e.g. "filter time constant 1e-09 s"


@dataclass(frozen=True)
class Demand:
    """What a run asks for, in counts the builder knows before integrating."""

    t_final: float
    sample_rate: float
    n_robots: int
    n_followers: int
    state_floats: int  # the closed loop's state vector
    solver: str
    dt: float
    max_steps: int  # per chunk
    segment: float  # chunk length without discontinuities [s]
    # (key, number of discontinuities inside (0, t_final)) of every signal or reference
    jumps: Sequence[tuple[str, float]] = ()
    time_scales: Sequence[TimeScale] = ()
    longest_chunk: float | None = None  # [s], if the chunk plan is known (else `segment`)


@dataclass(frozen=True)
class RunCost:
    """The estimate: counts (floats, never overflowing) and bytes."""

    samples: float  # output samples (time points)
    floats_per_sample: int  # recorded floats per sample, time included
    chunks: float  # integration chunks (upper bound)
    chunk_samples: float  # samples of the largest chunk (the compiled program's output buffer)
    min_steps: float  # steps the run takes at least
    min_steps_key: str  # what sets min_steps
    chunk_steps: float  # steps the longest chunk takes at least
    working_bytes: float  # the solver's buffers during one chunk
    notes: tuple[str, ...] = field(default=())

    @property
    def result_bytes(self) -> float:
        return self.samples * self.floats_per_sample * BYTES_PER_FLOAT

    @property
    def peak_bytes(self) -> float:
        """What the run needs at most besides the process's own memory."""
        return RESULT_MULTIPLE * self.result_bytes + self.working_bytes


def record_floats(n_robots: int, n_followers: int) -> int:
    """Floats of one output sample, the time included: the Record of sim/_closed_loop.py,
    pose (3) and velocity (2) per robot; per follower l, phi, psi, l_d, psi_d, e1, e2, tau (2),
    tau_d (2), attack (3), received (3) and the controller's 16 signals (control/_base.py).
    tests/sim/test_cost.py checks it against the traced record."""
    return 1 + 5 * n_robots + 33 * n_followers


def estimate(d: Demand) -> RunCost:
    """The cost of the run `d` (see the module docstring for what is a bound of what)."""
    samples = _floor(d.t_final * d.sample_rate) + 2.0  # the grid plus t_final
    segments = _ceil(d.t_final / d.segment)
    chunks = segments + sum(n for _, n in d.jumps)
    chunk_samples = min(samples, _ceil(d.segment * d.sample_rate) + 1.0)
    longest = min(d.longest_chunk if d.longest_chunk is not None else d.segment, d.t_final)
    floats = record_floats(d.n_robots, d.n_followers)
    if d.solver in FIXED_STEP:
        min_steps, key = max(d.t_final / d.dt, chunks), "sim.dt"
        chunk_steps = longest / d.dt
    else:
        min_steps, key, chunk_steps = chunks, "sim.t_final", 1.0
        for scale in d.time_scales:
            steps = scale.span / scale.longest_step
            if steps > min_steps:
                min_steps, key = steps, scale.key
            chunk_steps = max(chunk_steps, min(longest, scale.span) / scale.longest_step)
    # the compiled program's buffers: the chunk's record (solver buffer, host copy), the state
    # and its Runge-Kutta stages (at most 13, DOP853)
    working = (2 * chunk_samples * floats + 16 * d.state_floats) * BYTES_PER_FLOAT
    return RunCost(
        samples=float(samples),
        floats_per_sample=floats,
        chunks=float(chunks),
        chunk_samples=float(chunk_samples),
        min_steps=float(min_steps),
        min_steps_key=key,
        chunk_steps=float(chunk_steps),
        working_bytes=float(working),
    )


def _floor(x: float) -> float:
    return float(math.floor(x)) if math.isfinite(x) else x


def _ceil(x: float) -> float:
    return float(math.ceil(x)) if math.isfinite(x) else x


def machine_memory() -> int:
    """This machine's memory for one process [bytes]: the physical memory, or the cgroup's
    limit where a container sets a lower one."""
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # not a POSIX system that reports it
        total = 1 << 60
    for limit_file in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(limit_file) as f:  # closed at once (no ResourceWarning)
                text = f.read().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, int(text))
    return int(total)


def problems(
    d: Demand, cost: RunCost | None = None, memory: float | None = None
) -> list[tuple[str, str]]:
    """(key, message) for each limit of this machine the run `d` exceeds: memory (the result
    and the solver against `memory`, default this machine's), integration chunks (MAX_CHUNKS),
    steps (MAX_STEPS), and steps of one chunk against sim.max_steps (a sure failure)."""
    cost = estimate(d) if cost is None else cost
    memory = float(machine_memory() if memory is None else memory)
    out: list[tuple[str, str]] = []
    room = memory - PROCESS_BYTES
    if cost.working_bytes > room:
        out.append(
            (
                "sim.sample_rate",
                f"{d.sample_rate:g} Hz puts {cost.chunk_samples:.3g} output samples in one "
                f"integration chunk of {d.segment:g} s ({size(cost.working_bytes)} for the "
                f"solver's buffers); this machine has {size(memory)}: lower sim.sample_rate",
            )
        )
    elif cost.peak_bytes > room:
        per_sample = RESULT_MULTIPLE * cost.floats_per_sample * BYTES_PER_FLOAT
        fit = max(room - cost.working_bytes, 0.0) / per_sample
        long_run = math.log(d.t_final / 80.0) >= math.log(d.sample_rate / 100.0)
        key, value = ("sim.t_final", f"{d.t_final:g} s") if long_run else (
            "sim.sample_rate", f"{d.sample_rate:g} Hz")  # fmt: skip
        other = (
            f"at sim.sample_rate = {d.sample_rate:g} Hz"
            if long_run
            else f"over sim.t_final = {d.t_final:g} s"
        )
        out.append(
            (
                key,
                f"{value} {other} needs {cost.samples:.3g} output samples "
                f"({size(cost.result_bytes)} for the result, {size(cost.peak_bytes)} while the "
                f"run makes and writes it); at most {fit:.3g} samples fit in this machine's "
                f"{size(memory)}: shorten sim.t_final or lower sim.sample_rate",
            )
        )
    if cost.chunks > MAX_CHUNKS:
        key, count = max(d.jumps, key=lambda j: j[1], default=("sim.t_final", 0.0))
        if count < cost.chunks / 2:
            key = "sim.t_final"
            why = f"{d.t_final:g} s is {cost.chunks:.3g} integration chunks of {d.segment:g} s"
        else:
            why = (
                f"makes {count:.3g} discontinuities (each a boundary of the integration) over "
                f"sim.t_final = {d.t_final:g} s: {cost.chunks:.3g} integration chunks"
            )
        out.append((key, f"{why}; at most {MAX_CHUNKS:g} are run (each is a call of the "
                         "compiled program): shorten the run or space the edges out"))  # fmt: skip
    if cost.min_steps > MAX_STEPS:
        why = f"{_steps_reason(d, cost)} needs at least {cost.min_steps:.3g} solver steps"
        out.append((cost.min_steps_key, f"{why}; at most {MAX_STEPS:g} are run (hours of "
                    "computing): shorten sim.t_final or slow the dynamics down"))  # fmt: skip
    elif cost.chunk_steps > d.max_steps:
        out.append((cost.min_steps_key if d.solver in FIXED_STEP else "sim.max_steps",
                    f"{_steps_reason(d, cost)} needs at least {cost.chunk_steps:.3g} steps in "
                    f"one integration chunk, above sim.max_steps = {d.max_steps}: the run would "
                    "fail there"))  # fmt: skip
    return out


def _steps_reason(d: Demand, cost: RunCost) -> str:
    if d.solver in FIXED_STEP:
        return f"the fixed-step solver {d.solver!r} with sim.dt = {d.dt:g} s"
    scale = next((s for s in d.time_scales if s.key == cost.min_steps_key), None)
    if scale is None or cost.chunk_steps <= 1.0:
        return f"sim.t_final = {d.t_final:g} s"
    return f"{scale.what} with the explicit solver {d.solver!r}"


def size(n_bytes: float) -> str:
    """Bytes for a reader: 745 GiB, 2.4 TiB, 1e+291 TiB."""
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n_bytes >= scale:
            value = n_bytes / scale
            return f"{value:.3g} {unit}" if value < 1e4 else f"{value:.2g} {unit}"
    return f"{n_bytes:.0f} bytes"
