"""The baseline controllers (control/baselines/) and their registration as scenario kinds.

Convergence: on paper-sine with attacks = [] and disturbances = [] (the plant is then exactly the
baselines' nominal model), ONE 20 s run with a different controller per follower: robot 1
kinematic, 2 exact-model, 3 sliding-mode, 4 dsc-rbfn (robots 3 and 4 follow 1 and 2, so they
converge only if their leaders do). One compiled program for four kinds keeps this file fast.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import phalanx
from phalanx._registry import controllers as controller_registry
from phalanx.control._base import Measurement
from phalanx.control.baselines._common import lpsi_velocity
from phalanx.control.baselines._exact_model import ExactModelController
from phalanx.io._results import to_dataset
from phalanx.scenario._build import build
from phalanx.scenario._load import ScenarioError, load_scenario
from phalanx.sim._simulate import integrate

CLEAN = ["attacks=[]", "disturbances=[]", "sim.t_final=20"]
MIXED = [
    'robots[1].controller={kind="kinematic"}',
    'robots[2].controller={kind="exact-model"}',
    'robots[3].controller={kind="sliding-mode"}',
    'robots[4].controller={kind="dsc-rbfn"}',
]
KIND_OF = {1: "kinematic", 2: "exact-model", 3: "sliding-mode", 4: "dsc-rbfn"}


@pytest.fixture(scope="module")
def clean_run():
    phalanx.enable_compilation_cache()
    scn = load_scenario("paper-sine", CLEAN + MIXED)
    built = build(scn)
    traj = integrate(built.loop, built.y0, built.t_final, built.sample_rate, built.settings,
                    built.guards)  # fmt: skip
    return scn, to_dataset(built, traj)


def test_every_kind_is_registered():
    own = ("secure", "secure-hardened", "dsc-rbfn", "kinematic", "exact-model", "sliding-mode")
    assert controller_registry.names()[: len(own)] == own  # a test may have registered more


@pytest.mark.slow
def test_mixed_scenario_builds_one_group_per_kind(clean_run):
    scn, _ = clean_run
    assert [scn.controller_for(r).kind for r in (1, 2, 3, 4)] == [KIND_OF[r] for r in (1, 2, 3, 4)]
    assert len(build(scn).loop.controllers) == 4


@pytest.mark.slow
def test_each_controller_converges_without_attack_or_disturbance(clean_run):
    """Measured on this run, max |e| over t in [15, 20] s: kinematic 1e-12, exact-model 8e-12,
    sliding-mode 3e-11 (exponential rates k1 = k2 = 5 1/s and k_v = lam = 20 1/s, nominal model
    exact here), dsc-rbfn 1.8e-4 (its k4 e4 torque loop is slower and the RBFN is still
    learning). Bounds: 1e-6 for the baselines (margin for solver tolerance, rtol 1e-6) and
    2e-3 (10x) for dsc-rbfn."""
    _, ds = clean_run
    assert ds.attrs["status"] == "ok", ds.attrs["failure"]
    late = ds.sel(time=slice(15.0, None))
    bound = {"kinematic": 1e-6, "exact-model": 1e-6, "sliding-mode": 1e-6, "dsc-rbfn": 2e-3}
    for rid, kind in KIND_OF.items():
        for e in ("e1", "e2"):
            worst = float(np.abs(late[e].sel(robot=rid)).max())
            assert worst < bound[kind], (kind, e, worst)
    # the initial errors were large: this is convergence, not a trivial start
    assert float(np.abs(ds.e2.isel(time=0)).sel(robot=[1, 2, 3, 4]).min()) > 0.5


@pytest.mark.slow
def test_baselines_record_no_attack_estimate(clean_run):
    _, ds = clean_run
    for rid in (1, 2, 3):
        assert np.isnan(ds.a_hat_v.sel(robot=rid)).all()
        assert np.isnan(ds.theta_r.sel(robot=rid)).all()
    assert (ds.a_hat_v.sel(robot=4) == 0).all()  # dsc-rbfn: a_hat fixed at 0


def test_lpsi_law_inverts_eq4():
    """With v = v_ref, eq. (4) gives l' = l_d' - k1 e1 and psi' = psi_d' - k2 e2."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        l, phi, theta, d = 2 + rng.random(), rng.uniform(-3, 3), rng.uniform(-3, 3), 0.3
        lead = jnp.array([rng.uniform(-3, 3), rng.uniform(0, 1), rng.uniform(-1, 1)])
        m = Measurement(l=l, phi=phi, theta=theta, velocity=jnp.zeros(2), d=d, l_d=3.0,
                        psi_d=0.7, l_d_dot=0.1, psi_d_dot=-0.2)  # fmt: skip
        e1, e2, (v, w) = lpsi_velocity(m, lead, 5.0, 4.0)
        psi = phi + lead[0] - theta
        l_dot = lead[1] * jnp.cos(psi) - v * jnp.cos(phi) + d * w * jnp.sin(phi)
        psi_dot = lead[2] - (lead[1] * jnp.sin(psi) - v * jnp.sin(phi) - d * w * jnp.cos(phi)) / l
        assert float(l_dot) == pytest.approx(0.1 - 5.0 * float(e1), abs=1e-10)
        assert float(psi_dot) == pytest.approx(-0.2 - 4.0 * float(e2), abs=1e-10)


def test_exact_model_needs_the_oracle():
    m = Measurement(l=3.0, phi=0.1, theta=0.0, velocity=jnp.zeros(2), d=0.3, l_d=3.0,
                    psi_d=0.0, l_d_dot=0.0, psi_d_dot=0.0)  # fmt: skip
    ctrl = build(load_scenario("paper-sine", ['controller={kind="exact-model"}'])).loop
    exact = ctrl.controllers[0].controller
    assert isinstance(exact, ExactModelController)
    with pytest.raises(ValueError, match="oracle"):
        exact._clean(m)


@pytest.mark.parametrize(
    ("override", "path"),
    [
        ('controller={kind="kinematic", k1=-1}', "controller.k1"),
        ('controller={kind="sliding-mode", rho_tau=[1.0]}', "controller.rho_tau"),
        ('controller={kind="sliding-mode", phi_e=0}', "controller.phi_e"),
        ('robots[3].controller={kind="exact-model", k_v=0}', "robots[3].controller.k_v"),
        ('controller={kind="kinematic", nominal={m_b=-3}}', "controller.nominal.m_b"),
        ('controller={kind="kinematic", gamma_v=1}', "controller.gamma_v"),
    ],
)
def test_bad_gains_name_the_key_path(override, path):
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper-sine", [override])
    assert any(p.path == path for p in info.value.problems), info.value.render()
