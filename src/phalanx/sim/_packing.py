"""A pytree laid out in one flat buffer per dtype, for the drivers that call a compiled step
from the host (phalanx.env, sim/_host_loop.py). A compiled call costs a few microseconds per
argument and per result array, and the engine's model and carry have some two hundred
(paper-sine): packed, a call passes a handful (an env step went from about 0.9 ms to 0.5 ms)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array


class Layout:
    """Where each leaf of a pytree sits in the flat buffers of its dtypes."""

    def __init__(self, tree) -> None:
        leaves, treedef = jax.tree.flatten(tree)
        self.treedef: Any = treedef
        self.dtypes = tuple(sorted({jnp.result_type(a).name for a in leaves}))
        ends = dict.fromkeys(self.dtypes, 0)
        self.slots = []  # per leaf: (buffer, start, shape, dtype)
        for a in leaves:
            dtype = jnp.result_type(a).name
            self.slots.append((self.dtypes.index(dtype), ends[dtype], np.shape(a), dtype))
            ends[dtype] += int(np.size(a))

    def pack(self, tree) -> tuple[Array, ...]:
        """The leaves of `tree` (of this layout) as one 1-D array per dtype."""
        leaves = jax.tree.leaves(tree)
        groups: list[list] = [[] for _ in self.dtypes]
        for a, (b, *_rest) in zip(leaves, self.slots, strict=True):
            groups[b].append(jnp.ravel(jnp.asarray(a, dtype=self.dtypes[b])))
        return tuple(jnp.concatenate(g) for g in groups)

    def unpack(self, buffers: tuple[Any, ...]):
        """The pytree back from `pack`'s buffers (static slices: free inside a jit)."""
        leaves = [
            buffers[b][start : start + int(np.prod(shape, dtype=int))].reshape(shape)
            for b, start, shape, _ in self.slots
        ]
        return jax.tree.unflatten(self.treedef, leaves)

    def unpack_rows(self, buffers: tuple[np.ndarray, ...]):
        """The pytree from buffers with a leading axis of rows (numpy, on the host): each leaf
        with that axis first."""
        leaves = [
            buffers[b][:, start : start + int(np.prod(shape, dtype=int))].reshape(-1, *shape)
            for b, start, shape, _ in self.slots
        ]
        return jax.tree.unflatten(self.treedef, leaves)

    def span(self, leaf_index: int) -> tuple[int, slice, tuple]:
        """(buffer, slice, shape) of one leaf, for writing it in place on the host."""
        b, start, shape, _ = self.slots[leaf_index]
        return b, slice(start, start + int(np.prod(shape, dtype=int))), shape

    def matches(self, tree) -> bool:
        """`tree` has this layout (so a compiled step made for it takes `tree`'s buffers)."""
        leaves, treedef = jax.tree.flatten(tree)
        return treedef == self.treedef and [
            (np.shape(a), jnp.result_type(a).name) for a in leaves
        ] == [(shape, dtype) for _, _, shape, dtype in self.slots]
