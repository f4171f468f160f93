"""Follower controllers: the paper's secure controller (eqs. 7-24) and its building blocks."""

from .base import ControllerSignals, FollowerController, Measurement, Oracle
from .dsc import filter_rate
from .rbf import CentreBasis, LatticeBasis
from .secure import SecureController, SecureGains, SecureState

__all__ = [
    "CentreBasis",
    "ControllerSignals",
    "FollowerController",
    "LatticeBasis",
    "Measurement",
    "Oracle",
    "SecureController",
    "SecureGains",
    "SecureState",
    "filter_rate",
]
