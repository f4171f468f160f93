"""phalanx's own controller kinds: the options a scenario gives each (the `[controller]` keys),
how one follower's engine controller is built from them, and their registration
(phalanx/_registry.py), where a user's own kinds join them.

Followers whose built controllers have the same structure (class, static fields, leaf shapes) are
stacked into one controller and evaluated together under vmap (scenario/_build.py).
"""

from __future__ import annotations

from typing import Annotated, Literal, cast

import numpy as np
from jax import Array
from pydantic import Field, model_validator

from .. import _registry
from ..control import _adaptation as adapt
from ..control._base import FollowerController
from ..control._rbf import CentreBasis, LatticeBasis
from ..control._secure import SecureController, SecureGains
from ..control.baselines._common import NominalModel
from ..control.baselines._exact_model import ExactModelController
from ..control.baselines._kinematic import KinematicController, KinematicGains
from ..control.baselines._sliding_mode import SlidingModeController, SlidingModeGains
from ..robots._dynamics import PAPER_ROBOT, RobotParams
from ._kinds import ControllerTable, KindTable
from ._types import (
    Damping,
    Duration,
    DurationOrZero,
    Finite,
    Fraction,
    Gain,
    GainOrZero,
    Inertia,
    InertiaOrZero,
    Length,
    LengthOrZero,
    Mass,
    Speed,
    Strict,
)


def leaf(value) -> Array:
    """An option value as an engine leaf: a float64 array (stacked over followers later).

    A numpy array, typed as the jax Array the engine's eqx.Module fields declare: they hold it
    as it is until jit turns it into one."""
    return cast(Array, np.asarray(value, dtype=np.float64))


SECURE_GAINS = ("k1", "k2", "k3", "k4", "gamma_v", "gamma_w", "gamma_1", "gamma_2",
                "sigma_1", "sigma_2", "sigma_3", "sigma_4", "eps")  # fmt: skip


class RBFSpec(Strict):
    """RBFN layout: centres on the lattice levels^6 (the paper: {-1, 0, 1}^6), or an explicit
    list of 6-D centres (`centres`, which then replaces the lattice); width eta."""

    levels: list[Finite] = Field(default_factory=lambda: [-1.0, 0.0, 1.0], min_length=1)
    centres: list[Annotated[list[Finite], Field(min_length=6, max_length=6)]] | None = Field(
        default=None, min_length=1
    )
    width: Gain = 2.0

    def build(self) -> LatticeBasis | CentreBasis:
        if self.centres:
            return CentreBasis(centres_=leaf(self.centres), width=leaf(self.width))
        return LatticeBasis(levels=leaf(self.levels), width=leaf(self.width), dim=6)


Pair = Annotated[list[Duration], Field(min_length=2, max_length=2)]
GainPair = Annotated[list[Gain], Field(min_length=2, max_length=2)]

PRIOR_LAWS = ("sigma-prior", "e-mod", "projection")  # the laws that need `prior_bound`


class SecureSpec(ControllerTable):
    """The paper's secure controller, eqs. (7)-(24); defaults are the gains of Section 4.

    The attack compensation's variants (docs/hardening.md) are off by default:
    `adaptation` (the law of a_hat: the paper's "sigma", or "sigma-prior", "e-mod",
    "projection" with `prior_bound` [a_v, a_w] and `projection_tolerance`, "dead-zone" with
    `dead_zone` [delta_v m, delta_w rad]), `robust` (the paper's "tanh" or "capped-slope",
    whose slope stays below `slope_max` [1/s]) and `compensation_filter` (a low-pass time
    constant [s] on the compensation terms; 0 = none)."""

    kind: Literal["secure"] = "secure"
    k1: Gain = 5.0
    k2: Gain = 5.0
    k3: Gain = 5.0
    k4: Gain = 5.0
    gamma_v: Gain = 5.0
    gamma_w: Gain = 5.0
    gamma_1: Gain = 5.0
    gamma_2: Gain = 5.0
    sigma_1: Gain = 0.002
    sigma_2: Gain = 0.002
    sigma_3: Gain = 0.002
    sigma_4: Gain = 0.002
    filter_time: Pair = Field(default_factory=lambda: [0.01, 0.01])
    eps: Gain = 0.5
    attack_compensation: bool = True
    rbf: RBFSpec = Field(default_factory=RBFSpec)
    adaptation: Literal["sigma", "sigma-prior", "e-mod", "projection", "dead-zone"] = "sigma"
    prior_bound: GainPair | None = None
    projection_tolerance: Fraction = 0.2
    dead_zone: GainPair = Field(default_factory=lambda: [0.01, 0.01])
    robust: Literal["tanh", "capped-slope"] = "tanh"
    slope_max: Gain = 50.0
    compensation_filter: DurationOrZero = 0.0

    @property
    def compensates(self) -> bool:
        return self.attack_compensation

    @model_validator(mode="after")
    def _law_has_its_prior(self):
        if self.adaptation in PRIOR_LAWS and self.prior_bound is None:
            raise ValueError(
                f"adaptation = {self.adaptation!r} needs prior_bound = [a_v, a_w], the attack "
                "bound you assume on the leader's v [m/s] and omega [rad/s]"
            )
        return self

    def adaptation_law(self) -> adapt.AdaptationLaw:
        if self.adaptation in PRIOR_LAWS:
            assert self.prior_bound is not None  # _law_has_its_prior
            prior = leaf(self.prior_bound)
        match self.adaptation:
            case "sigma-prior":
                return adapt.SigmaToPrior(prior)
            case "e-mod":
                return adapt.EModification(prior)
            case "projection":
                return adapt.Projection(prior, leaf(self.projection_tolerance))
            case "dead-zone":
                return adapt.DeadZone(leaf(self.dead_zone))
        return adapt.SigmaModification()

    def robust_term(self) -> adapt.RobustTerm:
        if self.robust == "capped-slope":
            return adapt.CappedSlope(leaf(self.slope_max))
        return adapt.PaperTanh()


