"""The gaussmeter path: each coil's core factor from measured field values.

A lab with a gaussmeter measures each coil's field in front of its face. The CSV has
one reading per line, a header naming the columns (units in the names)::

    coil,distance_mm,offset_mm,current_A,field_mT
    +x,5,0,0.5,1.23

``coil`` is one of ``+x, -x, +y, -y`` (or 0-3), ``distance_mm`` the probe's distance
from the coil face along its axis, ``offset_mm`` (optional, default 0) the lateral
offset from the axis, ``field_mT`` the magnitude of the field, ``current_A`` the coil
current. The model is the exact coil (:class:`magcarrier.physics.coil.Coil`, the 1,400
loops, off-axis field by elliptic integrals) with ``core_factor = 1``, times each
coil's core factor ``μ_k``: ``|B| = μ_k · |B_air(offset, distance; I)|``, fitted with
:func:`scipy.optimize.least_squares` on relative residuals (a gaussmeter's error grows
with the reading); standard errors from the Jacobian (``s²(JᵀJ)⁻¹``).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from magcarrier.rig.calibration.plant_calibration import PlantCalibration
from magcarrier.validation import ParameterError

__all__ = ["FieldData", "FieldFit", "fit_field", "read_field_csv"]

_LABELS = ("+x", "-x", "+y", "-y")


@dataclass(frozen=True)
class FieldData:
    """Gaussmeter readings, every array of shape (n,).

    Attributes
    ----------
    coil : ndarray of int
        Coil index 0-3 (+x, −x, +y, −y).
    distance, offset : ndarray
        Probe distance from the face along the axis and lateral offset, m.
    current : ndarray
        Coil current, A.
    field : ndarray
        Measured field magnitude, T.
    source : str
        Where the readings came from.
    """

    coil: NDArray[np.int64]
    distance: NDArray[np.float64]
    offset: NDArray[np.float64]
    current: NDArray[np.float64]
    field: NDArray[np.float64]
    source: str = ""

    def __post_init__(self) -> None:
        n = self.coil.size
        for name in ("distance", "offset", "current", "field"):
            if getattr(self, name).shape != (n,):
                raise ParameterError(name, getattr(self, name).shape, f"shape ({n},)")
        if n == 0:
            raise ParameterError("readings", 0, "at least one reading")
        if not np.all((self.coil >= 0) & (self.coil <= 3)):
            raise ParameterError("coil", self.coil, "coil labels +x, -x, +y, -y or 0-3")
        if not np.all(np.isfinite(self.distance) & (self.distance > 0)):
            raise ParameterError("distance_mm", self.distance * 1e3, "> 0 (in front of the face)")
        for name in ("offset", "current", "field"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ParameterError(name, getattr(self, name), "finite numbers")


def read_field_csv(path: str | Path) -> FieldData:
    """Read gaussmeter readings (see the module docstring for the columns).

    Raises
    ------
    ParameterError
        Missing file or column, unparsable value (naming line and column).
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as err:
        raise ParameterError("field", str(path), f"a readable CSV file ({err.strerror})") from None
    rows = list(csv.DictReader(text.splitlines()))
    need = ("coil", "distance_mm", "current_A", "field_mT")
    have = rows[0].keys() if rows else []
    missing = [c for c in need if c not in have]
    if missing:
        raise ParameterError("columns", list(have), f"a CSV with columns {', '.join(need)}")
    coil, dist, off, cur, b = [], [], [], [], []
    for line, r in enumerate(rows, start=2):
        label = (r["coil"] or "").strip()
        try:
            k = _LABELS.index(label) if label in _LABELS else int(label)
            dist.append(float(r["distance_mm"]) * 1e-3)
            off.append(float(r.get("offset_mm") or 0.0) * 1e-3)
            cur.append(float(r["current_A"]))
            b.append(float(r["field_mT"]) * 1e-3)
        except (TypeError, ValueError):
            raise ParameterError(f"line {line}", dict(r), "numbers in every column") from None
        coil.append(k)
    return FieldData(
        np.array(coil), np.array(dist), np.array(off), np.array(cur), np.array(b), str(p)
    )


