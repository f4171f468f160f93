"""Slow, independent NumPy/SciPy reference of the closed-loop five-robot formation.

What it is
    A deliberately plain re-implementation of the closed-loop system of the paper
    (Mathematics 2021, 9(18), 2190, sections 2-4): a kinematic leader (robot 0) and four
    torque-driven followers (robots 1..4, information flow 0->1, 0->2, 1->3, 2->4), each follower
    running the adaptive secure DSC/RBFN controller of eqs. (7)-(24) against deception attacks
    on the transmitted leader velocities, eq. (5). All plant and controller states are stacked
    in one flat vector and integrated by ``scipy.integrate.solve_ivp`` (DOP853 by default, tight
    tolerances).

Independence
    Nothing here is imported from, or was derived from, the ``phalanx`` package. The code is
    written straight from the written specification of the system (the paper plus its two
    documented corrections: the Coriolis matrix C(v) carries the factor omega, and zeta_1 uses
    the derivative l_d' rather than l_d). It is written the naive way on purpose: per-robot
    Python loops, the 729 Gaussian RBF activations evaluated directly from an explicit (729, 6)
    centre array with ``np.exp`` of the squared distances, 2x2 systems solved with
    ``np.linalg.solve``. It is meant to be slow and obviously right, so that the fast engine
    can be checked against it.

Discontinuities
    The leader's velocity profile is piecewise (breaks at t = 5, 25, 45 s) and the impulse
    attack is made of rectangular pulses on [20, 20.1), [40, 40.1) and [60, 60.1). The time
    axis is cut at every break inside the simulated span and ``solve_ivp`` is restarted on
    each piece with the state carried over, so the solver never steps over a break. Inside a
    piece the right-hand side selects the branch of every piecewise signal by the piece's
    midpoint (not by the evaluation time), so even the solver's evaluations at the piece's end
    points see one smooth formula. Derived outputs at a sample time t use the signals' plain
    definitions at t (intervals closed on the left: at t = 20 the first pulse is on).

    The right-hand side is also non-smooth, though continuous, wherever some e1_j or e2_j
    crosses zero: the adaptation law (18) contains |e1| and |e2|. A step across such a kink
    loses the method's order (at rtol = 1e-9 this costs about two orders of magnitude of
    accuracy), so by default (``restart_at_kinks=True``, only relevant when compensating) each
    zero is located as a terminal ``solve_ivp`` event and the integration is restarted there
    too. The span up to the kink is integrated a second time with the kink as its end point, so
    the carried-over state is a genuine step end rather than a dense-output interpolant. This
    roughly doubles the cost; ``restart_at_kinks=False`` turns it off.

State layout (flat vector, length 3 + 4 * 1468)
    [x0, y0, theta0] for the leader, then for each follower j = 1..4 the block
    [x, y, theta, v, omega, theta_r, alpha_f1, alpha_f2, a_hat_v, a_hat_w, W_1 (729), W_2 (729)].
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.integrate import solve_ivp

# ----------------------------------------------------------------------------- parameters

# Robot model (identical for every robot).
R = 0.75  # half track [m]
r = 0.15  # wheel radius [m]
c = 0.3  # centre of mass ahead of the axle centre [m]
m_b = 30.0
m_w = 1.0
J_c = 15.625
J_w = 0.005
J_m = 0.0025
d1 = 5.0
d2 = 5.0

m1 = r * (m_b + 2.0 * m_w) / 2.0 + J_w / r
J = m_b * c**2 + 2.0 * m_w * R**2 + J_c + J_m
m2 = r * J / (2.0 * R) + R * J_w / r
M = np.array([[m1, m2], [m1, -m2]])
D = (1.0 / r) * np.array([[d1, R * d1], [d2, -R * d2]])

# Formation.
N_ROBOTS = 5
LEADER_OF = {1: 0, 2: 0, 3: 1, 4: 2}  # follower j -> its leader i
D_SENSOR = 0.3
L_D = 3.0
PSI_D = {1: math.pi / 4, 2: -math.pi / 4, 3: math.pi / 4, 4: -math.pi / 4}
INITIAL_POSES = [
    (0.0, 0.0, math.pi / 4),
    (-3.0, -3.0, math.pi / 2),
    (3.0, -3.0, math.pi / 2),
    (-6.0, -3.0, math.pi / 2),
    (6.0, -3.0, math.pi / 2),
]

# Controller gains.
K1 = K2 = K3 = K4 = 5.0
GAMMA_V = GAMMA_W = GAMMA_1 = GAMMA_2 = 5.0
SIGMA_1 = SIGMA_2 = SIGMA_3 = SIGMA_4 = 0.002
GAMMA_FILTER = np.array([0.01, 0.01])  # diagonal of Gamma
EPS = 0.5
B = 0.5 * np.array([[1.0, 1.0], [1.0, -1.0]])  # only its inverse enters the law (23)
B_INV = np.array([[1.0, 1.0], [1.0, -1.0]])

# RBF network: centres on the lattice {-1, 0, 1}^6, width eta = 2.
RBF_CENTRES = np.array(list(itertools.product([-1.0, 0.0, 1.0], repeat=6)))  # (729, 6)
N_NODES = RBF_CENTRES.shape[0]
RBF_WIDTH = 2.0

# Flat state layout.
LEADER_SIZE = 3
FOLLOWER_SIZE = 3 + 2 + 1 + 2 + 2 + 2 * N_NODES  # 1468
STATE_SIZE = LEADER_SIZE + 4 * FOLLOWER_SIZE

LEADER_BREAKS = (5.0, 25.0, 45.0)
IMPULSE_BREAKS = (20.0, 20.1, 40.0, 40.1, 60.0, 60.1)
ATTACKS = ("sine", "impulse", "none")


# ----------------------------------------------------------------------------- signals


def leader_velocity(t: float, branch_t: float | None = None) -> tuple[float, float]:
    """Prescribed (v0, omega0) of robot 0; the branch is chosen by ``branch_t`` (default t)."""
    if branch_t is None:
        branch_t = t
    if branch_t < 5.0:
        v0 = 0.25 * (1.0 - math.cos(math.pi * t / 5.0))
    else:
        v0 = 0.5
    if 25.0 <= branch_t < 45.0:
        w0 = 0.2 * math.cos(2.0 * math.pi * t / 20.0)
    else:
        w0 = 0.0
    return v0, w0


def attack_signal(attack: str, t: float, branch_t: float | None = None) -> tuple[float, float]:
    """Injected (a_v, a_w) of eq. (5); the pulse is chosen by ``branch_t`` (default t)."""
    if branch_t is None:
        branch_t = t
    if attack == "sine":
        return math.sin(math.pi * t / 5.0), math.cos(math.pi * t / 5.0)
    if attack == "impulse":
        if 20.0 <= branch_t < 20.1:
            return 0.5, 0.0
        if 40.0 <= branch_t < 40.1:
            return 1.0, 0.5
        if 60.0 <= branch_t < 60.1:
            return -1.0, -0.5
        return 0.0, 0.0
    if attack == "none":
        return 0.0, 0.0
    raise ValueError(f"unknown attack {attack!r}; expected one of {ATTACKS}")


def disturbance(t: float) -> np.ndarray:
    """tau_d(t), the same on every follower."""
    return np.array([0.7 * math.cos(1.5 * t), 1.2 * math.sin(0.5 * t)])


def wrap_angle(a: float) -> float:
    """Wrap an angle into (-pi, pi]."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


