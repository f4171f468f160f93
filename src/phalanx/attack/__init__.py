"""Worst-case deception attacks: the false data, within an attacker's reach and budget, that
does a controller the most damage, found by gradient ascent through the differentiable closed
loop (`phalanx.synthesize_attack`, `phalanx attack`; docs/attacks.md).

    reach (links, fields, window) + budget (amplitude, energy, band)
        --basis--> attack signals of parameters z (cubic B-splines or a Fourier series)
        --rollout (sim/, differentiable)--> trace (e1, e2, tau)
        --objective--> one number; optax ascends it over z from seeded restarts
        --> the found attack as a scenario (kind = "spline" / "multisine"), its history,
            and its comparison with the best sinusoid, random search and the scenario's attack
"""