@dataclass
class FieldFit:
    """Core factor of each coil from gaussmeter readings.

    Attributes
    ----------
    core_factors, core_factors_se : ndarray, shape (4,)
        Fitted factor and its standard error (NaN for a coil without readings).
    counts : ndarray, shape (4,)
        Readings per coil.
    measured, predicted : ndarray, shape (n,)
        Field magnitudes, T.
    data : FieldData
        The readings.
    verdict : str
        ``"good"``, ``"fair"`` or ``"poor"``; ``problems`` says why.
    """

    core_factors: NDArray[np.float64]
    core_factors_se: NDArray[np.float64]
    counts: NDArray[np.int64]
    measured: NDArray[np.float64]
    predicted: NDArray[np.float64]
    data: FieldData
    verdict: str
    problems: list[str] = field(default_factory=list)
    labels: tuple[str, ...] = _LABELS

    @property
    def rms_residual(self) -> float:
        """RMS field residual, T."""
        return float(np.sqrt(np.mean((self.measured - self.predicted) ** 2)))

    def to_calibration(self, model_core_factor: float | None = None) -> PlantCalibration:
        """A plant calibration with these core factors (latency and drift not measured: 1 frame, 0)."""
        from magcarrier.control.simulator import physical_core_factor

        cf = physical_core_factor() if model_core_factor is None else model_core_factor
        if not np.all(np.isfinite(self.core_factors)):
            raise ParameterError("field", self.data.source, "readings of all four coils")
        return PlantCalibration(
            core_factors=tuple(self.core_factors),
            model_core_factor=cf,
            latency_frames=1,
            core_factors_se=tuple(self.core_factors_se),
            source={
                "field_readings": self.data.source,
                "method": "gaussmeter: exact coil model (magcarrier.physics.coil.Coil), "
                "scipy.optimize.least_squares on relative residuals",
                "not_measured": "latency (rig default 1 frame), drift, particle",
                "verdict": self.verdict,
                "problems": self.problems,
                "rms_residual_T": self.rms_residual,
            },
        )

    def save(self, path: str | Path) -> Path:
        """Write :meth:`to_calibration` as a calibration file."""
        return self.to_calibration().save(path)


def fit_field(data: FieldData, coil: Any = None) -> FieldFit:
    """Fit each coil's core factor to the readings (module docstring).

    Parameters
    ----------
    data : FieldData
        Readings.
    coil : magcarrier.physics.coil.Coil, optional
        The coil geometry (default the paper's); its own core factor is ignored.
    """
    from dataclasses import replace

    from magcarrier.physics.coil import Coil

    air = replace(coil if coil is not None else Coil(), core_factor=1.0)
    pts = np.stack([data.offset, np.zeros_like(data.offset), data.distance], axis=-1)
    unit = np.linalg.norm(air.field(pts, 1.0), axis=-1)  # |B| per A, T/A
    model_air = unit * np.abs(data.current)
    counts = np.bincount(data.coil, minlength=4)
    weight = 1.0 / np.maximum(np.abs(data.field), 1e-3 * np.max(np.abs(data.field)) + 1e-12)
    present = counts > 0
    idx = np.cumsum(present) - 1  # parameter index of each coil present

    def resid(mu: NDArray[np.float64]) -> NDArray[np.float64]:
        return (mu[idx[data.coil]] * model_air - data.field) * weight

    x0 = np.array(
        [
            np.median(data.field[data.coil == k] / np.maximum(model_air[data.coil == k], 1e-30))
            for k in range(4)
            if present[k]
        ]
    )
    x0 = np.where(np.isfinite(x0) & (x0 > 0), x0, 1.0)
    sol = least_squares(resid, x0, x_scale="jac")
    dof = max(sol.fun.size - sol.x.size, 1)
    s2 = 2.0 * sol.cost / dof
    cov = s2 * np.linalg.pinv(sol.jac.T @ sol.jac)
    mu = np.full(4, np.nan)
    se = np.full(4, np.nan)
    mu[present] = sol.x
    se[present] = np.sqrt(np.maximum(np.diag(cov), 0.0))
    problems: list[str] = []
    absent = [_LABELS[k] for k in range(4) if not present[k]]
    if absent:
        problems.append(f"no readings of coil(s) {', '.join(absent)}")
    few = [_LABELS[k] for k in range(4) if 0 < counts[k] < 3]
    if few:
        problems.append(f"fewer than 3 readings of coil(s) {', '.join(few)}")
    rel = se[present] / mu[present]
    if np.any(rel > 0.05):
        problems.append(f"core factor standard error up to {np.max(rel):.1%}")
    verdict = "good" if not problems else ("poor" if absent else "fair")
    return FieldFit(mu, se, counts, data.field, mu[data.coil] * model_air, data, verdict, problems)
