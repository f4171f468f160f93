"""Leader-follower geometry (eq. 1), the l-psi model (eq. 4) and the desired formation.

Internal: the public API is `phalanx` itself (phalanx/__init__.py)."""
