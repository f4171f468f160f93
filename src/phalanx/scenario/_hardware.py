"""Scenario tables of a built robot: [sensors], [actuators], [network] (each may be overridden
per robot or per link) and the packet attacks (denial of service, replay). All are off when
left out: the paper's ideal loop, bit for bit. docs/hardware.md explains the models and where
the default numbers come from.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import Discriminator, Field, Tag, model_validator

from ._types import (
    Duration,
    Finite,
    Instant,
    Latency,
    Length,
    NonNegative,
    Probability,
    Rate,
    RobotId,
    Strict,
    TorqueLimit,
)

Counts = Annotated[int, Field(ge=1, le=2**31)]

SENSOR_CHANNELS = ("l", "phi", "theta", "v", "omega")


class ChannelValues(Strict):
    """One number per measured quantity (l [m], phi, theta [rad], v [m/s], omega [rad/s]);
    a key left out keeps the preset's value."""

    l: NonNegative | None = None
    phi: NonNegative | None = None
    theta: NonNegative | None = None
    v: NonNegative | None = None
    omega: NonNegative | None = None


SMALL_ROBOT = {
    # a 2D lidar for (l, phi) (Slamtec RPLIDAR A2M8 datasheet: 1 % range accuracy up to 3 m,
    # taken as 3 sigma at 3 m; 0.5 mm range and 0.45 deg angular resolution), an IMU for theta
    # (Bosch BNO055 datasheet: 1/16 deg heading resolution; 0.3 deg noise), wheel encoders for
    # (v, omega) (ROBOTIS Dynamixel XL430-W250 of the TurtleBot3: 4096 counts per revolution)
    "noise": {"l": 0.01, "phi": 0.002, "theta": 0.005, "v": 0.0, "omega": 0.0},
    "quantum": {"l": 0.0005, "phi": math.radians(0.45), "theta": math.radians(1 / 16),
                "v": 0.0, "omega": 0.0},
    "encoder_counts": 4096,
}  # fmt: skip
IDEAL = {"noise": dict.fromkeys(SENSOR_CHANNELS, 0.0),
         "quantum": dict.fromkeys(SENSOR_CHANNELS, 0.0), "encoder_counts": None}  # fmt: skip
PRESETS: dict[str, dict[str, Any]] = {"ideal": IDEAL, "small-robot": SMALL_ROBOT}


class SensorsSpec(Strict):
    """Noise (standard deviations) and quantisation steps of a follower's measurements, and its
    wheel encoders (counts per revolution; v and omega are then estimated from the counts)."""

    preset: Literal["ideal", "small-robot"] = "ideal"
    noise: ChannelValues = Field(default_factory=ChannelValues)
    quantum: ChannelValues = Field(default_factory=ChannelValues)
    encoder_counts: Counts | None = None

    def values(self, table: str) -> list[float]:
        """The five numbers of `noise` or `quantum`, the preset's where left out."""
        given = getattr(self, table)
        preset = PRESETS[self.preset][table]
        return [
            float(preset[c]) if getattr(given, c) is None else float(getattr(given, c))
            for c in SENSOR_CHANNELS
        ]

    def counts(self) -> int | None:
        if self.encoder_counts is not None:
            return self.encoder_counts
        return PRESETS[self.preset]["encoder_counts"]


class ActuatorsSpec(Strict):
    """Each wheel's torque limit and the motors' first-order lag (left out: none)."""

    torque_limit: TorqueLimit | None = None
    motor_lag: Duration | None = None


class GilbertElliott(Strict):
    """Bursty loss: the long-run `rate` of lost packets, bursts of `burst` packets on average
    (a two-state Markov chain per link, advanced once per packet)."""

    model: Literal["gilbert-elliott"]
    rate: Annotated[Probability, Field(lt=1.0)]
    burst: Annotated[Finite, Field(ge=1.0, le=1e9)]

    def chain(self) -> tuple[float, float, float, float]:
        """(p good -> bad, p bad -> good, loss in good, loss in bad)."""
        r = 1.0 / self.burst
        return self.rate * r / (1.0 - self.rate), r, 0.0, 1.0


class Bernoulli(Strict):
    model: Literal["bernoulli"]
    rate: Probability

    def chain(self) -> tuple[float, float, float, float]:
        return 0.0, 1.0, self.rate, 1.0


def _loss_table(value):
    """`loss = 0.1` is Bernoulli loss at that rate."""
    return {"model": "bernoulli", "rate": value} if isinstance(value, int | float) else value


def _loss_model(value):
    if isinstance(value, dict):
        return value.get("model")
    return getattr(value, "model", None)


LossSpec = Annotated[
    Annotated[Bernoulli, Tag("bernoulli")] | Annotated[GilbertElliott, Tag("gilbert-elliott")],
    Discriminator(_loss_model),
]


class LinkOptions(Strict):
    """A link's packets: broadcast at `message_rate` (None: at the control rate), delayed by
    `delay` plus U(0, `jitter`), lost as `loss` says."""

    delay: Latency | None = None
    jitter: Latency | None = None
    loss: LossSpec | None = None
    message_rate: Rate | None = None
    range: Length | None = None  # [m] a packet sent while the robots are farther apart is lost

    @model_validator(mode="before")
    @classmethod
    def _loss_number(cls, data):
        if isinstance(data, dict) and "loss" in data:
            data = {**data, "loss": _loss_table(data["loss"])}
        return data


class LinkSpec(LinkOptions):
    """[[network.links]]: options of the links of `transmitter` (to `receiver`, or to all its
    followers) that replace the network-wide ones."""

    transmitter: RobotId
    receiver: RobotId | None = None


class NetworkSpec(LinkOptions):
    """[network]: every link's options, unless a [[network.links]] entry names the link."""

    links: list[LinkSpec] = Field(default_factory=list)


class _WindowAttack(Strict):
    transmitter: RobotId
    receiver: RobotId | None = None  # None: every follower of transmitter
    start: Instant
    end: Instant

    @model_validator(mode="after")
    def _window(self):
        if not self.start < self.end:
            raise ValueError(f"start ({self.start}) must be before end ({self.end})")
        return self


class DosAttackSpec(_WindowAttack):
    """Denial of service: every packet sent on the link in [start, end) is lost."""

    kind: Literal["dos"]


class ReplayAttackSpec(_WindowAttack):
    """Replay: in [start, end) each packet is replaced by the leader's packet sent `lag`
    seconds earlier."""

    kind: Literal["replay"]
    lag: Duration
