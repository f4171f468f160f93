"""phalanx: secure leader-follower formations of nonholonomic mobile robots."""

__version__ = "0.1.0"

from . import _config  # noqa: F401  (float64 on import: every result is float64)
from ._config import enable_compilation_cache

__all__ = ["__version__", "enable_compilation_cache"]