def build_secure(spec: SecureSpec) -> FollowerController:
    gains = SecureGains(
        **{k: leaf(getattr(spec, k)) for k in SECURE_GAINS}, filter_time=leaf(spec.filter_time)
    )
    filtered = spec.compensation_filter > 0 and spec.compensates
    return SecureController(
        gains,
        spec.rbf.build(),
        attack_compensation=spec.compensates,
        adaptation=spec.adaptation_law(),
        robust=spec.robust_term(),
        compensation_filter=leaf(spec.compensation_filter) if filtered else None,
    )


class SecureHardenedSpec(SecureSpec):
    """The secure controller with the remedies docs/hardening.md recommends (its evaluation:
    docs/findings.md, section 4): a_hat projected onto [0, prior_bound] (Lavretsky-Gibson), a
    robust term whose slope stays below slope_max = 100 1/s (eps = 0.001, so that slope_max
    and not eps sets it), and a torque loop three times as fast (k4 = 15, by the rule of
    docs/hardening.md). Everything else is the paper's. prior_bound defaults to [1.2, 1.2]:
    the paper's attack bound (|sin|, |cos| <= 1) with a 20 % margin, an assumption of the
    designer as sliding-mode's rho is; give the bound of your own attack model."""

    kind: Literal["secure-hardened"] = "secure-hardened"  # type: ignore[assignment]
    k4: Gain = 15.0
    eps: Gain = 0.001
    adaptation: Literal["sigma", "sigma-prior", "e-mod", "projection", "dead-zone"] = "projection"
    prior_bound: GainPair | None = Field(default_factory=lambda: [1.2, 1.2])
    robust: Literal["tanh", "capped-slope"] = "capped-slope"
    slope_max: Gain = 100.0


class DscRbfnSpec(SecureSpec):
    """Baseline: the same DSC + RBFN design without attack compensation (a_hat fixed at 0)."""

    kind: Literal["dsc-rbfn"] = "dsc-rbfn"  # type: ignore[assignment]
    attack_compensation: Literal[False] = False

    @property
    def compensates(self) -> bool:
        return False


class NominalModelSpec(Strict):
    """The model of eq. (3) a baseline computes torque with: the paper's parameter set
    (its reference [30]) by default, whatever the plant's `robot_params` are. SI units."""

    R: Length = PAPER_ROBOT["R"]
    r: Length = PAPER_ROBOT["r"]
    c: LengthOrZero = PAPER_ROBOT["c"]
    m_b: Mass = PAPER_ROBOT["m_b"]
    m_w: Mass = PAPER_ROBOT["m_w"]
    J_c: Inertia = PAPER_ROBOT["J_c"]
    J_w: Inertia = PAPER_ROBOT["J_w"]
    J_m: InertiaOrZero = PAPER_ROBOT["J_m"]
    d1: Damping = PAPER_ROBOT["d1"]
    d2: Damping = PAPER_ROBOT["d2"]

    def build(self) -> NominalModel:
        return NominalModel(RobotParams(**{k: leaf(getattr(self, k)) for k in PAPER_ROBOT}))


class KinematicSpec(ControllerTable):
    """Desai et al. (2001) l-psi kinematic law on received data + nominal computed torque
    (control/baselines/_kinematic.py).

    Defaults: k1 = k2 = 5 1/s, the paper's k1, k2, so the outer loops have the same nominal
    error rate as the secure controller; k_v = 20 1/s, four times faster, so the velocity loop
    is well separated from the formation loop (time-scale separation of the cascade) while
    the torques at the initial transient stay of the order of the secure controller's;
    filter_time = 0.01 s, the paper's Gamma; the commands are saturated at v_max = 2 m/s,
    w_max = 4 rad/s (the secure controller's followers reach 2-4 m/s and 1-7 rad/s in the
    first 2 s of paper-sine; without saturation the l/d = 10 gain of omega_ref diverges)."""

    kind: Literal["kinematic"] = "kinematic"
    k1: Gain = 5.0
    k2: Gain = 5.0
    k_v: Gain = 20.0
    filter_time: Pair = Field(default_factory=lambda: [0.01, 0.01])
    v_max: Speed = 2.0
    w_max: Speed = 4.0
    nominal: NominalModelSpec = Field(default_factory=NominalModelSpec)


