"""The detection a follower runs on board, at each of its samples, inside the sampled loop's
control step (sim/_step.control): its residual filter, then its detector, for every follower
at once (leaves (F, ...); the step keeps the rows of the followers due)."""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from ._detectors import Detector
from ._residual import DIM, ResidualModel, ResidualState, initial_residual_state, residual_step


class Detection(eqx.Module):
    """Every follower's residual filter (leaves (F, ...)) and the detector they all run."""

    residual: ResidualModel
    detector: Detector


class DetectionState(NamedTuple):
    residual: ResidualState  # leaves (F, ...)
    detector: object  # the detector's state, leaves (F, ...)


class DetectionRecord(NamedTuple):
    """What the result records of detection at each output time (per follower, its last
    sample's)."""

    residual: Array  # (F, 3) (nu_x, nu_y, r_theta)
    nis: Array  # (F,) the normalised squared residual g_k
    statistic: Array  # (F,) the detector's statistic s_k
    alarm: Array  # (F,) 1.0 where the detector alarmed at that sample, else 0.0


def initial_detection(
    detection: Detection, n_followers: int
) -> tuple[DetectionState, DetectionRecord]:
    """The state before any sample, and the record shown until a follower's first sample."""
    stack = lambda tree: jax.tree.map(lambda a: jnp.stack([a] * n_followers), tree)  # noqa: E731
    state = DetectionState(stack(initial_residual_state()), stack(detection.detector.init()))
    zeros = jnp.zeros(n_followers)
    return state, DetectionRecord(jnp.zeros((n_followers, DIM)), zeros, zeros, zeros)


def detection_step(detection: Detection, state: DetectionState, measured: Array,
                   received: Array, stamp: Array, d: Array, h: Array,
                   ) -> tuple[DetectionState, DetectionRecord]:  # fmt: skip
    """Every follower's residual and detector at a sample: measured (F, 5) as the sensors gave
    it, received (F, 3) as the network delivered it, stamp (F,) when that data was the
    leader's, d (F,) the sensor offsets, h the control period."""
    residual_state, out = jax.vmap(residual_step, in_axes=(0, 0, 0, 0, 0, 0, None))(
        detection.residual, state.residual, measured, received, stamp, d, h
    )
    detector_state, statistic, alarm = jax.vmap(detection.detector.step)(state.detector, out.nis)
    record = DetectionRecord(out.residual, out.nis, statistic, alarm.astype(statistic.dtype))
    return DetectionState(residual_state, detector_state), record
