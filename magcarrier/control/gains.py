"""Gain files: the shipped controller gains, read and written in loop units.

Gains are stored in **loop units** (``k_p`` 1/s, ``k_i`` 1/s², ``k_d`` dimensionless,
``v_i`` likewise, ``γ_i`` per (m²·s) of ``e_m·σ``), i.e. per unit of commanded velocity;
:func:`controller_from_gains` multiplies by :attr:`magcarrier.control.simulator.System.output_scale`
(A or N per m/s) so one gain file serves the paper and the full model. A file is JSON:
``{"controller": kind, "units": ..., "gains": {name: value}, ...provenance}``; the shipped
ones are in ``data/gains/`` (:data:`GAINS_DIR`). Tuning them is
:mod:`magcarrier.control.tuning`; reading them needs no optimiser.
"""

from __future__ import annotations

import difflib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from magcarrier.control.controllers import ANPID, NPID, PID, Controller
from magcarrier.control.simulator import System
from magcarrier.exceptions import GainFileError
from magcarrier.resources import data_dir
from magcarrier.validation import ParameterError

__all__ = [
    "ANPID_GAIN_MAX",
    "GAINS_DIR",
    "GAIN_SCHEMA",
    "KINDS",
    "REQUIRED_GAINS",
    "check_gains",
    "controller_from_gains",
    "load_gains",
    "save_gains",
]

GAINS_DIR = data_dir("gains")
"""Folder of the shipped gain files."""

KINDS = {"pid": PID, "npid": NPID, "anpid": ANPID}
"""Controller kind → class."""

ANPID_GAIN_MAX = 60.0
"""Default projection bound of the adapted gains, loop units (k_p·dt < 1 at 30 fps)."""

_SCALED = {"kp", "ki", "kd", "v1", "v2", "v3", "gamma1", "gamma2", "gamma3"}
_SCALARS = {
    "tf",
    "tm",
    "km",
    "plant_gain",
    "derivative_on",
    "gain_min",
    "gain_max",
    "adaptation",
    "alpha",
}


def controller_from_gains(kind: str, gains: Mapping[str, Any], system: System) -> Controller:
    """Build a controller from loop-unit gains for ``system`` (scales, limits).

    Parameters
    ----------
    kind : {"pid", "npid", "anpid"}
    gains : mapping
        Loop-unit parameters (scalars or arrays of shape (B,) for a batch); names as in
        :class:`~magcarrier.control.controllers.ANPID`. ``v1..v3`` default to 0.01 (loop units)
        output limits to ``±system.output_limit`` and A-NPID's ``gain_max`` to
        :data:`ANPID_GAIN_MAX`. The gains, ``v_i``, ``γ_i`` and ``gain_max`` are
        multiplied by the output scale; the others (``tf``, ``tm``, ``adaptation``, and
        ``alpha``, the normalised MIT rule's regulariser in σ² units, which do not
        depend on the output) are passed unchanged.
    system : System
        Supplies :attr:`~magcarrier.control.simulator.System.output_scale`.

    Raises
    ------
    ParameterError
        On an unknown kind or parameter name.
    """
    if kind not in KINDS:
        raise ParameterError("controller", kind, f"one of {sorted(KINDS)}")
    cls = KINDS[kind]
    allowed = set(cls.__dataclass_fields__)
    scale = system.output_scale
    kw: dict[str, Any] = {"u_min": -system.output_limit, "u_max": system.output_limit}
    if kind != "pid":
        kw.update(v1=0.01 * scale, v2=0.01 * scale, v3=0.01 * scale)
    if kind == "anpid":
        kw.update(gain_min=0.0, gain_max=ANPID_GAIN_MAX * scale)
    for name, value in gains.items():
        if name not in allowed:
            raise ParameterError(f"gains.{name}", value, f"a parameter of {cls.__name__}")
        if name in _SCALED:
            kw[name] = np.asarray(value, dtype=float) * scale
            if kw[name].ndim == 0:
                kw[name] = float(kw[name])
        else:
            kw[name] = value
    if kind == "anpid" and "gain_max" in gains:
        kw["gain_max"] = float(gains["gain_max"]) * scale
    return cls(**kw)


