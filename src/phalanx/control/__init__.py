"""Follower controllers: the paper's secure controller (eqs. 7-24) and its building blocks."""

from .dsc import filter_rate
from .rbf import CentreBasis, LatticeBasis
from .secure import SecureController, SecureGains, SecureSignals, SecureState

__all__ = [
    "CentreBasis",
    "LatticeBasis",
    "SecureController",
    "SecureGains",
    "SecureSignals",
    "SecureState",
    "filter_rate",
]
