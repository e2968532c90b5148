"""Vision: synthetic microscope frames, the particle detector and the camera calibration.

``detect(frame, ...) -> Detection | None`` finds the particle (column ``x``, row
``y`` and ``radius`` in px); :mod:`magcarrier.vision.render` renders frames with
ground truth (also the simulated rig's camera); :mod:`magcarrier.vision.pixel_calibration`
maps pixels to metres in the reservoir frame; :mod:`magcarrier.experiments.vision_eval`
measures detector and tracker errors against the rendered ground truth.

Note: the package attribute ``magcarrier.vision.detect`` is the function (the
contract's spelling); import the module's other names with
``from magcarrier.vision.detect import DetectorParams, ...``.
"""

from magcarrier.vision.detect import Detection, DetectorParams, detect, detect_stages

__all__ = ["Detection", "DetectorParams", "detect", "detect_stages"]
