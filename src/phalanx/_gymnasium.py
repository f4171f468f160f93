"""phalanx's environments in Gymnasium's registry: `gym.make("phalanx/Formation-v0",
scenario=...)`. Registered when phalanx is imported after gymnasium, and whenever phalanx.env
is imported; this module imports nothing of phalanx's own, so that registering costs nothing.

(Gymnasium 1.x loads no plug-ins by entry point, so a package's environments are registered
by importing it; `import phalanx` stays cheap when gymnasium is not loaded: the command line.)
"""

from __future__ import annotations

FORMATION_ID = "phalanx/Formation-v0"

# What the registered id makes differently from FormationEnv's own defaults: the spaces that
# learning libraries expect (actions in [-1, 1], finite observation bounds). A keyword given to
# gym.make overrides them. No max_episode_steps: an episode ends (truncated) at the scenario's
# sim.t_final, whose length in steps depends on the scenario; gym.make(...,
# max_episode_steps=n) cuts it shorter with gymnasium's TimeLimit.
FORMATION_KWARGS = {"normalize_actions": True, "bound_observations": True}


def register_envs() -> None:
    """Register phalanx's ids with gymnasium (once: a second call changes nothing)."""
    from gymnasium.envs.registration import register, registry

    if FORMATION_ID not in registry:
        register(
            id=FORMATION_ID,
            entry_point="phalanx.env:FormationEnv",
            max_episode_steps=None,
            kwargs=dict(FORMATION_KWARGS),
        )
