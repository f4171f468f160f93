"""phalanx: secure leader-follower formations of nonholonomic mobile robots."""

__version__ = "0.1.0"
