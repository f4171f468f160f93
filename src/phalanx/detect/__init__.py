"""Attack detection on board a follower (docs/detection.md): a residual from what it senses
against what it receives, and detectors of that residual (chi-squared, windowed chi-squared,
CUSUM, or a registered kind). What runs inside the engine's control step; the studies that
run the engine many times (calibration, evaluation) are phalanx.detection, floors above."""

from ._detectors import ChiSquared, Cusum, Detector, WindowedChiSquared, replay
from ._onboard import (
    Detection,
    DetectionRecord,
    DetectionState,
    detection_step,
    initial_detection,
)
from ._residual import DIM, ResidualModel, ResidualState, residual_step

__all__ = [
    "DIM",
    "ChiSquared",
    "Cusum",
    "Detection",
    "DetectionRecord",
    "DetectionState",
    "Detector",
    "ResidualModel",
    "ResidualState",
    "WindowedChiSquared",
    "detection_step",
    "initial_detection",
    "replay",
    "residual_step",
]
