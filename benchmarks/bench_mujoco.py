"""The MuJoCo body in the closed loop against the torque plant, 80 s `paper-sine` at 100 Hz, in
one process: first call (with compilation), run time (best of `repeats`), their ratio, and
where the MuJoCo run's time goes.

The torque plant's sampled run is one compiled `lax.scan` per 1,024 events (sim/_sampled.py).
The MuJoCo run is the same scan, whose `advance` calls the followers' MuJoCo world back once
per event (sim/_step.py `step_on_host`: the state crosses as one buffer, the world steps on a
thread of its own); the host loop (sim/_host_loop.py, one compiled call per event, then the
world) is timed beside it.

    python benchmarks/bench_mujoco.py [--horizon 80] [--friction 5] [--repeats 3] [--profile]

The breakdown wraps, for one more MuJoCo run, the callback (`step_on_host`, on XLA's thread)
and `MujocoWorld.step` (on the bodies' thread); the rest of the run is the compiled scan
itself and XLA's cost of each callback. `--profile` adds cProfile's top functions by own time.
Run on demand (not part of the tests); numbers go to docs/mujoco.md and the README. Target
(issue 24): MuJoCo at most 3x the torque plant's sampled run.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

from phalanx._config import set_process_defaults

set_process_defaults()  # the XLA flags of the phalanx command

import jax

import phalanx as px
from phalanx._simulation import run_trajectory
from phalanx.plants import _mujoco
from phalanx.sim import _step, integrate_host


def timed(run, repeats: int) -> tuple[float, float, object]:
    """(first call, best of `repeats` later calls, the trajectory)."""
    t0 = time.perf_counter()
    traj = run()
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        traj = run()
        best = min(best, time.perf_counter() - t0)
    return first, best, traj


def host_loop(built):
    with jax.enable_x64(True):
        return integrate_host(built.loop, built.hardware, built.y0, built.t_final,
                              built.sample_rate, built.sampled, built.guards)  # fmt: skip


class Wrapped:
    """Seconds and calls of one function while in use (wrapped in place)."""

    def __init__(self, owner, name: str) -> None:
        self.owner, self.name, self.seconds, self.calls = owner, name, 0.0, 0
        self.original = getattr(owner, name)

    def __enter__(self):
        original = self.original

        def timed_call(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t0
                self.calls += 1

        setattr(self.owner, self.name, timed_call)
        return self

    def __exit__(self, *exc) -> None:
        setattr(self.owner, self.name, self.original)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--horizon", type=float, default=80.0, help="simulated seconds")
    p.add_argument("--rate", type=float, default=100.0, help="control rate [Hz]")
    p.add_argument("--friction", type=float, default=5.0, help="MuJoCo floor friction")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--profile", action="store_true", help="cProfile's top functions too")
    args = p.parse_args()
    base = [f"sim.t_final={args.horizon}", f"sim.control_rate={args.rate}"]
    torque = px.build(px.load_scenario("paper-sine", base))
    body = ["plant.kind=mujoco", f"plant.friction={args.friction}"]
    mujoco = px.build(px.load_scenario("paper-sine", [*base, *body]))
    t_first, t_best, _ = timed(lambda: run_trajectory(torque), args.repeats)
    m_first, m_best, _ = timed(lambda: run_trajectory(mujoco), args.repeats)
    h_first, h_best, _ = timed(lambda: host_loop(mujoco), max(1, args.repeats - 1))
    ratio = m_best / t_best
    print(f"paper-sine, {args.horizon:g} s at {args.rate:g} Hz; MuJoCo friction {args.friction:g}")
    print("| run | first call [s] | run, best [s] | / torque |")
    print("|---|---|---|---|")
    print(f"| torque plant (scan) | {t_first:.2f} | {t_best:.3f} | 1.0x |")
    print(f"| MuJoCo, called back from the scan | {m_first:.2f} | {m_best:.3f} | {ratio:.1f}x |")
    print(f"| MuJoCo, host loop | {h_first:.2f} | {h_best:.3f} | {h_best / t_best:.1f}x |")
    print(
        f"ratio mujoco / torque: {ratio:.1f}x; target <= 3x: {'met' if ratio <= 3 else 'NOT met'}"
    )

    with Wrapped(_step, "step_on_host") as cb, Wrapped(_mujoco.MujocoWorld, "step") as world:
        jax.clear_caches()  # the compiled scan captured the callback: trace it again, wrapped
        run_trajectory(mujoco)
        cb.seconds = world.seconds = cb.calls = world.calls = 0
        t0 = time.perf_counter()
        run_trajectory(mujoco)
        total = time.perf_counter() - t0
    events = cb.calls
    rows = [
        ("MujocoWorld.step (the physics, 10 steps of 1 ms)", world.seconds),
        ("the rest of the callback: decode, thread hand-over, encode", cb.seconds - world.seconds),
        ("the compiled scan and XLA's cost of each callback", total - cb.seconds),
    ]
    print(f"\nbreakdown of one more MuJoCo run: {total:.3f} s, {events} callbacks")
    print("| part | total [s] | share of the run | per event [us] |")
    print("|---|---|---|---|")
    for name, s in rows:
        print(f"| {name} | {s:.3f} | {s / total:.0%} | {s / max(events, 1) * 1e6:.0f} |")
    print(f"the physics alone is {world.seconds / t_best:.1f}x the torque plant's whole run")

    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        run_trajectory(mujoco)
        prof.disable()
        print("\ncProfile, one more MuJoCo run, top 20 by own time:")
        pstats.Stats(prof).sort_stats("tottime").print_stats(20)


if __name__ == "__main__":
    main()
