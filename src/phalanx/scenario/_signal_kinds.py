"""phalanx's own signal kinds: the keys of each (every kind also has the window `start`, `end`
of scenario/_kinds.SignalTable), how its engine signal (phalanx/_signals.py) is built, and their
registration (phalanx/_registry.py), where a user's own kinds join them.

`random` is drawn when a scenario is resolved (scenario/_load.resolve) and becomes the
equivalent `multisine`, so it is never built itself.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, model_validator

from .. import _registry
from .._signals import (
    Constant,
    CubicBSpline,
    MultiSine,
    Pulses,
    PulseTrain,
    Ramp,
    Signal,
    Sinusoid,
)
from ._kinds import SignalTable
from ._types import (
    Angle,
    AngularFrequency,
    Bound,
    Duration,
    Finite,
    Frequency,
    Instant,
    Rate,
)


class ConstantSignal(SignalTable):
    kind: Literal["constant"]
    value: Finite


class StepSignal(SignalTable):
    """value from `start` on (until `end`, if given): a constant with a mandatory finite start."""

    kind: Literal["step"]
    value: Finite
    start: Instant


class RampSignal(SignalTable):
    """slope (t - start) from `start` on (until `end`, if given)."""

    kind: Literal["ramp"]
    slope: Finite
    start: Instant


class _Periodic(SignalTable):
    amplitude: Finite
    frequency: Annotated[Frequency | None, Field(description="[Hz]")] = None
    angular_frequency: Annotated[AngularFrequency | None, Field(description="[rad/s]")] = None
    phase: Angle = 0.0
    offset: Finite = 0.0

    @model_validator(mode="after")
    def _one_frequency(self):
        if (self.frequency is None) == (self.angular_frequency is None):
            raise ValueError("give exactly one of frequency [Hz] or angular_frequency [rad/s]")
        return self

    @property
    def hz(self) -> float:
        if self.frequency is not None:
            return self.frequency
        assert self.angular_frequency is not None  # _one_frequency: exactly one is given
        return self.angular_frequency / (2.0 * math.pi)


class SineSignal(_Periodic):
    """offset + amplitude sin(2 pi f t + phase)."""

    kind: Literal["sine"]


class CosineSignal(_Periodic):
    """offset + amplitude cos(2 pi f t + phase)."""

    kind: Literal["cosine"]


class PulseSignal(SignalTable):
    """Rectangular pulses values[k] on [times[k], times[k] + width)."""

    kind: Literal["pulses"]
    times: list[Instant]
    values: list[Finite]
    width: Duration = 0.1

    @model_validator(mode="after")
    def _same_length(self):
        if len(self.times) != len(self.values):
            raise ValueError(
                f"times ({len(self.times)}) and values ({len(self.values)}) differ in length"
            )
        return self


class PulseTrainSignal(SignalTable):
    """amplitude on [start + k period, start + k period + width), k = 0, 1, ..., until `end`."""

    kind: Literal["pulse_train"]
    amplitude: Finite
    period: Duration
    width: Duration
    start: Instant = 0.0

    @model_validator(mode="after")
    def _shorter_than_period(self):
        if not self.width < self.period:
            raise ValueError(f"width ({self.width}) must be shorter than period ({self.period})")
        return self


class MultiSineSignal(SignalTable):
    """sum_k amplitudes[k] sin(2 pi frequencies[k] t + phases[k]); what `random` resolves to."""

    kind: Literal["multisine"]
    amplitudes: Annotated[list[Finite], Field(min_length=1)]
    frequencies: Annotated[list[Frequency], Field(min_length=1, description="[Hz]")]
    phases: Annotated[list[Angle], Field(min_length=1)]

    @model_validator(mode="after")
    def _same_length(self):
        n = {len(self.amplitudes), len(self.frequencies), len(self.phases)}
        if len(n) != 1:
            raise ValueError(
                f"amplitudes ({len(self.amplitudes)}), frequencies ({len(self.frequencies)}) "
                f"and phases ({len(self.phases)}) differ in length"
            )
        return self


class RandomSignal(SignalTable):
    """Bounded, band-limited noise: `components` sinusoids of random frequency (<= cutoff [Hz]),
    phase and amplitude with sum of |amplitudes| = bound, so |a(t)| <= bound. Drawn from sim.seed
    and the signal's key path by `resolve`, which replaces it with the equivalent `multisine`."""

    kind: Literal["random"]
    bound: Bound
    cutoff: Annotated[Rate, Field(description="[Hz]")]
    components: Annotated[int, Field(gt=0, le=1000)] = 8