# ----------------------------------------------------------------------------- state access


def follower_offset(j: int) -> int:
    """Index of the first entry of follower j's block in the flat state."""
    return LEADER_SIZE + (j - 1) * FOLLOWER_SIZE


def unpack_follower(y: np.ndarray, j: int) -> dict:
    """Named views of follower j's block of the flat state."""
    o = follower_offset(j)
    return {
        "x": y[o],
        "y": y[o + 1],
        "theta": y[o + 2],
        "v": y[o + 3],
        "omega": y[o + 4],
        "theta_r": y[o + 5],
        "alpha_f": y[o + 6 : o + 8],
        "a_hat_v": y[o + 8],
        "a_hat_w": y[o + 9],
        "W1": y[o + 10 : o + 10 + N_NODES],
        "W2": y[o + 10 + N_NODES : o + 10 + 2 * N_NODES],
    }


def robot_pose_and_velocity(
    y: np.ndarray, n: int, t: float, branch_t: float
) -> tuple[float, float, float, float, float]:
    """(x, y, theta, v, omega) of robot n; robot 0's velocity is its prescribed profile."""
    if n == 0:
        v0, w0 = leader_velocity(t, branch_t)
        return y[0], y[1], y[2], v0, w0
    f = unpack_follower(y, n)
    return f["x"], f["y"], f["theta"], f["v"], f["omega"]


