"""Vision: synthetic microscope frames, the particle detector, calibration and the tracker.

``detect(frame, ...) -> Detection | None`` finds the particle (column ``x``, row
``y`` and ``radius`` in px); :class:`Tracker` filters the detections (constant-velocity
Kalman filter, filterpy); :class:`Renderer` renders frames with ground truth (also the
simulated rig's camera); :class:`Calibration` maps pixels to metres in the reservoir
frame; :mod:`magcarrier.vision.accuracy` measures detector and tracker errors
against the rendered ground truth, :mod:`magcarrier.vision.real_frames` runs both on a
folder of real frames.

Note: the package attribute ``magcarrier.vision.detect`` is the function (the
contract's spelling), so ``import magcarrier.vision.detect as m`` (an attribute lookup)
gives the function too; the module stays in ``sys.modules`` — import its other names
with ``from magcarrier.vision.detect import Stages, ...`` or get it with
``importlib.import_module("magcarrier.vision.detect")``.
"""

from magcarrier.vision.detect import Detection, DetectorParams, detect, detect_all, detect_stages
from magcarrier.vision.pixel_calibration import Calibration
from magcarrier.vision.render import FrameTruth, RenderConfig, Renderer, render_frame
from magcarrier.vision.tracker import ParticleFollower, Tracker, TrackerParams, TrackEstimate

__all__ = [
    "Calibration",
    "Detection",
    "DetectorParams",
    "FrameTruth",
    "ParticleFollower",
    "RenderConfig",
    "Renderer",
    "TrackEstimate",
    "Tracker",
    "TrackerParams",
    "detect",
    "detect_all",
    "detect_stages",
    "render_frame",
]
