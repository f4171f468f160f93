"""Detection studies on a scenario (docs/detection.md): calibration of a detector's threshold
to a false-alarm rate, and the evaluation of detectors against attack kinds. Monte Carlo runs
of the engine, whose on-board residual and detectors are phalanx.detect, floors below."""

from ._calibrate import Calibration, calibrate, per_hour
from ._streams import Streams, recording, run_streams

__all__ = ["Calibration", "Streams", "calibrate", "per_hour", "recording", "run_streams"]
