"""Every error and warning the package raises, in one family.

Each class keeps the built-in base a caller already catches (a bad parameter is still a
:class:`ValueError`, a link failure a :class:`RuntimeError`, a camera an :class:`OSError`),
and all of them are also a :class:`MagcarrierError`, so ``except MagcarrierError`` catches
whatever this package raised on purpose and nothing else. The modules that raise them
import them from here (and keep the name in their namespace, so
``magcarrier.rig.link.link.LinkError`` is this module's :class:`LinkError`).

The hierarchy::

    MagcarrierError
    ├── ParameterError (ValueError)         a parameter out of its valid range
    ├── DatasetError (ValueError)           a rig dataset folder missing or inconsistent
    ├── CalibrationDataError (ValueError)   a dataset that cannot calibrate the plant
    ├── GainFileError (ValueError)          a gain file that does not match its schema
    ├── RecordError (ValueError)            a study record of the wrong version or layout
    ├── ProtocolError (ValueError)          a frame that cannot be encoded or decoded
    ├── LinkError (RuntimeError)            the serial link failed
    │   └── NakError                        the board answered NAK
    ├── CameraError (OSError)               a camera cannot be opened or stopped
    ├── SimBoardError (RuntimeError)        the simavr board failed to build or run
    ├── BoardUnavailable (RuntimeError)     no simulated board of that kind here
    ├── StudyRunError (RuntimeError)        a study's simulated run did not reach
    ├── SweepError                          a sweep that cannot proceed
    └── CommandError                        a command-line failure with an exit code
    PlannerWarning (UserWarning)            a planner setting likely to trap the path
    StokesWarning (UserWarning)             a simulated particle too fast for Stokes drag
    Terminated (BaseException)              SIGTERM during a rig run (control flow, not
                                            an error: it passes ``except Exception``)

Examples
--------
>>> from magcarrier.validation import require_positive
>>> try:
...     require_positive("speed", -1.0)
... except MagcarrierError as exc:
...     print(type(exc).__name__, isinstance(exc, ValueError), exc.name)
ParameterError True speed
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "BoardUnavailable",
    "CalibrationDataError",
    "CameraError",
    "CommandError",
    "DatasetError",
    "GainFileError",
    "LinkError",
    "MagcarrierError",
    "NakError",
    "ParameterError",
    "PlannerWarning",
    "ProtocolError",
    "RecordError",
    "SimBoardError",
    "StokesWarning",
    "StudyRunError",
    "SweepError",
    "Terminated",
]


class MagcarrierError(Exception):
    """Base of every error this package raises on purpose."""


def _short(value: Any) -> str:
    """A value as an error message shows it: small arrays in full, large ones by shape."""
    if isinstance(value, np.ndarray):
        if value.size <= 6:  # every digit a bound may turn on (5e-3 vs 4.9500001e-3)
            return np.array2string(value, separator=", ", precision=17, floatmode="unique")
        return f"array of shape {value.shape}"
    return repr(value)


class ParameterError(MagcarrierError, ValueError):
    """A parameter is outside its valid range.

    Parameters
    ----------
    name : str
        Name of the parameter, as the caller spells it.
    value : object
        The value that was rejected.
    valid : str
        Human-readable description of the valid range (e.g. ``"> 0"``).
    """

    def __init__(self, name: str, value: Any, valid: str) -> None:
        self.name = name
        self.value = value
        self.valid = valid
        super().__init__(f"{name} = {_short(value)} is out of range: must be {valid}")


class DatasetError(MagcarrierError, ValueError):
    """A dataset folder is missing, unreadable or inconsistent.

    Attributes
    ----------
    state : str or None
        ``"corrupt"`` when the folder holds a dataset whose files do not match
        (see :mod:`magcarrier.rig.run.dataset`); None when there is no dataset to judge.
    """

    def __init__(self, message: str, state: str | None = None) -> None:
        super().__init__(message)
        self.state = state


class CalibrationDataError(MagcarrierError, ValueError):
    """The dataset cannot calibrate the plant; the message names what is missing."""


class GainFileError(MagcarrierError, ValueError):
    """A gain file that is not valid JSON or does not match the gain-file schema.

    Parameters
    ----------
    path : str or Path
        The file.
    message : str
        What is wrong, naming the field and the value as written in the file.
    field : str or None
        The offending field (``"gains.kp"``, ``"controller"``), None for the whole file.
    """

    def __init__(self, path: Any, message: str, field: str | None = None) -> None:
        self.path = path
        self.field = field
        super().__init__(f"{path}: {message}")


class RecordError(MagcarrierError, ValueError):
    """A saved study record (:mod:`magcarrier.analysis.records`) that does not match what
    reads it: wrong version, missing keys, arms or series; the message names the file."""


class ProtocolError(MagcarrierError, ValueError):
    """A frame that cannot be encoded or is not a valid frame.

    Parameters
    ----------
    error : str
        Error name from the spec's ``[errors]`` table (``"framing"``, ``"crc"``,
        ``"unknown_command"``, ``"length"``, ``"range"``).
    message : str
        Human-readable explanation.
    type_code, seq : int
        Type byte and sequence number as far as they could be read (0 otherwise), the values the
        firmware puts in its NAK.
    code : int
        The error's code in the spec (what the firmware's NAK carries); the codec
        (:func:`magcarrier.rig.link.protocol.protocol_error`) looks it up.
    """

    def __init__(
        self, error: str, message: str, type_code: int = 0, seq: int = 0, *, code: int
    ) -> None:
        self.error = error
        self.code = int(code)
        self.type_code = type_code
        self.seq = seq
        super().__init__(f"{error}: {message}")


class LinkError(MagcarrierError, RuntimeError):
    """The serial link failed: timeout, I/O error, or an unexpected reply."""


class NakError(LinkError):
    """The board answered a command with NAK.

    Parameters
    ----------
    command : str
        The refused command.
    code : int
        The NAK's error code.
    error : str
        Its name in the spec (e.g. ``"range"``).
    """

    def __init__(self, command: str, code: int, error: str) -> None:
        self.command = command
        self.error = error
        self.code = int(code)
        super().__init__(f"board refused {command}: NAK {self.error} ({self.code})")


class CameraError(MagcarrierError, OSError):
    """A camera cannot be opened or stopped delivering frames."""


class SimBoardError(MagcarrierError, RuntimeError):
    """The simulated board could not be built, started, or stopped unexpectedly."""


class BoardUnavailable(MagcarrierError, RuntimeError):
    """The requested simulated board cannot be started here."""


class StudyRunError(MagcarrierError, RuntimeError):
    """A simulated run of a study ended otherwise than ``"reached"`` (its outcome, error
    and last events are in the message): its dataset is not a trial of the study."""


class SweepError(MagcarrierError):
    """A sweep that cannot proceed (e.g. a spec that changed since a partial run)."""


class CommandError(MagcarrierError):
    """A failure to report to the user as one line, with an exit code.

    Parameters
    ----------
    message : str
        The one line shown on stderr.
    code : int
        Exit code (the table in :data:`magcarrier.cli.EXIT_CODES`); 2 (bad input) by default.
    """

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


class PlannerWarning(UserWarning):
    """A planning parameter is likely to cause a local minimum (e.g. Q* too wide)."""


class StokesWarning(UserWarning):
    """A simulated particle moved faster than Stokes drag (Eq 12) allows: its Reynolds
    number (Eq 11) passed :data:`magcarrier.physics.particle.STOKES_RE_MAX`, so the drag,
    and every result of that run, rests on a model outside its range."""


class Terminated(BaseException):
    """Raised in the main thread by the SIGTERM handler of
    :func:`magcarrier.rig.run.loop.stop_on_signals`."""