def save_gains(path: str | Path, kind: str, gains: Mapping[str, Any], **meta: Any) -> Path:
    """Write a gain file (JSON): ``{"controller", "units", "gains", ...meta}``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "controller": kind,
        "units": "loop units (kp 1/s, ki 1/s^2, kd 1; w 1/m; gamma per m^2 s) x output_scale",
        "gains": {k: (v if isinstance(v, str | bool) else float(v)) for k, v in gains.items()},
        **meta,
    }
    path.write_text(json.dumps(payload, indent=2, default=float) + "\n")
    return path


#: The gains every gain file must give (the PID part; the rest has documented defaults).
REQUIRED_GAINS = ("kp", "ki", "kd")

#: Field → (rule, valid range as the error states it). Rules: ``">=0"``, ``">0"``, ``"real"``
#: (any number, ±inf allowed) or a tuple of allowed strings. The signs are those the
#: controllers enforce, checked here on the value *as written* (before the output scaling
#: of :func:`controller_from_gains`, so an error quotes the file, not a scaled number).
GAIN_SCHEMA: dict[str, tuple[str | tuple[str, ...], str]] = {
    **{n: (">=0", ">= 0") for n in ("kp", "ki", "kd", "tf", "gain_min")},
    **{n: (">=0", ">= 0") for n in ("w1", "w2", "w3", "v1", "v2", "v3")},
    **{n: (">=0", ">= 0") for n in ("gamma1", "gamma2", "gamma3")},
    **{n: (">0", "> 0") for n in ("km", "tm", "plant_gain", "gain_max", "alpha")},
    "u_min": ("real", "a number"),
    "u_max": ("real", "a number"),
    "derivative_on": (("measurement", "error"), "'measurement' or 'error'"),
    "adaptation": (("mit", "normalized"), "'mit' or 'normalized'"),
}


def _check_value(path: Path, name: str, value: Any) -> None:
    """Raise :class:`GainFileError` unless ``value`` fits ``GAIN_SCHEMA[name]``."""
    rule, valid = GAIN_SCHEMA[name]
    field = f"gains.{name}"
    if isinstance(rule, tuple):
        if value not in rule:
            raise GainFileError(path, f"{field} = {value!r} must be {valid}", field)
        return
    # bool is an int in Python, but true/false is not a gain
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GainFileError(path, f"{field} = {value!r} is not a number (must be {valid})", field)
    if rule == "real":
        if math.isnan(value):
            raise GainFileError(path, f"{field} = {value!r} must be {valid}", field)
        return
    ok = math.isfinite(value) and (value >= 0 if rule == ">=0" else value > 0)
    if not ok:
        raise GainFileError(path, f"{field} = {value!r} must be {valid}", field)


def check_gains(path: str | Path, kind: str, gains: Mapping[str, Any]) -> None:
    """Check loop-unit ``gains`` of controller ``kind`` against the gain-file schema.

    Parameters
    ----------
    path : str or Path
        Where the gains come from (named in every error).
    kind : {"pid", "npid", "anpid"}
        The controller.
    gains : mapping
        Field → value as written in the file.

    Raises
    ------
    GainFileError
        On an unknown field (with the nearest valid name), a missing required gain
        (:data:`REQUIRED_GAINS`), or a value of the wrong type or out of range (quoted as
        written).

    Examples
    --------
    >>> check_gains("t.json", "pid", {"kp": 25.0, "ki": 5.0, "kd": 0.1})
    >>> check_gains("t.json", "pid", {"kpp": 25.0, "ki": 5.0, "kd": 0.1})
    Traceback (most recent call last):
    ...
    magcarrier.exceptions.GainFileError: t.json: gains.kpp is not a parameter of a pid gain file (did you mean 'kp'?)
    """
    path = Path(path)
    allowed = [n for n in KINDS[kind].__dataclass_fields__ if n in GAIN_SCHEMA]
    for name in gains:
        if name not in allowed:
            near = difflib.get_close_matches(str(name), allowed, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else f"; valid: {', '.join(allowed)}"
            raise GainFileError(
                path,
                f"gains.{name} is not a parameter of a {kind} gain file{hint}",
                f"gains.{name}",
            )
    missing = [n for n in REQUIRED_GAINS if n not in gains]
    if missing:
        raise GainFileError(
            path,
            f"gains has no {', '.join(missing)}: a {kind} gain file gives {', '.join(REQUIRED_GAINS)}",
            f"gains.{missing[0]}",
        )
    for name, value in gains.items():
        _check_value(path, name, value)


def load_gains(path: str | Path) -> tuple[str, dict[str, Any]]:
    """Read and check a gain file; return ``(kind, loop-unit gains)``.

    Parameters
    ----------
    path : str or Path
        A JSON gain file: ``{"controller": kind, "gains": {name: value}, ...}``.

    Returns
    -------
    kind : str
        ``"pid"``, ``"npid"`` or ``"anpid"``.
    gains : dict
        Field → value, as written (loop units).

    Raises
    ------
    GainFileError
        If the file cannot be read, is not a JSON object with ``controller`` and
        ``gains``, names an unknown controller, or its gains fail :func:`check_gains`;
        the message names the file, the field and the value as written.
    """
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise GainFileError(path, f"cannot read the gain file ({err.strerror or err})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise GainFileError(path, f"not a gain file: not valid JSON ({err})") from None
    if not isinstance(d, dict):
        raise GainFileError(path, f"not a gain file: a JSON {type(d).__name__}, not an object")
    for key in ("controller", "gains"):
        if key not in d:
            raise GainFileError(path, f"not a gain file: missing key {key!r}", key)
    kind = d["controller"]
    if kind not in KINDS:
        raise GainFileError(
            path, f"controller = {kind!r} is not one of {sorted(KINDS)}", "controller"
        )
    if not isinstance(d["gains"], dict):
        raise GainFileError(path, f"gains = {d['gains']!r} is not an object", "gains")
    gains = dict(d["gains"])
    check_gains(path, kind, gains)
    return kind, gains
