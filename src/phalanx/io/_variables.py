"""Every variable of a result Dataset, declared once: its name, where the engine's Record holds
it (sim/_closed_loop.py), its dims, units and meaning. `to_dataset` (io/_results.py) is built
from this table, and docs/results.md lists the same variables.

A record field with a trailing axis (pose (x, y, theta), a_hat (v, omega), attack (theta, v,
omega), ...) gives one variable per `column`, or one variable over `wheel` or `channel` where
every entry has the same unit.
Variables of followers only are NaN for the root leader. A variable whose Record field is None
(tau_applied without actuators: the command reaches the wheels as it is) is not written.
"""

from __future__ import annotations

from typing import NamedTuple


class Variable(NamedTuple):
    name: str  # in the Dataset
    source: str  # the Record field, dotted into a nested record ("controller.a_hat")
    column: int | None  # a column of the field's trailing axis, or None: the whole field
    dims: tuple[str, ...]  # after `time`
    units: str  # UDUNITS syntax, one unit per variable (CF): m/s and rad/s never share one
    long_name: str
    followers_only: bool = True
    optional: bool = False  # written only where the run has it (its Record field is not None)


R, W, C = ("robot",), ("robot", "wheel"), ("robot", "channel")

VARIABLES: tuple[Variable, ...] = (
    Variable("x", "pose", 0, R, "m", "x of the axle centre", False),
    Variable("y", "pose", 1, R, "m", "y of the axle centre", False),
    Variable("theta", "pose", 2, R, "rad", "heading", False),
    Variable("v", "velocity", 0, R, "m/s", "linear velocity", False),
    Variable("omega", "velocity", 1, R, "rad/s", "angular velocity", False),
    Variable("l", "l", None, R, "m", "leader-follower distance, eq. (1)"),
    Variable("phi", "phi", None, R, "rad", "bearing angle phi_ij, eq. (1)"),
    Variable("psi", "psi", None, R, "rad", "relative angle psi_ij = phi_ij + theta_i - theta_j"),
    Variable("l_d", "l_d", None, R, "m", "desired distance"),
    Variable("psi_d", "psi_d", None, R, "rad", "desired angle"),
    Variable("e1", "e1", None, R, "m", "distance error l - l_d, eq. (7)"),
    Variable("e2", "e2", None, R, "rad", "angle error psi - psi_d wrapped to (-pi, pi], eq. (8)"),
    Variable("e3", "controller.e3", None, R, "rad", "orientation error theta_r - theta, eq. (9)"),
    Variable("theta_r", "controller.theta_r", None, R, "rad", "reference orientation, eq. (16)"),
    Variable("a_hat_v", "controller.a_hat", 0, R, "m/s",
             "estimate of the bound on the v attack, eq. (18)"),
    Variable("a_hat_w", "controller.a_hat", 1, R, "rad/s",
             "estimate of the bound on the omega attack, eq. (18)"),
    Variable("attack_theta", "attack", 0, R, "rad",
             "false data in the leader heading as received"),
    Variable("attack_v", "attack", 1, R, "m/s", "false data in the leader v as received, eq. (5)"),
    Variable("attack_w", "attack", 2, R, "rad/s",
             "false data in the leader omega as received, eq. (5)"),
    Variable("received_theta", "received", 0, R, "rad", "leader heading as received"),
    Variable("received_v", "received", 1, R, "m/s", "leader v as received, eq. (5)"),
    Variable("received_w", "received", 2, R, "rad/s", "leader omega as received, eq. (5)"),
    Variable("measured_l", "measured", 0, R, "m",
             "l as the follower's sensor measured it at its last sample", optional=True),
    Variable("measured_phi", "measured", 1, R, "rad",
             "phi as the follower's sensor measured it at its last sample", optional=True),
    Variable("measured_theta", "measured", 2, R, "rad",
             "own heading as the follower measured it at its last sample", optional=True),
    Variable("measured_v", "measured", 3, R, "m/s",
             "own v as the follower measured it at its last sample", optional=True),
    Variable("measured_w", "measured", 4, R, "rad/s",
             "own omega as the follower measured it at its last sample", optional=True),
    Variable("packet_age", "link.age", None, R, "s",
             "age of the leader packet the controller last used", optional=True),
    Variable("packets_sent", "link.sent", None, R, "1",
             "packets broadcast on the follower's incoming link so far", optional=True),
    Variable("packets_lost", "link.lost", None, R, "1",
             "packets lost on the follower's incoming link so far (loss or denial of service)",
             optional=True),
    Variable("dos", "link.dos", None, R, "1",
             "1 while a denial-of-service window is open on the incoming link, else 0",
             optional=True),
    Variable("replay", "link.replay", None, R, "1",
             "1 while a replay window is open on the incoming link, else 0", optional=True),
    Variable("attack_sent_theta", "link.attack_sent", 0, R, "rad",
             "false data the attacker puts in the leader heading on the link", optional=True),
    Variable("attack_sent_v", "link.attack_sent", 1, R, "m/s",
             "false data the attacker puts in the leader v on the link, eq. (5)", optional=True),
    Variable("attack_sent_w", "link.attack_sent", 2, R, "rad/s",
             "false data the attacker puts in the leader omega on the link, eq. (5)",
             optional=True),
    Variable("out_of_range", "link.out_of_range", None, R, "1",
             "1 while the follower is beyond its incoming link's range (its packets are lost)",
             optional=True),
    Variable("residual_x", "detection.residual", 0, R, "m",
             "detection residual: x of the innovation of the leader's relative position",
             optional=True),
    Variable("residual_y", "detection.residual", 1, R, "m",
             "detection residual: y of the innovation of the leader's relative position",
             optional=True),
    Variable("residual_theta", "detection.residual", 2, R, "rad",
             "detection residual: received heading change minus received turn rate x period",
             optional=True),
    Variable("nis", "detection.nis", None, R, "1",
             "normalised squared detection residual g_k", optional=True),
    Variable("detector_statistic", "detection.statistic", None, R, "1",
             "the detector's statistic at the follower's last sample", optional=True),
    Variable("alarm", "detection.alarm", None, R, "1",
             "1 where the detector alarmed at the follower's last sample, else 0",
             optional=True),
    Variable("clearance_robots", "safety.clearance.robots", None, R, "m",
             "gap to the nearest other robot: centre distance minus both radii", False, True),
    Variable("nearest_robot", "safety.clearance.nearest_robot", None, R, "1",
             "robot id of the nearest other robot", False, True),
    Variable("clearance_obstacles", "safety.clearance.obstacles", None, R, "m",
             "gap to the nearest obstacle: distance minus the robot's radius", False, True),
    Variable("nearest_obstacle", "safety.clearance.nearest_obstacle", None, R, "1",
             "number of the nearest obstacle (order of [[obstacles]], from 0)", False, True),
    Variable("tau_nominal", "safety.filter.tau_nominal", None, W, "N m",
             "wheel torques the controller commanded, before the safety filter", optional=True),
    Variable("filter_effort", "safety.filter.effort", None, R, "N m",
             "how much the safety filter changed the torques, |tau - tau_nominal|",
             optional=True),
    Variable("barrier", "safety.filter.barrier", None, R, "m2",
             "least barrier value h among the follower's filter rows (>= 0: safe)",
             optional=True),
    Variable("filter_active", "safety.filter.active", None, R, "1",
             "barrier rows holding with equality in the follower's filter", optional=True),
    Variable("filter_infeasible", "safety.filter.infeasible", None, R, "1",
             "1 where no torque satisfied every barrier row, else 0", optional=True),
    Variable("tau", "tau", None, W, "N m", "wheel torques (right, left) commanded, eq. (23)"),
    Variable("tau_applied", "tau_applied", None, W, "N m",
             "wheel torques reaching the wheels after the torque limit and motor lag",
             optional=True),
    Variable("tau_d", "tau_d", None, W, "N m", "disturbance torques, eq. (3)"),
    Variable("alpha_v", "controller.alpha", 0, R, "m/s", "virtual control of v, eq. (15)"),
    Variable("alpha_w", "controller.alpha", 1, R, "rad/s", "virtual control of omega, eq. (15)"),
    Variable("alpha_f_v", "controller.alpha_f", 0, R, "m/s", "DSC-filtered alpha_v, eq. (11)"),
    Variable("alpha_f_w", "controller.alpha_f", 1, R, "rad/s", "DSC-filtered alpha_w, eq. (11)"),
    Variable("e4_v", "controller.e4", 0, R, "m/s", "velocity error v - alpha_f_v, eq. (10)"),
    Variable("e4_w", "controller.e4", 1, R, "rad/s",
             "velocity error omega - alpha_f_w, eq. (10)"),
    # both rows of u = B tau in eq. (23) are torques, so one variable over `channel` keeps a unit
    Variable("rbf_out", "controller.rbf_out", None, C, "N m",
             "RBFN outputs W_1^T Phi, W_2^T Phi, eq. (23)"),
    Variable("W_norm", "controller.W_norm", None, C, "N m",
             "norms of the RBFN weight vectors W_1, W_2 (Phi is dimensionless)"),
)  # fmt: skip


def field_of(record, source: str):
    """The (time, ...) array of `record` at a dotted `source` (None where a part is None: the
    run has no such record)."""
    value = record
    for part in source.split("."):
        if value is None:
            return None
        value = getattr(value, part)
    return value
