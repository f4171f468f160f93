"""The ideal reference: perfect model, perfect disturbance knowledge, perfect leader data.

Not realisable (it reads `Measurement.oracle`, which only the simulator can fill; no other
controller may): it shows what the formation errors would be if nothing were unknown and the
network were clean. Outer loop: Desai et al.'s l-psi law (`common.lpsi_velocity`, the form of
eq. 15) on the leader's TRUE transmitted (theta_i, v_i, omega_i) (before the attack of eq. 5):

    e1' = -k1 e1,  e2' = -k2 e2    (exactly, for v = v_ref).

Inner loop: T v_f' + v_f = v_ref and computed torque with the true M, C(v), D and tau_d of
eq. (3),

    tau = M (v_f' + k_v (v_f - v)) + C(v) v + D v + tau_d   =>   (v - v_f)' = -k_v (v - v_f),

the only imperfection being the lag of the reference filter T (the leader's acceleration is not
transmitted, so v_ref' is not available in closed form).
"""

from __future__ import annotations

from jax import Array

from .._base import FollowerController, Measurement
from .._dsc import filter_rate
from ._common import (
    FilteredVelocityState,
    baseline_signals,
    computed_torque,
    filtered_velocity_update,
    lpsi_velocity,
)
from ._kinematic import KinematicGains

ExactModelGains = KinematicGains


class ExactModelController(FollowerController):
    """Computed torque with the true plant and clean leader data (oracle)."""

    gains: KinematicGains

    @staticmethod
    def _clean(m: Measurement) -> Array:
        if m.oracle is None:
            raise ValueError("the exact-model controller needs Measurement.oracle (simulation)")
        return m.oracle.transmitted

    def velocity_command(self, state: FilteredVelocityState) -> Array:
        """v_f, the filtered velocity reference the computed-torque loop tracks."""
        return state.v_f

    def initial_state(self, m: Measurement, received: Array) -> FilteredVelocityState:
        g = self.gains
        return FilteredVelocityState(
            v_f=lpsi_velocity(m, self._clean(m), g.k1, g.k2, v_max=g.v_max, w_max=g.w_max).v_ref
        )

    def sampled_update(self, state, state_dot, period, exact_filters):
        return filtered_velocity_update(
            state, state_dot, self.gains.filter_time, period, exact_filters
        )

    def __call__(self, state: FilteredVelocityState, m: Measurement, received: Array):
        g = self.gains
        e1, e2, v_ref = lpsi_velocity(m, self._clean(m), g.k1, g.k2, v_max=g.v_max, w_max=g.w_max)
        assert m.oracle is not None  # _clean raised otherwise
        v_f_dot = filter_rate(state.v_f, v_ref, g.filter_time)
        accel = v_f_dot + g.k_v * (state.v_f - m.velocity)
        tau = computed_torque(m.oracle.params, m.velocity, accel) + m.oracle.tau_d
        signals = baseline_signals(e1, e2, v_ref, state.v_f, m.velocity)
        return tau, FilteredVelocityState(v_f=v_f_dot), signals
