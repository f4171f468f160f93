"""Follower controllers: the paper's secure controller (eqs. 7-24) and its building blocks.

Internal: the public API is `phalanx` itself (phalanx/__init__.py)."""
