"""Robot bodies (the Plant seam): the paper's torque-level unicycle and the kinematic unicycle.

Internal: the public API is `phalanx` itself (phalanx/__init__.py)."""
