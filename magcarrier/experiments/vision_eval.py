"""Deprecated home of the detector and tracker evaluation: now :mod:`magcarrier.experiments.vision`.

Kept so that old imports keep working; import from :mod:`magcarrier.experiments.vision`.
"""

from magcarrier.experiments.vision import (
    ROI_HALF_WIDTH,
    DetectionErrors,
    TrackRun,
    detection_errors,
    simulated_track,
)

__all__ = ["ROI_HALF_WIDTH", "DetectionErrors", "TrackRun", "detection_errors", "simulated_track"]