# ----------------------------------------------------------------------------- closed loop


def pair_geometry(xi, yi, thi, xj, yj, thj) -> tuple[float, float, float]:
    """(l, phi, psi) of eq. (1) for leader i and follower j (psi = phi + theta_i - theta_j)."""
    dx = xi - xj - D_SENSOR * math.cos(thj)
    dy = yi - yj - D_SENSOR * math.sin(thj)
    l = math.sqrt(dx * dx + dy * dy)
    phi = thj - math.atan2(dy, dx)
    psi = phi + thi - thj
    return l, phi, psi


def rbf_activations(X: np.ndarray) -> np.ndarray:
    """Phi_l = exp(-|X - xi_l|^2 / eta) for the 729 lattice centres (naive evaluation)."""
    diff = X[None, :] - RBF_CENTRES
    return np.exp(-np.sum(diff * diff, axis=1) / RBF_WIDTH)


def virtual_control(
    l: float,
    phi: float,
    psi: float,
    e1: float,
    e2: float,
    ahv: float,
    ahw: float,
    vbar: float,
    wbar: float,
) -> np.ndarray:
    """alpha = (alpha_1, alpha_2) of eq. (15) with zeta_1, zeta_2 (l_d' = psi_d' = 0)."""
    ld_dot = 0.0
    psid_dot = 0.0
    zeta1 = K1 * e1 + ahv * math.tanh(ahv * e1 / EPS) - ld_dot + vbar * math.cos(psi)
    zeta2 = (
        K2 * e2
        + wbar
        - vbar * math.sin(psi) / l
        - psid_dot
        + (ahv / l) * math.tanh(ahv * e2 / (EPS * l))
        + ahw * math.tanh(ahw * e2 / EPS)
    )
    alpha1 = zeta1 * math.cos(phi) - l * zeta2 * math.sin(phi)
    alpha2 = -(zeta1 / D_SENSOR) * math.sin(phi) - (l / D_SENSOR) * zeta2 * math.cos(phi)
    return np.array([alpha1, alpha2])


