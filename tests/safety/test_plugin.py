"""Another safety filter kind, registered and named in a scenario: the seam."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pydantic
import pytest

import phalanx as px
from phalanx.safety import Filtered

from .test_filter import scenario


class HalfOptions(pydantic.BaseModel):
    share: float = 0.5


class HalfFilter(px.SafetyFilter):
    """Scales every filtered follower's torque: not safe, but easy to check."""

    share: float = 0.5

    def __call__(self, scene, tau_nominal):
        keep = jnp.asarray(scene.filtered)[:, None]
        n = tau_nominal.shape[0]
        tau = jnp.where(keep, self.share * tau_nominal, tau_nominal)
        return Filtered(tau, jnp.full(n, jnp.inf), jnp.zeros(n), jnp.zeros(n))


def test_a_registered_filter_kind_runs_between_controller_and_body():
    if "test-half" not in px.safety_filter_kinds():
        px.register_safety_filter("test-half", HalfFilter, HalfOptions)
    scn = scenario({"sim.t_final": 1.0, "safety": {"kind": "test-half", "share": 0.25,
                                                   "robots": [2]}})  # fmt: skip
    ds = px.simulate(scn)
    tau, nominal = ds.tau.sel(robot=2).values[1:], ds.tau_nominal.sel(robot=2).values[1:]
    assert np.allclose(tau, 0.25 * nominal)
    assert np.array_equal(ds.tau.sel(robot=1).values, ds.tau_nominal.sel(robot=1).values)
    with pytest.raises(px.PluginError, match="already registered"):
        px.register_safety_filter("test-half", HalfFilter, HalfOptions)
