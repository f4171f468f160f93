"""Attack synthesis cost on `paper-sine`: one objective + gradient evaluation against one
forward simulation of the same scenario and attack parameterisation (measured as a ratio in
one process, best of `repeats`), the peak memory of the gradient, and optionally the wall time
of a whole synthesis with the default options of `phalanx attack` (--synthesis: the 3 x 30
restarts and iterations alone; --study: with the sinusoid grid, the random search and the
scenario's own attack, as the command runs them).

    python benchmarks/bench_attack.py [--t-final 80] [--controller secure] [--repeats 3]
                                      [--checkpoints 256] [--segment 2] [--synthesis] [--study]
                                      [--control-rate 100] [--gradient-horizon 5]
                                      [--budget v=1.0,omega=1.0]

With --control-rate the scenario runs on its digital loop (the sampled-data engine: the
forward run is `simulate`'s program, the gradient attack/_sampled_rollout.py's); without it,
the continuous engine (attack/_rollout.py).

Run on demand (not part of the tests); numbers go to the README. Peak memory is the process's
maximum resident set (ru_maxrss), so run one configuration per process.
"""

from __future__ import annotations

import argparse
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np

from phalanx._config import set_process_defaults

set_process_defaults()  # the XLA flags and EQX_ON_ERROR of the phalanx command
jax.config.update("jax_enable_x64", True)

import phalanx as px
from phalanx.attack._rollout import GradientOptions
from phalanx.attack._synthesize import OptimiserOptions, optimise, setup_problem


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--t-final", type=float, default=80.0)
    p.add_argument("--control-rate", type=float, default=None, help="[Hz] the digital loop")
    p.add_argument(
        "--gradient-horizon",
        type=float,
        default=None,
        help="[s] truncated backpropagation (default: the exact gradient)",
    )
    p.add_argument("--controller", default="secure")
    p.add_argument("--budget", default="v=1.0,omega=1.0", help="the attack's amplitude bounds")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--checkpoints", type=int, default=GradientOptions.checkpoints)
    p.add_argument("--segment", type=float, default=GradientOptions.segment)
    p.add_argument("--synthesis", action="store_true", help="also time a default synthesis")
    p.add_argument(
        "--study", action="store_true", help="also time the default synthesis with its baselines"
    )
    args = p.parse_args()
    px.enable_compilation_cache()
    changes: dict = {"sim.t_final": args.t_final}
    if args.control_rate is not None:
        changes["sim.control_rate"] = args.control_rate
    scn = px.load_scenario("paper-sine", set=changes)
    gradient = GradientOptions(segment=args.segment, checkpoints=args.checkpoints,
                               horizon=args.gradient_horizon)  # fmt: skip
    problem = setup_problem(scn, controller=args.controller, gradient=gradient, budget=args.budget)
    z = jnp.asarray(np.random.default_rng(0).normal(0.0, 0.5, problem.shape))
    forward = lambda: problem.evaluate_signals(problem.signals(z))[0]  # noqa: E731
    gradient_call = lambda: problem.loss_and_grad(z)[1]  # noqa: E731
    t0 = time.perf_counter()
    forward()
    compile_fwd = time.perf_counter() - t0
    t0 = time.perf_counter()
    gradient_call()
    compile_grad = time.perf_counter() - t0
    t_fwd = best_of(forward, args.repeats)
    t_grad = best_of(gradient_call, args.repeats)
    t_fwd = min(t_fwd, best_of(forward, 1))  # once more after the gradients (noise)
    _, _, status, _ = problem.loss_and_grad(z)
    steps = int(np.sum(np.asarray(status.steps)))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    engine = (f"the {args.control_rate:g} Hz digital loop" if args.control_rate is not None
              else f"the continuous loop (segment {args.segment:g} s, {args.checkpoints} "
                   "checkpoints per chunk)")  # fmt: skip
    print(f"paper-sine {args.t_final:g} s, {args.controller}, budget {args.budget}, "
          f"{problem.shape[0]} channels x "
          f"{problem.shape[1]} parameters, on {engine}; gradient horizon "
          f"{args.gradient_horizon or 'none (exact)'}")  # fmt: skip
    print(f"first call (compile + run): forward {compile_fwd:.1f} s, gradient {compile_grad:.1f} s")
    target = "3x" if args.control_rate is not None else "4x"
    print(f"forward {t_fwd:.2f} s; objective + gradient {t_grad:.2f} s ({steps} steps): "
          f"ratio {t_grad / t_fwd:.2f}x (target <= {target})")  # fmt: skip
    print(f"peak memory (max RSS of this process): {rss:.0f} MB")
    if args.synthesis:
        t0 = time.perf_counter()
        result = optimise(problem, OptimiserOptions())
        print(f"synthesis with the default options (3 restarts x 30 iterations, no baselines): "
              f"{time.perf_counter() - t0:.0f} s, objective {result.value}")  # fmt: skip
    if args.study:
        from phalanx.attack._study import study

        t0 = time.perf_counter()
        (st,) = study(lambda kind: problem, [args.controller], OptimiserOptions())
        print(f"the default study (the 12 x 4 sinusoid grid, 3 x 30 synthesis, "
              f"{st.random.values.size} random draws, the scenario's attack): "
              f"{time.perf_counter() - t0:.0f} s (target <= 300 s for the 100 Hz loop); found "
              f"{st.synthesis.value}, best sinusoid {st.sinusoid.value}, random "
              f"{st.random.value}")  # fmt: skip


if __name__ == "__main__":
    main()