def follower_terms(
    t: float, y: np.ndarray, j: int, attack: str, compensate: bool, branch_t: float
) -> dict:
    """Every controller/plant quantity of follower j at (t, y), plus its state derivative."""
    i = LEADER_OF[j]
    xi, yi, thi, vi, wi = robot_pose_and_velocity(y, i, t, branch_t)
    a_v, a_w = attack_signal(attack, t, branch_t)
    vbar = vi + a_v
    wbar = wi + a_w

    f = unpack_follower(y, j)
    xj, yj, thj, vj, wj = f["x"], f["y"], f["theta"], f["v"], f["omega"]
    ahv, ahw = f["a_hat_v"], f["a_hat_w"]
    alpha_f = f["alpha_f"]

    l, phi, psi = pair_geometry(xi, yi, thi, xj, yj, thj)
    e1 = l - L_D
    e2 = wrap_angle(psi - PSI_D[j])
    e3 = f["theta_r"] - thj

    alpha = virtual_control(l, phi, psi, e1, e2, ahv, ahw, vbar, wbar)
    theta_r_dot = alpha[1] - K3 * e3
    if compensate:
        ahv_dot = GAMMA_V * (abs(e1) + abs(e2) / l) - GAMMA_V * SIGMA_1 * ahv
        ahw_dot = GAMMA_W * abs(e2) - GAMMA_W * SIGMA_2 * ahw
    else:
        ahv_dot = 0.0
        ahw_dot = 0.0
    alpha_f_dot = (alpha - alpha_f) / GAMMA_FILTER

    vel = np.array([vj, wj])
    w_f = alpha_f - alpha
    e4 = vel - alpha_f
    X = np.array([vj, wj, w_f[0], w_f[1], e4[0], e4[1]])
    Phi = rbf_activations(X)
    rbf_out = np.array([f["W1"] @ Phi, f["W2"] @ Phi])
    Lam = np.array(
        [
            -e1 * math.cos(phi) + (e2 / l) * math.sin(phi),
            D_SENSOR * e1 * math.sin(phi) + (D_SENSOR / l) * e2 * math.cos(phi) - e3,
        ]
    )
    tau = -B_INV @ (rbf_out + K4 * e4 + Lam)

    C = (r * m_b * c * wj / (2.0 * R)) * np.array([[1.0, -R], [-1.0, -R]])
    vel_dot = np.linalg.solve(M, tau - C @ vel - D @ vel - disturbance(t))
    W1_dot = GAMMA_1 * Phi * e4[0] - GAMMA_1 * SIGMA_3 * f["W1"]
    W2_dot = GAMMA_2 * Phi * e4[1] - GAMMA_2 * SIGMA_4 * f["W2"]

    deriv = np.concatenate(
        [
            [vj * math.cos(thj), vj * math.sin(thj), wj],
            vel_dot,
            [theta_r_dot],
            alpha_f_dot,
            [ahv_dot, ahw_dot],
            W1_dot,
            W2_dot,
        ]
    )
    return {
        "l": l, "phi": phi, "psi": psi, "e1": e1, "e2": e2, "e3": e3,
        "alpha": alpha, "alpha_f": alpha_f.copy(), "w_f": w_f, "e4": e4,
        "rbf_out": rbf_out, "tau": tau, "a_hat_v": ahv, "a_hat_w": ahw,
        "theta_r": f["theta_r"], "deriv": deriv,
    }  # fmt: skip


def rhs(t: float, y: np.ndarray, attack: str, compensate: bool, branch_t: float) -> np.ndarray:
    """Time derivative of the flat closed-loop state."""
    dy = np.empty_like(y)
    v0, w0 = leader_velocity(t, branch_t)
    dy[0] = v0 * math.cos(y[2])
    dy[1] = v0 * math.sin(y[2])
    dy[2] = w0
    for j in range(1, N_ROBOTS):
        o = follower_offset(j)
        dy[o : o + FOLLOWER_SIZE] = follower_terms(t, y, j, attack, compensate, branch_t)["deriv"]
    return dy


def initial_state(attack: str = "sine") -> np.ndarray:
    """Initial flat state: paper poses, followers at rest, theta_r = theta, alpha_f = alpha(0)."""
    y = np.zeros(STATE_SIZE)
    y[0:3] = INITIAL_POSES[0]
    for j in range(1, N_ROBOTS):
        o = follower_offset(j)
        y[o : o + 3] = INITIAL_POSES[j]
        y[o + 5] = INITIAL_POSES[j][2]  # theta_r(0) = theta_j(0); v, omega, a_hat, W stay 0
    # alpha(0) depends only on poses, velocities and a_hat (all set above), not on alpha_f.
    for j in range(1, N_ROBOTS):
        o = follower_offset(j)
        y[o + 6 : o + 8] = follower_terms(0.0, y, j, attack, True, 0.0)["alpha"]
    return y


