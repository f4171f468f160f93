"""How sensitive is paper-sine to a tiny change, on the continuous loop and on digital loops
(docs/attacks.md, "On the digital loop"; docs/findings.md section 5)?

    python examples/sensitivity_study.py [--rates 100,1000] [--perturbation 1e-9]
                                         [--gradient-horizons 8,20,40]
                                         [--synthesis --budget v=0.3,omega=0.3]

1. Perturbation growth: follower 3's initial x moved by `--perturbation` metres; the largest
   |Δe1| over the followers at several times, for the continuous loop and each control rate.
   A contracting loop forgets the change; a chaotic one amplifies it until it is as large as
   the errors themselves.
2. Gradient growth: the norm of the gradient of the fleet RMS e1 over [0, T] with respect to
   the attack's spline parameters (`phalanx attack`'s default reach, budget and basis, one
   random z), for runs of T seconds on the 100 Hz loop, exact and with a 2 s horizon
   (truncated backpropagation).

3. With --synthesis: `px.synthesize_attack` on the 100 Hz loop (one restart of 15 iterations
   from the same random start, `--budget`), with the exact gradient and with horizons of 2 and
   5 s: the objective per iteration and the replayed value of the attack found.

Prints the tables as markdown (the numbers docs/attacks.md quotes).
"""

from __future__ import annotations

import argparse

import numpy as np

import phalanx as px

TIMES = (1, 5, 10, 20, 30, 40, 60, 80)


def perturbation_growth(rate: float | None, perturbation: float) -> list[float]:
    base = px.load_scenario("paper-sine")
    if rate is not None:
        base = base.replace({"sim.control_rate": rate})
    k = next(i for i, r in enumerate(base.robots) if r.id == 3)
    pose = list(base.robots[k].pose)
    pose[0] += perturbation
    a = px.simulate(base)
    b = px.simulate(base.replace({f"robots[{k}].pose": pose}))
    gap = np.abs(a.e1 - b.e1).max("robot")
    return [float(gap.sel(time=t, method="nearest")) for t in TIMES]


def gradient_norm(t_final: float, horizon: float | None) -> float:
    import jax
    import jax.numpy as jnp

    from phalanx.attack._synthesize import setup_problem

    jax.config.update("jax_enable_x64", True)
    scn = px.load_scenario("paper-sine", set={"sim.control_rate": 100.0, "sim.t_final": t_final})
    problem = setup_problem(scn, objective_window=(0.0, t_final), horizon=horizon)
    z = jnp.asarray(np.random.default_rng(0).normal(0.0, 0.5, problem.shape))
    return float(jnp.linalg.norm(problem.loss_and_grad(z)[1]))


def synthesis_by_horizon(budget: str, iterations: int) -> None:
    scn = px.load_scenario("paper-sine", set={"sim.control_rate": 100.0})
    print(f"\nsynthesis on the 100 Hz loop, budget {budget}, 1 restart x {iterations} "
          "iterations: rms_e1 [m] per iteration ('broke': a guard stopped the run)\n")  # fmt: skip
    print("| gradient | objective per iteration | replayed value of the best |")
    print("|---|---|---|")
    for horizon in (None, 2.0, 5.0):
        found = px.synthesize_attack(scn, budget=budget, iterations=iterations, restarts=1,
                                     horizon=horizon)  # fmt: skip
        values = found.history.objective.values[0]
        broke = found.history.broke_at.values[0]
        done = int(found.history.iterations_done.values[0])
        shown = ", ".join(
            f"broke at {b:.1f} s" if np.isfinite(b) else f"{v:.4f}"
            for v, b in zip(values[:done], broke[:done], strict=True)
        )
        replay = "broke" if found.value is None else f"{found.value:.4f}"
        name = "exact" if horizon is None else f"horizon {horizon:g} s"
        print(f"| {name} | {shown} | {replay} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--rates", default="100,1000", help="control rates [Hz], comma-separated")
    p.add_argument("--perturbation", type=float, default=1e-9, help="[m]")
    p.add_argument("--gradient-horizons", default="8,20,40", help="run lengths T [s]")
    p.add_argument("--synthesis", action="store_true", help="also compare the horizons")
    p.add_argument("--budget", default="v=0.3,omega=0.3")
    p.add_argument("--iterations", type=int, default=15)
    args = p.parse_args()
    rates: list[float | None] = [None] + [float(r) for r in args.rates.split(",") if r]
    print(f"max over followers of |Δe1| [m] after moving follower 3 by {args.perturbation:g} m\n")
    print("| loop | " + " | ".join(f"t = {t} s" for t in TIMES) + " |")
    print("|---|" + "---|" * len(TIMES))
    for rate in rates:
        row = perturbation_growth(rate, args.perturbation)
        name = "continuous" if rate is None else f"{rate:g} Hz"
        print(f"| {name} | " + " | ".join(f"{x:.1e}" for x in row) + " |")
    lengths = [float(t) for t in args.gradient_horizons.split(",") if t]
    print("\nnorm of the gradient of rms_e1 over [0, T] in the spline parameters, 100 Hz loop\n")
    print("| T [s] | exact | horizon 2 s |")
    print("|---|---|---|")
    for t in lengths:
        print(f"| {t:g} | {gradient_norm(t, None):.2e} | {gradient_norm(t, 2.0):.2e} |")
    if args.synthesis:
        synthesis_by_horizon(args.budget, args.iterations)


if __name__ == "__main__":
    main()
