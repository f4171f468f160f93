"""[fleet]: the scenario's robots as processes on a real network (docs/fleet.md)."""

from __future__ import annotations

import ipaddress
from typing import Annotated, Literal

from pydantic import Field, field_validator

from ._types import Duration, RobotId, Strict

Port = Annotated[int, Field(ge=0, le=65535)]  # 0: a free port, chosen at the start


class FleetSpec(Strict):
    """Where the processes listen and how a follower treats its leader's messages."""

    host: str = "127.0.0.1"  # the address the orchestrator and the robots it starts bind to
    control_port: Port = 0  # the orchestrator's (what `phalanx fleet-robot --connect` names);
    # every other socket binds a free port and is told to its peers through the orchestrator
    external: list[RobotId] = Field(default_factory=list)  # robots started by hand
    max_age: Duration = 0.5  # [s] leader data older than this is stale (and dropped)
    window: Annotated[int, Field(ge=1, le=65536)] = 64  # the anti-replay window [messages]
    on_robot_loss: Literal["stop", "continue"] = "stop"
    timeout: Duration = 60.0  # [s] the longest wait for a robot's answer (its start included)
    flood_rate: Annotated[float, Field(gt=0.0, le=1e6)] = 1e4  # [frames/s] of the flood attacker

    @field_validator("host")
    @classmethod
    def _address(cls, value: str) -> str:
        try:
            ipaddress.ip_address(value)
        except ValueError:
            raise ValueError(f"{value!r} is not an IP address (such as 127.0.0.1 or ::1)") from None
        return value