def break_times(attack: str, t_end: float) -> list[float]:
    """Discontinuity times of the leader profile / attack strictly inside (0, t_end)."""
    times = set(LEADER_BREAKS)
    if attack == "impulse":
        times.update(IMPULSE_BREAKS)
    return sorted(tb for tb in times if 0.0 < tb < t_end)


def kink_functions() -> list:
    """g(t, y) = e1_j and e2_j, j = 1..4: where the adaptation law (18) has |.| kinks."""

    def make(j: int, which: int):
        def g(t: float, y: np.ndarray, *_args) -> float:
            i = LEADER_OF[j]
            f = unpack_follower(y, j)
            xi, yi, thi = (y[0], y[1], y[2]) if i == 0 else _pose(y, i)
            l, _, psi = pair_geometry(xi, yi, thi, f["x"], f["y"], f["theta"])
            return l - L_D if which == 1 else wrap_angle(psi - PSI_D[j])

        return g

    return [make(j, which) for j in range(1, N_ROBOTS) for which in (1, 2)]


def _pose(y: np.ndarray, n: int) -> tuple[float, float, float]:
    """(x, y, theta) of follower n."""
    o = follower_offset(n)
    return y[o], y[o + 1], y[o + 2]


def integrate_states(
    t_eval: np.ndarray,
    attack: str = "sine",
    compensate: bool = True,
    rtol: float = 1e-9,
    atol: float = 1e-11,
    method: str = "DOP853",
    *,
    restart_at_kinks: bool = True,
) -> tuple[np.ndarray, dict[str, int]]:
    """Flat states at ``t_eval`` (shape (T, STATE_SIZE)) and integration statistics.

    The integration starts at t = 0 from `initial_state` and ``solve_ivp`` is restarted at
    every discontinuity of the leader profile / attack. With ``restart_at_kinks`` (and
    ``compensate``) it is also restarted at every zero of e1_j and e2_j, because the
    adaptation law (18) has a kink there (|e1|, |e2|) and a step across it loses the order of
    the method. Each kink is located as a terminal event; the span up to it is then integrated
    again with t_bound at the kink, so that the state carried over is a genuine step end
    rather than a dense-output interpolant (whose error would otherwise set the accuracy).
    Statistics: "nfev" (RHS calls over all ``solve_ivp`` calls), "n_solves", "n_kinks".
    """
    if attack not in ATTACKS:
        raise ValueError(f"unknown attack {attack!r}; expected one of {ATTACKS}")
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.ndim != 1 or t_eval.size == 0 or t_eval[0] < 0.0 or np.any(np.diff(t_eval) <= 0):
        raise ValueError("t_eval must be a non-empty, strictly increasing array with t >= 0")
    t_end = float(t_eval[-1])
    stats = {"nfev": 0, "n_solves": 0, "n_kinks": 0}

    def solve(t0, t1, y0, t_req, branch_t, events):
        sol = solve_ivp(
            rhs,
            (t0, t1),
            y0,
            method=method,
            t_eval=t_req,
            args=(attack, compensate, branch_t),
            events=events or None,
            rtol=rtol,
            atol=atol,
        )
        if sol.status == -1:
            raise RuntimeError(f"solve_ivp failed on [{t0}, {t1}]: {sol.message}")
        stats["nfev"] += sol.nfev
        stats["n_solves"] += 1
        return sol

    states = np.empty((t_eval.size, STATE_SIZE))
    y = initial_state(attack)
    if t_end == 0.0:
        states[0] = y
        return states, stats

    events = kink_functions() if (restart_at_kinks and compensate) else []
    for g in events:
        g.terminal = True
    # Each kink function only watches for a crossing away from the side it is on, so that a
    # restart at a located zero does not find that same zero again.
    side = [math.copysign(1.0, g(0.0, y)) for g in events]

    edges = [0.0, *break_times(attack, t_end), t_end]
    for a, b in itertools.pairwise(edges):
        branch_t = 0.5 * (a + b)  # selects the branch of every piecewise signal on [a, b]
        t_cur = a
        while True:
            # Samples owned by [t_cur, b); the last piece also owns t_end itself.
            own = (t_eval >= t_cur) & ((t_eval <= b) if b == t_end else (t_eval < b))
            idx = np.flatnonzero(own)
            # Ask also for t = b, to carry the state over to the next piece.
            t_req = t_eval[idx] if idx.size and t_eval[idx[-1]] == b else np.append(t_eval[idx], b)
            for g, s in zip(events, side, strict=True):
                g.direction = -s
            sol = solve(t_cur, b, y, t_req, branch_t, events)
            if sol.status == 0:  # reached b without meeting a kink
                states[idx] = sol.y.T[: idx.size]
                y = sol.y[:, -1].copy()
                break
            (m,) = [k for k, te in enumerate(sol.t_events) if te.size]
            t_kink = float(sol.t_events[m][-1])
            idx = idx[t_eval[idx] < t_kink]
            sol = solve(t_cur, t_kink, y, np.append(t_eval[idx], t_kink), branch_t, [])
            states[idx] = sol.y.T[: idx.size]
            y = sol.y[:, -1].copy()
            side[m] = -side[m]
            stats["n_kinks"] += 1
            t_cur = t_kink
    return states, stats


