"""Test-wide setup: the tests call phalanx's internals with JAX directly, so the test process
runs JAX in float64 globally (phalanx's public functions scope it themselves; test_api.py
checks that importing phalanx leaves the setting alone, in a process of its own)."""

import jax

jax.config.update("jax_enable_x64", True)
