"""The lab rig: serial link to the firmware, boards, the control loop, calibration, datasets.

The rig is four rooms, one task each; this module is their public face.

=====================  ==================================================================
subpackage             holds
=====================  ==================================================================
``rig.link``           the wire: ``protocol_spec`` (``rig/protocol/protocol.toml``),
                       ``protocol`` (frame codec), ``link`` (pyserial), and
                       ``coil_calibration`` (the current → duty map a SET frame carries)
``rig.run``            a run: ``cameras``, ``loop`` (the camera-paced control loop),
                       ``session`` (wires a run), ``dataset`` (recorder, ``load``,
                       states), ``live_view`` (the browser page)
``rig.calibration``    calibrating the plant from the particle's motion:
                       ``calibration_protocol``, ``plant_calibration``, ``plant_fit``,
                       ``field_fit``
``rig.boards``         boards without hardware: ``simboard`` (the real firmware in simavr),
                       ``standin`` (a Python stand-in), ``simulated_rig`` (either board with
                       a simulated plant and camera)
=====================  ==================================================================

Imports run one way between the rooms, ``link`` → ``run`` → ``calibration`` →
``boards`` (a later room may import an earlier one, never the reverse; the layout test
checks it), so a change to the wire never depends on how a calibration is run.

``magcarrier.rig.load(path)`` reads a recorded run (a :class:`RigDataset`, see
:mod:`magcarrier.rig.run.dataset`); :class:`Recorder` writes one. The hardware side —
:class:`FirmwareLink` (serial link), :class:`ControlLoop` / :class:`LoopConfig` (the
camera-paced loop), :class:`SimRig` (firmware in simavr with a simulated plant and
camera) and :class:`CoilCalibration` (current → duty) — is imported on first access:
those modules pull in pyserial, OpenCV and the control layer, which reading a dataset
(or ``magcarrier.rig.link.protocol`` for the firmware tools) does not need.

Examples
--------
>>> import magcarrier.rig
>>> from magcarrier.resources import source_root
>>> runs = sorted((source_root() / "data" / "rig").glob("*-paper-anpid-58um"))
>>> ds = magcarrier.rig.load(runs[0])
>>> ds.meta["controller"]["kind"], ds.n_rows > 0
('ANPID', True)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from magcarrier.lazy import lazy_exports
from magcarrier.rig.run.dataset import DatasetError, Recorder, RigDataset, load

#: Hardware-side name → its module, imported on first access (see the module docstring).
_LAZY: dict[str, str] = {
    "CoilCalibration": "magcarrier.rig.link.coil_calibration",
    "ControlLoop": "magcarrier.rig.run.loop",
    "FirmwareLink": "magcarrier.rig.link.link",
    "LoopConfig": "magcarrier.rig.run.loop",
    "SimRig": "magcarrier.rig.boards.simulated_rig",
}

__all__ = [
    "CoilCalibration",
    "ControlLoop",
    "DatasetError",
    "FirmwareLink",
    "LoopConfig",
    "Recorder",
    "RigDataset",
    "SimRig",
    "load",
]

if TYPE_CHECKING:  # the lazy names, for type checkers and IDEs
    from magcarrier.rig.boards.simulated_rig import SimRig
    from magcarrier.rig.link.coil_calibration import CoilCalibration
    from magcarrier.rig.link.link import FirmwareLink
    from magcarrier.rig.run.loop import ControlLoop, LoopConfig

__getattr__, __dir__ = lazy_exports(__name__, _LAZY)
