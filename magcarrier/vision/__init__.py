"""Vision: synthetic microscope frames, the particle detector and the camera calibration.

``detect(frame, ...) -> Detection | None`` finds the particle (column ``x``, row
``y`` and ``radius`` in px); :mod:`magcarrier.vision.render` renders frames with
ground truth (also the simulated rig's camera); :mod:`magcarrier.vision.calibration`
maps pixels to metres in the reservoir frame.
"""

from magcarrier.vision.detect import Detection, DetectorParams, detect, detect_stages

__all__ = ["Detection", "DetectorParams", "detect", "detect_stages"]