def _kinematic_gains(spec: KinematicSpec | ExactModelSpec) -> KinematicGains:
    return KinematicGains(
        **{k: leaf(getattr(spec, k)) for k in ("k1", "k2", "k_v", "v_max", "w_max")},
        filter_time=leaf(spec.filter_time),
    )


def build_kinematic(spec: KinematicSpec) -> FollowerController:
    return KinematicController(_kinematic_gains(spec), spec.nominal.build())


class ExactModelSpec(ControllerTable):
    """The ideal reference: the same outer law on CLEAN leader data and computed torque with
    the TRUE plant and disturbance (control/baselines/_exact_model.py; reads the simulator's
    oracle). Gains as `kinematic`, for a like-for-like comparison."""

    kind: Literal["exact-model"] = "exact-model"
    k1: Gain = 5.0
    k2: Gain = 5.0
    k_v: Gain = 20.0
    filter_time: Pair = Field(default_factory=lambda: [0.01, 0.01])
    v_max: Speed = 2.0
    w_max: Speed = 4.0


def build_exact_model(spec: ExactModelSpec) -> FollowerController:
    return ExactModelController(_kinematic_gains(spec))


SLIDING_GAINS = ("k1", "k2", "rho_v", "rho_w", "phi_e", "lam", "phi_s", "v_max", "w_max")


class SlidingModeSpec(ControllerTable):
    """Robust two-level sliding mode with boundary layers (control/baselines/_sliding_mode.py).

    Defaults: k1 = k2 = 5 1/s (the paper's); rho_v = 1 m/s and rho_w = 1 rad/s, the bounds of
    the paper's attacks (|sin|, |cos| <= 1), i.e. the designer is GIVEN the bound the secure
    controller has to estimate; phi_e = 0.1 (m, rad), so the robust term's slope rho/phi = 10
    1/s is twice k1 and the loop stays far from the 0.01 s filter's bandwidth; lam = 20 1/s as
    the kinematic baseline's k_v; rho_tau = 2 N m per channel, twice the bound of |B tau_d| for
    the paper's disturbance ((0.7 + 1.2)/2 = 0.95 N m); phi_s = 0.05 (m/s, rad/s)."""

    kind: Literal["sliding-mode"] = "sliding-mode"
    k1: Gain = 5.0
    k2: Gain = 5.0
    rho_v: GainOrZero = 1.0
    rho_w: GainOrZero = 1.0
    phi_e: Gain = 0.1
    lam: Gain = 20.0
    rho_tau: Annotated[list[GainOrZero], Field(min_length=2, max_length=2)] = Field(
        default_factory=lambda: [2.0, 2.0]
    )
    phi_s: Gain = 0.05
    filter_time: Pair = Field(default_factory=lambda: [0.01, 0.01])
    v_max: Speed = 2.0
    w_max: Speed = 4.0
    nominal: NominalModelSpec = Field(default_factory=NominalModelSpec)


def build_sliding_mode(spec: SlidingModeSpec) -> FollowerController:
    gains = SlidingModeGains(
        **{k: leaf(getattr(spec, k)) for k in SLIDING_GAINS},
        rho_tau=leaf(spec.rho_tau),
        filter_time=leaf(spec.filter_time),
    )
    return SlidingModeController(gains, spec.nominal.build())


for _kind, _impl, _spec, _build in (
    ("secure", SecureController, SecureSpec, build_secure),
    ("secure-hardened", SecureController, SecureHardenedSpec, build_secure),
    ("dsc-rbfn", SecureController, DscRbfnSpec, build_secure),
    ("kinematic", KinematicController, KinematicSpec, build_kinematic),
    ("exact-model", ExactModelController, ExactModelSpec, build_exact_model),
    ("sliding-mode", SlidingModeController, SlidingModeSpec, build_sliding_mode),
):
    _registry.controllers.register(_kind, _impl, _spec, _build, origin="phalanx")


def merge_table(table_cls: type[KindTable], default, override: dict):
    """A follower's table: `override` merged into `default` (tables merged key by key); an
    override with a different `kind` starts from that kind's defaults instead."""
    kind = override.get("kind", default.kind)
    base = default.model_dump(by_alias=True) if kind == default.kind else {"kind": kind}
    return table_cls.model_validate(_deep_merge(base, override))


def _deep_merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = (
            _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
        )
    return out
