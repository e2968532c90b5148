"""A rig's plant calibration: what ``magcarrier rig calibrate`` measures, as a JSON file.

The calibration describes how the real plant differs from the controller's model
(:func:`magcarrier.rig.run.session.rig_system`, the four-coil model at one core factor):

* ``core_factors`` (4,): the *effective* core factor of each coil, order
  ``(+x, −x, +y, −y)``: the core factor that, with the model's particle, gives the
  particle speed measured under that coil. From the particle's motion alone only the
  ratio force/drag is identifiable, so the particle's own deviations (its
  susceptibility, its size) are folded into these factors; coil ``k``'s force is
  ``(core_factors[k] / model_core_factor)²`` times the model's;
* ``latency_frames``: frames between a command and the first frame that shows its
  effect, beyond the one frame the loop needs anyway (the camera's latency);
* a slow ``drift`` velocity field over the region:
  ``v(x) = drift_velocity + drift_gradient · x + drift_cubic ∘ x³`` (m/s, 1/s,
  1/(m²·s)): flow, and the meniscus (odd in each axis, like ``sinh(x/ℓc)``);
* ``particle_radius`` from the detected image radius (if the camera scale is
  known independently), m.

Every value has its standard error (``*_se``); the file also names the dataset it
came from, the protocol and the fit's quality verdict.

:class:`CalibratedCoils` puts a calibration between the controller's model and the
coil drivers: the loop's currents are *model-equivalent* currents (the current that
would give the model's force), converted to each coil's physical current by its gain
``core_factors[k] / model_core_factor``, so the same controller, allocation and
force-driven tracker run unchanged on the calibrated rig.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.artifacts import write_json_atomic
from magcarrier.rig.link.coil_calibration import CoilCalibration
from magcarrier.validation import ParameterError, require, require_int, require_positive

__all__ = ["FORMAT", "CalibratedCoils", "PlantCalibration", "load_calibration"]

FORMAT = "magcarrier-plant-calibration/1"
"""The ``format`` field of a calibration file."""


def _vector(name: str, value: ArrayLike, n: int, *, positive: bool = False) -> tuple[float, ...]:
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ParameterError(name, value, f"{n} numbers") from None
    require(v.size == n and bool(np.all(np.isfinite(v))), name, value, f"{n} finite numbers")
    if positive:
        require(bool(np.all(v > 0)), name, value, "> 0")
    return tuple(float(x) for x in v)


@dataclass(frozen=True)
class PlantCalibration:
    """How the rig's plant differs from the controller's model (see the module docstring).

    Parameters
    ----------
    core_factors : array_like, shape (4,)
        Effective core factor of each coil (+x, −x, +y, −y), 1, > 0.
    model_core_factor : float
        The model's core factor the gains are relative to, 1, > 0.
    latency_frames : int
        Camera latency, frames, 0-10.
    drift_velocity : array_like, shape (2,)
        Drift velocity at the centre, m/s.
    drift_gradient : array_like, shape (2, 2)
        ``∂v_i/∂x_j`` of the drift, 1/s.
    drift_cubic : array_like, shape (2,)
        Cubic term per axis ``(c_x, c_y)``: ``v_i += c_i x_i³``, 1/(m²·s).
    core_factors_se, drift_velocity_se, drift_gradient_se : array_like, optional
        Standard errors, same units and shapes (None: not measured).
    particle_radius, particle_radius_se : float, optional
        Particle radius from the image, m.
    source : dict
        Provenance: dataset, protocol, fit settings, quality verdict.
    """

    core_factors: tuple[float, ...]
    model_core_factor: float
    latency_frames: int = 0
    drift_velocity: tuple[float, ...] = (0.0, 0.0)
    drift_gradient: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    drift_cubic: tuple[float, ...] = (0.0, 0.0)
    core_factors_se: tuple[float, ...] | None = None
    drift_velocity_se: tuple[float, ...] | None = None
    drift_gradient_se: tuple[float, ...] | None = None
    drift_cubic_se: tuple[float, ...] | None = None
    particle_radius: float | None = None
    particle_radius_se: float | None = None
    source: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "core_factors", _vector("core_factors", self.core_factors, 4, positive=True))
        require_positive("model_core_factor", self.model_core_factor)
        s(
            self,
            "latency_frames",
            require_int("latency_frames", self.latency_frames, minimum=0, maximum=10),
        )
        s(self, "drift_velocity", _vector("drift_velocity", self.drift_velocity, 2))
        s(self, "drift_gradient", _vector("drift_gradient", self.drift_gradient, 4))
        s(self, "drift_cubic", _vector("drift_cubic", self.drift_cubic, 2))
        optional = (
            ("core_factors_se", 4),
            ("drift_velocity_se", 2),
            ("drift_gradient_se", 4),
            ("drift_cubic_se", 2),
        )
        for name, n in optional:
            if getattr(self, name) is not None:
                s(self, name, _vector(name, getattr(self, name), n))
        if self.particle_radius is not None:
            require_positive("particle_radius", self.particle_radius)

    @property
    def gains(self) -> NDArray[np.float64]:
        """Field gain of each coil against the model, ``core_factors / model_core_factor``, (4,)."""
        return np.asarray(self.core_factors) / self.model_core_factor

    def drift(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Drift velocity at ``xy`` (..., 2) m, m/s, shape (..., 2)."""
        p = np.asarray(xy, dtype=float)
        a = np.asarray(self.drift_gradient).reshape(2, 2)
        return np.asarray(self.drift_velocity) + p @ a.T + np.asarray(self.drift_cubic) * p**3

    @property
    def has_drift(self) -> bool:
        """True when the drift field is not zero."""
        return any(self.drift_velocity) or any(self.drift_gradient) or any(self.drift_cubic)

    def coils(self, base: CoilCalibration | None = None) -> CalibratedCoils:
        """The coil drivers with this calibration's per-coil gains (:class:`CalibratedCoils`)."""
        b = base if base is not None else CoilCalibration.from_spec()
        return CalibratedCoils(**asdict(b), gains=tuple(self.gains))

    # -- JSON ----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The calibration as a JSON-able document with units."""

        def q(value: Any, se: Any, unit: str, description: str) -> dict[str, Any]:
            return {
                "value": list(value) if isinstance(value, tuple) else value,
                "se": list(se) if isinstance(se, tuple) else se,
                "unit": unit,
                "description": description,
            }

        return {
            "format": FORMAT,
            "core_factors": q(
                self.core_factors,
                self.core_factors_se,
                "1",
                "effective core factor per coil (+x, -x, +y, -y), model particle",
            ),
            "model_core_factor": q(self.model_core_factor, None, "1", "the model's core factor"),
            "latency_frames": q(self.latency_frames, None, "frames", "camera latency"),
            "drift_velocity": q(
                self.drift_velocity, self.drift_velocity_se, "m/s", "drift at the centre"
            ),
            "drift_gradient": q(
                self.drift_gradient,
                self.drift_gradient_se,
                "1/s",
                "dv/dx row-major (dvx/dx, dvx/dy, dvy/dx, dvy/dy)",
            ),
            "drift_cubic": q(
                self.drift_cubic, self.drift_cubic_se, "1/(m^2 s)", "v_i += c_i x_i^3 (x, y)"
            ),
            "particle_radius": q(
                self.particle_radius, self.particle_radius_se, "m", "from the detected radius"
            ),
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PlantCalibration:
        """Read :meth:`to_dict`'s document (ParameterError naming what is wrong)."""
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise ParameterError("format", got, f"{FORMAT!r} (a calibration file)")

        def v(key: str, part: str = "value", default: Any = None) -> Any:
            item = d.get(key)
            if item is None:
                return default
            if not isinstance(item, dict):
                raise ParameterError(key, item, "an object with 'value' and 'se'")
            val = item.get(part, default)
            return tuple(val) if isinstance(val, list) else val

        if "core_factors" not in d or "model_core_factor" not in d:
            raise ParameterError("core_factors", None, "present in the calibration file")
        return cls(
            core_factors=v("core_factors"),
            model_core_factor=v("model_core_factor"),
            latency_frames=v("latency_frames", default=0),
            drift_velocity=v("drift_velocity", default=(0.0, 0.0)),
            drift_gradient=v("drift_gradient", default=(0.0, 0.0, 0.0, 0.0)),
            drift_cubic=v("drift_cubic", default=(0.0, 0.0)),
            core_factors_se=v("core_factors", "se"),
            drift_velocity_se=v("drift_velocity", "se"),
            drift_gradient_se=v("drift_gradient", "se"),
            drift_cubic_se=v("drift_cubic", "se"),
            particle_radius=v("particle_radius"),
            particle_radius_se=v("particle_radius", "se"),
            source=dict(d.get("source") or {}),
        )

    def save(self, path: str | Path) -> Path:
        """Write the calibration file atomically; returns its path."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(p, self.to_dict())
        return p


def load_calibration(path: str | Path) -> PlantCalibration:
    """Read a calibration file.

    Raises
    ------
    ParameterError
        When the file is missing, not JSON, or not a valid calibration.
    """
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ParameterError("calibration", str(path), f"a readable JSON file ({err})") from None
    return PlantCalibration.from_dict(data)


@dataclass(frozen=True)
class CalibratedCoils(CoilCalibration):
    """Coil drivers seen through a plant calibration: currents are model-equivalent.

    ``duties(I)`` drives the physical current ``I / gains`` and ``currents(d)``
    returns ``gains ·`` the physical current, so coil ``k`` at model-equivalent
    current ``I`` gives the force the model predicts at ``I``.

    Parameters
    ----------
    gains : tuple of 4 floats
        Field gain of each coil against the model (:attr:`PlantCalibration.gains`), > 0.
    """

    gains: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "gains", _vector("gains", self.gains, 4, positive=True))

    def duties(self, currents: ArrayLike, *, clip: bool = True) -> NDArray[np.float64]:
        """Duties for model-equivalent ``currents`` (..., 4) A (see the class docstring)."""
        i = np.asarray(currents, dtype=float)
        return super().duties(i / np.asarray(self.gains), clip=clip)

    def currents(self, duties: ArrayLike) -> NDArray[np.float64]:
        """Model-equivalent currents of ``duties`` (..., 4), A."""
        return super().currents(duties) * np.asarray(self.gains)

    def to_dict(self) -> dict:
        """Parameters, with the gains and a note that currents are model-equivalent."""
        d = super().to_dict()
        d["gains"] = list(self.gains)
        d["currents_are"] = "model-equivalent (physical current x gain)"
        return d
