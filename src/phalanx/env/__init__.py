"""phalanx as reinforcement-learning environments (docs/env.md): the sampled-data engine cut
at the sampling instants of the followers that agents drive.

- `FormationEnv`: one follower, a Gymnasium `Env`; registered as "phalanx/Formation-v0"
  (`gym.make("phalanx/Formation-v0", scenario=...)`), with actions in [-1, 1] and bounded
  observations there.
- `FormationParallelEnv`: every follower an agent, a PettingZoo `ParallelEnv` (PettingZoo is
  the optional extra `phalanx[pettingzoo]`; imported when this name is first used).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._errors import EnvError
from .._gymnasium import FORMATION_ID, register_envs
from ._render import FRAME_SIZE
from ._single import FormationEnv, StepInfo
from ._spaces import DEFAULT_TORQUE_BOUND, OBSERVATION, observation_bounds

if TYPE_CHECKING:
    from ._parallel import FormationParallelEnv, agent_name

__all__ = [
    "DEFAULT_TORQUE_BOUND",
    "FORMATION_ID",
    "FRAME_SIZE",
    "OBSERVATION",
    "EnvError",
    "FormationEnv",
    "FormationParallelEnv",
    "StepInfo",
    "agent_name",
    "observation_bounds",
    "register_envs",
]

register_envs()


def __getattr__(name: str):
    """FormationParallelEnv and agent_name on first use: they need PettingZoo."""
    if name not in ("FormationParallelEnv", "agent_name"):
        raise AttributeError(f"module 'phalanx.env' has no attribute {name!r}")
    try:
        from . import _parallel
    except ModuleNotFoundError as exc:
        if exc.name != "pettingzoo":
            raise
        raise ModuleNotFoundError(
            "phalanx.env.FormationParallelEnv needs PettingZoo, which is not installed: "
            "pip install 'phalanx[pettingzoo]'",
            name="pettingzoo",
        ) from None
    value = getattr(_parallel, name)
    globals()[name] = value
    return value
