"""Robots as processes on a real network (docs/fleet.md): the wire format and its
authentication (`_wire.py`), the keys (`_keys.py`), the transport (`_transport.py`), a robot's
own step (`_robot.py`), the orchestrator (`_orchestrator.py`) and the attackers on the wire
(`_attacker.py`)."""
