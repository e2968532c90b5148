"""Control: the PID family (Eq 23-34), current allocation, plants and the batch simulator.

:func:`simulate` runs closed loops of a :class:`System` (actuation, plant, camera)
driven by a :class:`PID`, :class:`NPID` or :class:`ANPID`, with optional
:class:`Disturbances`, and returns a :class:`SimResult` whose :class:`Metrics` hold the
ISE and steady-state errors. Gain tuning lives in :mod:`magcarrier.control.tuning`
(not imported here; its command is ``python -m magcarrier.cli.tune``).
"""

from magcarrier.control.allocation import I_MAX, allocate
from magcarrier.control.controllers import ANPID, NPID, PID, Controller
from magcarrier.control.disturbances import Disturbances, Meniscus, Mismatch, Sampling
from magcarrier.control.metrics import Metrics, evaluate
from magcarrier.control.plant import FullPlant, PaperPlant
from magcarrier.control.simulator import SimResult, System, simulate

__all__ = [
    "ANPID",
    "I_MAX",
    "NPID",
    "PID",
    "Controller",
    "Disturbances",
    "FullPlant",
    "Meniscus",
    "Metrics",
    "Mismatch",
    "PaperPlant",
    "Sampling",
    "SimResult",
    "System",
    "allocate",
    "evaluate",
    "simulate",
]
