"""The lab rig: serial link to the firmware, cameras, the control loop, datasets.

``magcarrier.rig.load(path)`` reads a recorded run (a :class:`RigDataset`, see
:mod:`magcarrier.rig.dataset`); :class:`Recorder` writes one. The hardware side —
:class:`FirmwareLink` (serial link), :class:`ControlLoop` / :class:`LoopConfig` (the
camera-paced loop), :class:`SimRig` (firmware in simavr with a simulated plant and
camera) and :class:`CoilCalibration` (current → duty) — is imported on first access:
those modules pull in pyserial, OpenCV and the control layer, which reading a dataset
(or ``magcarrier.rig.protocol`` for the firmware tools) does not need.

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

import importlib
from typing import TYPE_CHECKING

from magcarrier.rig.dataset import DatasetError, Recorder, RigDataset, load

#: Hardware-side name → its module, imported on first access (see the module docstring).
_LAZY: dict[str, str] = {
    "CoilCalibration": "magcarrier.rig.coil_calibration",
    "ControlLoop": "magcarrier.rig.loop",
    "FirmwareLink": "magcarrier.rig.link",
    "LoopConfig": "magcarrier.rig.loop",
    "SimRig": "magcarrier.rig.simulated_rig",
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
    from magcarrier.rig.coil_calibration import CoilCalibration
    from magcarrier.rig.link import FirmwareLink
    from magcarrier.rig.loop import ControlLoop, LoopConfig
    from magcarrier.rig.simulated_rig import SimRig


def __getattr__(name: str) -> object:
    """Import a hardware-side name from its module on first access."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'magcarrier.rig' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
