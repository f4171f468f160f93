"""The formation graph: a directed tree, each follower has exactly one leader."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FormationGraph:
    """Static description of who follows whom (robots are indexed 0..N-1 internally).

    `parent[k]` is the index of robot k's leader, -1 for the root (the kinematic leader).
    Followers are listed in `followers` in ascending index order; every per-follower array of
    the engine uses that order.
    """

    parent: tuple[int, ...]

    def __post_init__(self) -> None:
        roots = [k for k, p in enumerate(self.parent) if p < 0]
        if len(roots) != 1:
            raise ValueError(f"a formation needs exactly one root leader, got {len(roots)}")
        for k in range(len(self.parent)):  # every robot must reach the root without a cycle
            seen, node = set(), k
            while self.parent[node] >= 0:
                if node in seen:
                    raise ValueError(f"the formation graph has a cycle through robot index {k}")
                seen.add(node)
                node = self.parent[node]

    @property
    def n_robots(self) -> int:
        return len(self.parent)

    @property
    def root(self) -> int:
        return next(k for k, p in enumerate(self.parent) if p < 0)

    @property
    def followers(self) -> np.ndarray:
        return np.array([k for k, p in enumerate(self.parent) if p >= 0], dtype=np.int32)

    @property
    def leaders_of_followers(self) -> np.ndarray:
        return np.array([self.parent[k] for k in self.followers], dtype=np.int32)

    def depth(self, k: int) -> int:
        """Number of links between robot k and the root."""
        n = 0
        while self.parent[k] >= 0:
            k, n = self.parent[k], n + 1
        return n
