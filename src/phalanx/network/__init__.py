"""Channels between robots and the deception attacks on them (eq. 5)."""

from .attacks import FIELDS, LinkAttack, NetworkAttacks

__all__ = ["FIELDS", "LinkAttack", "NetworkAttacks"]