def simulate_reference(
    t_eval: np.ndarray,
    attack: str = "sine",
    compensate: bool = True,
    rtol: float = 1e-9,
    atol: float = 1e-11,
    method: str = "DOP853",
    *,
    restart_at_kinks: bool = True,
) -> dict[str, np.ndarray]:
    """Simulate the closed loop and return its signals sampled at ``t_eval``.

    Keys (T = len(t_eval)): "time" (T,); "x", "y", "theta", "v", "omega" (T, 5) for robots
    0..4 (robot 0's v, omega are its prescribed profile); for followers 1..4 (column j - 1):
    "l", "psi", "e1", "e2", "e3", "a_hat_v", "a_hat_w" (T, 4) and "tau" (right, left),
    "rbf_out" (W_1.Phi, W_2.Phi), "alpha_f", "e4" (T, 4, 2). Extra keys: "phi", "theta_r"
    (T, 4), "alpha", "w_f" (T, 4, 2). ``compensate=False`` freezes a_hat at 0.

    "psi" is phi + theta_i - theta_j as computed (not wrapped; phi uses atan2's principal
    value); "e2" is wrap(psi - psi_d) into (-pi, pi]. ``restart_at_kinks``: see
    `integrate_states`.
    """
    t_eval = np.asarray(t_eval, dtype=float)
    states, _ = integrate_states(
        t_eval, attack, compensate, rtol, atol, method, restart_at_kinks=restart_at_kinks
    )
    T = t_eval.size
    out: dict[str, np.ndarray] = {"time": t_eval.copy()}
    for key in ("x", "y", "theta", "v", "omega"):
        out[key] = np.empty((T, N_ROBOTS))
    for key in ("l", "phi", "psi", "e1", "e2", "e3", "a_hat_v", "a_hat_w", "theta_r"):
        out[key] = np.empty((T, 4))
    for key in ("tau", "rbf_out", "alpha_f", "e4", "alpha", "w_f"):
        out[key] = np.empty((T, 4, 2))
    for k, t in enumerate(t_eval):
        y = states[k]
        for n in range(N_ROBOTS):
            xn, yn, thn, vn, wn = robot_pose_and_velocity(y, n, t, t)
            out["x"][k, n], out["y"][k, n], out["theta"][k, n] = xn, yn, thn
            out["v"][k, n], out["omega"][k, n] = vn, wn
        for j in range(1, N_ROBOTS):
            terms = follower_terms(t, y, j, attack, compensate, t)
            for key in ("l", "phi", "psi", "e1", "e2", "e3", "a_hat_v", "a_hat_w", "theta_r"):
                out[key][k, j - 1] = terms[key]
            for key in ("tau", "rbf_out", "alpha_f", "e4", "alpha", "w_f"):
                out[key][k, j - 1] = terms[key]
    return out
