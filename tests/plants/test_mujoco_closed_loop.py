"""The MuJoCo body in the closed loop (docs/mujoco.md, "Closed loop"): paper-sine at 100 Hz on
MuJoCo with a high floor friction against the same sampled run on the torque plant of eqs.
(2)-(3), the analytic reference.

Horizon 30 s, metric window t in [10, 30] s: the paper's window starts at 10 s, after the
start-up transient (the one part of the run in which the wheels slip at friction 5: the paper's
controller asks up to 251.1 N m per wheel there, and friction 5 holds 90 N m); 20 s of window
carry a whole period of the attack (10 s) twice and the first 5 s of the leader's turn.

The fleet check uses the sliding-mode baseline. The paper's own controller at 100 Hz is not a
well-conditioned reference: its follower 3 settles into one of two regimes (80 s RMS e1 0.00727
on MuJoCo, 0.02078 m on the torque plant) depending on details far below any model error. On the
torque plant alone, m_b = 30.003 instead of 30 kg moved the 80 s fleet RMS e1 from 0.01417 to
0.01335 m and m_b = 29.997 to 0.01131 m (docs/findings.md section 7 has the command). And its
adaptive estimates remember the start-up, in which follower 2's wheels slip at friction 5 (its
peak torque: 242.9 N m). Measured here: followers 1 and 4 within 0.2 %, follower 2 21 % above,
follower 3 in the other regime, the fleet 0.81x. So for it the test asserts only that both runs
complete and that the fleet is within a factor of two of the reference."""

from __future__ import annotations

import time
import warnings

import pytest

import phalanx as px
from phalanx.plants._mujoco import MujocoMissing, ensure_mujoco

try:
    ensure_mujoco()
except MujocoMissing:
    pytest.skip("the mujoco extra is not installed", allow_module_level=True)

HORIZON = 30.0  # [s]
WINDOW = "10:30"  # after the start-up
RATE = 100.0  # [Hz]
FRICTION = 5.0  # no slip after the start-up


def rms_e1(controller: str | None, mujoco: bool):
    """Per-follower RMS e1 over WINDOW; a guard stop fails the test (SimulationError)."""
    overrides = [f"sim.t_final={HORIZON}", f"sim.control_rate={RATE}"]
    if controller is not None:
        overrides.append(f'controller={{kind="{controller}"}}')
    if mujoco:
        overrides += ["plant.kind=mujoco", f"plant.friction={FRICTION}"]
    ds = px.simulate(px.load_scenario("paper-sine", overrides))
    assert ds.attrs["status"] != "failed"
    assert float(ds.time[-1]) == pytest.approx(HORIZON)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", px.MetricWarning)
        return px.metrics(ds, window=WINDOW)["rms_e1"]


@pytest.mark.slow
def test_no_slip_body_tracks_like_the_torque_plant():
    """sliding-mode: fleet RMS e1 on MuJoCo within 10 % of the torque plant's."""
    start = time.perf_counter()
    torque = rms_e1("sliding-mode", mujoco=False)
    body = rms_e1("sliding-mode", mujoco=True)
    ratio = body.mean() / torque.mean()
    print(
        f"sliding-mode, {HORIZON:g} s, window {WINDOW}: fleet RMS e1 MuJoCo {body.mean():.5f} m, "
        f"torque plant {torque.mean():.5f} m, ratio {ratio:.4f} "
        f"({time.perf_counter() - start:.1f} s)"
    )
    assert abs(ratio - 1.0) < 0.10
    assert ((body / torque - 1.0).abs() < 0.10).all()  # every follower, not only the mean


@pytest.mark.slow
def test_the_papers_controller_completes_on_the_body():
    """secure (paper-sine as is): both runs complete without a guard stop; the fleet within a
    factor of two (the module docstring says why no closer)."""
    start = time.perf_counter()
    torque = rms_e1(None, mujoco=False)
    body = rms_e1(None, mujoco=True)
    ratio = body.mean() / torque.mean()
    print(
        f"secure, {HORIZON:g} s, window {WINDOW}: fleet RMS e1 MuJoCo {body.mean():.5f} m, "
        f"torque plant {torque.mean():.5f} m, ratio {ratio:.4f}; per follower "
        f"{(body / torque).round(3).to_dict()} ({time.perf_counter() - start:.1f} s)"
    )
    assert 0.5 < ratio < 2.0
