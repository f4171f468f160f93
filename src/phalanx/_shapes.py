"""Array shapes of phalanx's seams as jaxtyping annotations: documentation for readers and
type checkers (a type checker sees a jax Array); nothing checks them at run time.

The shapes are one robot's: a group of robots evaluated together under vmap carries a leading
robot axis on top of them.

They are named here rather than written inline as ``Float[Array, "2"]`` because ruff reads
the shape string inside an annotation as a forward reference: it reports ``""`` or ``"F 2"`` as
a syntax error (F722) and strips the quotes of ``"2"`` (UP037), leaving a dimension jaxtyping
cannot read. Outside an annotation the strings are left alone.
"""

from __future__ import annotations

from jaxtyping import Array, ArrayLike, Float

Scalar = Float[Array, ""]  # a 0-d float array
Vec2 = Float[Array, "2"]  # e.g. (v, omega), (tau_right, tau_left)
Vec3 = Float[Array, "3"]  # e.g. (x, y, theta), a leader's (theta, v, omega)
TimeLike = Float[ArrayLike, ""]  # a time [s]: a 0-d array or a Python float
Times = Float[ArrayLike, "samples"]  # sample times [s]
