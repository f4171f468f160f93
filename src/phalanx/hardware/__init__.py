"""What a built robot adds to the paper's ideal loop: sensors that are noisy and quantised,
encoders that count, motors that saturate and lag (the network's part is in network/).

Internal: the public API is `phalanx` itself (phalanx/__init__.py)."""
