"""Test-wide setup.

- The tests call phalanx's internals with JAX directly, so the test process runs JAX in float64
  globally (phalanx's public functions scope it themselves; tests/api/test_public_api.py checks
  that importing phalanx leaves the setting alone, in a process of its own).
- As the phalanx command does, equinox's runtime errors are NaN (our guards report them), which
  lets JAX keep the compiled engine in a persistent cache: test workers and later test runs load
  a program another one compiled (tests/.jax-cache, programs that took over a second to compile).
  A test that needs a cache of its own sets PHALANX_CACHE_DIR for its subprocess.
- Files run longest first: `-n 2 --dist loadfile` hands whole files to the workers in
  collection order, and the long files (most of them slow) collected last left one worker
  idle at the end of CI. The number of slow tests in a file stands for its length.
"""

import os
from collections import Counter
from pathlib import Path

os.environ.setdefault("EQX_ON_ERROR", "nan")  # before equinox is imported

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", str(Path(__file__).parent / ".jax-cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def pytest_collection_modifyitems(config, items):
    """Files with more slow tests first; a file's own order and the order among equals kept."""
    slow = Counter(item.path for item in items if item.get_closest_marker("slow"))
    first: dict = {}
    for k, item in enumerate(items):
        first.setdefault(item.path, k)
    items.sort(key=lambda item: (-slow[item.path], first[item.path]))
