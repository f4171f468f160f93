"""Leader-follower geometry (eq. 1), the l-psi model (eq. 4) and the desired formation."""

from .geometry import PairGeometry, lpsi_rates, pair_geometry, wrap_angle

__all__ = ["PairGeometry", "lpsi_rates", "pair_geometry", "wrap_angle"]
