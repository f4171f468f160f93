"""Scenario files: schema (pydantic), loading with overrides, and building the engine objects.

Internal: the public API is `phalanx` itself (phalanx/__init__.py)."""
