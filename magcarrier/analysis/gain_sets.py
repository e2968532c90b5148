"""The shipped A-NPID gain sets as loop-unit dicts: :func:`gain_set` reads
``data/gains/anpid_<name>.json`` whole or keeps its linear (PID) part."""

from __future__ import annotations

from typing import Any

from magcarrier.control.gains import GAINS_DIR, load_gains

__all__ = ["LINEAR_GAINS", "gain_set"]

LINEAR_GAINS = ("tf", "kp", "ki", "kd")
"""The parameters of an A-NPID gain set that a PID keeps ("only the PID gains left", §3.2)."""


def gain_set(name: str, kind: str = "anpid") -> dict[str, Any]:
    """Loop-unit gains of ``data/gains/anpid_<name>.json``.

    Parameters
    ----------
    name : str
        Gain set (``"hand"``, ``"hand_normalized"``, ``"tuned"`` …).
    kind : {"anpid", "pid"}
        ``"pid"``: only :data:`LINEAR_GAINS`.

    Returns
    -------
    dict
        Parameter name → value (loop units).
    """
    _, gains = load_gains(GAINS_DIR / f"anpid_{name}.json")
    if kind == "pid":
        return {k: v for k, v in gains.items() if k in LINEAR_GAINS}
    return gains