class SplineSignal(SignalTable):
    """A uniform cubic B-spline through `values` with knots every `knot_spacing` seconds from
    `start`, optionally squashed to gain * bound * tanh(s / bound); what `phalanx attack`
    writes (phalanx/_signals.CubicBSpline). n values cover [start, start + (n - 3) spacing];
    `end` defaults to that and may not lie beyond it."""

    kind: Literal["spline"]
    knot_spacing: Annotated[Duration, Field(description="[s]")]
    values: Annotated[list[Finite], Field(min_length=4)]
    start: Instant
    bound: Bound | None = None
    gain: Annotated[Finite, Field(ge=0.0, le=1.0)] = 1.0

    @model_validator(mode="after")
    def _covered(self):
        covered = self.covered_until
        if math.isfinite(self.end) and self.end > covered + 1e-12 * max(1.0, abs(covered)):
            raise ValueError(
                f"end ({self.end}) lies beyond what {len(self.values)} values cover "
                f"({covered} = start + (n - 3) knot_spacing)"
            )
        return self

    @property
    def covered_until(self) -> float:
        return self.start + (len(self.values) - 3) * self.knot_spacing


def _window(spec: SignalTable) -> dict:
    return dict(start=spec.start, end=spec.end)


def build_constant(spec: ConstantSignal | StepSignal, t_final: float) -> Signal:
    return Constant(spec.value, **_window(spec))


def build_ramp(spec: RampSignal, t_final: float) -> Signal:
    return Ramp(spec.slope, **_window(spec))


def build_sinusoid(spec: SineSignal | CosineSignal, t_final: float) -> Signal:
    phase = spec.phase + (math.pi / 2 if spec.kind == "cosine" else 0.0)
    return Sinusoid(spec.amplitude, spec.hz, phase=phase, offset=spec.offset, **_window(spec))


def build_pulses(spec: PulseSignal, t_final: float) -> Signal:
    return Pulses(spec.times, spec.values, spec.width, **_window(spec))


def build_pulse_train(spec: PulseTrainSignal, t_final: float) -> Signal:
    """Identical on [0, t_final]: an endless train is cut one period after the run ends, since
    every pulse edge is a discontinuity the solver is told about."""
    end = min(spec.end, t_final + spec.period)
    return PulseTrain(spec.amplitude, spec.period, spec.width, spec.start, end)


def build_multisine(spec: MultiSineSignal, t_final: float) -> Signal:
    return MultiSine(spec.amplitudes, spec.frequencies, spec.phases, **_window(spec))


def build_spline(spec: SplineSignal, t_final: float) -> Signal:
    bound = math.inf if spec.bound is None else spec.bound
    end = min(spec.end, spec.covered_until)
    return CubicBSpline(
        spec.values, spec.knot_spacing, spec.start, end, bound=bound, gain=spec.gain
    )


def build_random(spec: RandomSignal, t_final: float) -> Signal:
    raise ValueError("a `random` signal must be resolved (drawn) before it is built")


for _kind, _impl, _spec, _build in (
    ("constant", Constant, ConstantSignal, build_constant),
    ("step", Constant, StepSignal, build_constant),
    ("ramp", Ramp, RampSignal, build_ramp),
    ("sine", Sinusoid, SineSignal, build_sinusoid),
    ("cosine", Sinusoid, CosineSignal, build_sinusoid),
    ("pulses", Pulses, PulseSignal, build_pulses),
    ("pulse_train", PulseTrain, PulseTrainSignal, build_pulse_train),
    ("multisine", MultiSine, MultiSineSignal, build_multisine),
    ("spline", CubicBSpline, SplineSignal, build_spline),
    ("random", MultiSine, RandomSignal, build_random),
):
    _registry.signals.register(_kind, _impl, _spec, _build, origin="phalanx")
