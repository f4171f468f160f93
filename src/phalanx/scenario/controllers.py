"""Controller kinds a scenario can choose per follower: their spec (the scenario keys) and how
a group of followers with the same kind is turned into one stacked engine controller.

To add a controller: write its engine module under phalanx/control/, then here a spec model with
`kind: Literal["name"]`, a `group_key` (what must be equal for followers to be vmapped together)
and a `build(specs)` classmethod; add it to CONTROLLER_SPECS.
"""

from __future__ import annotations

from typing import Annotated, Literal

import jax.numpy as jnp
import numpy as np
from pydantic import Field

from ..control.base import FollowerController
from ..control.rbf import LatticeBasis
from ..control.secure import SecureController, SecureGains
from .types import Finite, Positive, Strict


def stack(values) -> jnp.ndarray:
    return jnp.asarray(np.asarray(values, dtype=np.float64))


SECURE_GAINS = ("k1", "k2", "k3", "k4", "gamma_v", "gamma_w", "gamma_1", "gamma_2",
                "sigma_1", "sigma_2", "sigma_3", "sigma_4", "eps")  # fmt: skip


class RBFSpec(Strict):
    """RBFN layout: centres on the lattice levels^6 (the paper: {-1, 0, 1}^6), width eta."""

    levels: list[Finite] = Field(default_factory=lambda: [-1.0, 0.0, 1.0], min_length=1)
    width: Positive = 2.0


class SecureSpec(Strict):
    """The paper's secure controller, eqs. (7)-(24); defaults are the gains of Section 4."""

    kind: Literal["secure"] = "secure"
    k1: Positive = 5.0
    k2: Positive = 5.0
    k3: Positive = 5.0
    k4: Positive = 5.0
    gamma_v: Positive = 5.0
    gamma_w: Positive = 5.0
    gamma_1: Positive = 5.0
    gamma_2: Positive = 5.0
    sigma_1: Positive = 0.002
    sigma_2: Positive = 0.002
    sigma_3: Positive = 0.002
    sigma_4: Positive = 0.002
    filter_time: Annotated[list[Positive], Field(min_length=2, max_length=2)] = Field(
        default_factory=lambda: [0.01, 0.01]
    )
    eps: Positive = 0.5
    attack_compensation: bool = True
    rbf: RBFSpec = Field(default_factory=RBFSpec)

    def group_key(self) -> tuple:
        return (self.kind, len(self.rbf.levels), self.compensates)

    @property
    def compensates(self) -> bool:
        return self.attack_compensation

    @classmethod
    def build(cls, specs: list[SecureSpec]) -> FollowerController:
        gains = SecureGains(
            **{k: stack([getattr(s, k) for s in specs]) for k in SECURE_GAINS},
            filter_time=stack([s.filter_time for s in specs]),
        )
        basis = LatticeBasis(
            levels=stack([s.rbf.levels for s in specs]),
            width=stack([s.rbf.width for s in specs]),
            dim=6,
        )
        return SecureController(gains, basis, attack_compensation=specs[0].compensates)


class DscRbfnSpec(SecureSpec):
    """Baseline: the same DSC + RBFN design without attack compensation (a_hat fixed at 0)."""

    kind: Literal["dsc-rbfn"] = "dsc-rbfn"  # type: ignore[assignment]
    attack_compensation: Literal[False] = False  # type: ignore[assignment]

    @property
    def compensates(self) -> bool:
        return False


CONTROLLER_SPECS = (SecureSpec, DscRbfnSpec)
CONTROLLER_KINDS = tuple(s.model_fields["kind"].default for s in CONTROLLER_SPECS)
ControllerSpec = Annotated[SecureSpec | DscRbfnSpec, Field(discriminator="kind")]


def merge_controller(default, override: dict):
    """A follower's spec: `override` merged into `default` (tables merged key by key); an
    override with a different `kind` starts from that kind's defaults instead."""
    from pydantic import TypeAdapter

    kind = override.get("kind", default.kind)
    base = default.model_dump() if kind == default.kind else {"kind": kind}
    return TypeAdapter(ControllerSpec).validate_python(_deep_merge(base, override))


def _deep_merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = (
            _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
        )
    return out
