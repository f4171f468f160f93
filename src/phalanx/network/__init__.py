"""Channels between robots and the deception attacks on them (eq. 5).

Internal: the public API is `phalanx` itself (phalanx/__init__.py)."""
