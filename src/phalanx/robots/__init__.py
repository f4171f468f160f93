"""Robot models: unicycle kinematics (eq. 2) and torque-level dynamics (eq. 3).

Internal: the public API is `phalanx` itself (phalanx/__init__.py)."""
