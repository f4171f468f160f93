"""Leader-follower geometry (eq. 1), the l-psi model (eq. 4) and the formation graph."""

from .geometry import PairGeometry, lpsi_rates, pair_geometry, wrap_angle
from .graph import FormationGraph

__all__ = ["FormationGraph", "PairGeometry", "lpsi_rates", "pair_geometry", "wrap_angle"]
