"""Coil calibration: coil currents ↔ PWM duties of the L298N drivers.

Each coil (about 6 Ω, paper §2.1) is driven by one channel of an L298N H-bridge
from a DC supply, its enable pin switched by the firmware's PWM. The PWM
frequency (≈490 Hz on the Uno's timers, ≈1 kHz on pins 5/6) is well above the
coil's L/R corner, so the coil current is the average voltage over the coil
divided by its resistance:

.. math::

    I = d\\,(V_s - V_{drop}(I)) / R, \\qquad V_{drop}(I) = V_0 + R_{d} I,

where the L298N's saturation drop (source plus sink transistor) is modelled as
a fixed part ``V_0`` and a resistive part ``R_d`` (the datasheet gives a total
of about 1.8 V at 1 A and 3.2 V at 2 A typical, hence the defaults ``V_0 = 0.4 V``,
``R_d = 1.4 Ω``). With the firmware spec's 15 V supply and its duty cap of
0.8 (``rig/protocol/protocol.toml``: ``2 A · 6 Ω / 15 V``, which ignores the drop)
a 6 Ω coil reaches 1.64 A at the cap (:meth:`CoilCalibration.from_spec`). Both directions are closed
forms:

.. math::

    d = \\frac{I R}{V_s - V_0 - R_d I}, \\qquad I = \\frac{d (V_s - V_0)}{R + d R_d}.

A measured rig replaces the defaults with its own numbers (supply voltage,
each coil's resistance, the drop at two currents).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.validation import (
    ParameterError,
    require,
    require_finite_array,
    require_in_range,
    require_positive,
)

__all__ = ["CoilCalibration"]


@dataclass(frozen=True)
class CoilCalibration:
    """Current → duty conversion for the four coils (order ``(+x, -x, +y, -y)``).

    Parameters
    ----------
    supply_voltage : float
        Driver supply voltage ``V_s``, V.
    coil_resistance : float or tuple of 4 float
        Series resistance of each coil (with its wiring), Ω. The paper measured
        about 6 Ω.
    driver_drop_v : float
        Fixed part ``V_0`` of the L298N's saturation drop (both transistors), V.
    driver_drop_ohm : float
        Current-proportional part ``R_d`` of that drop, Ω.
    max_duty : float
        Largest duty the host sends (the firmware caps it again), in (0, 1].
    """

    supply_voltage: float = 15.0
    coil_resistance: float | tuple[float, float, float, float] = 6.0
    driver_drop_v: float = 0.4
    driver_drop_ohm: float = 1.4
    max_duty: float = 1.0

    def __post_init__(self) -> None:
        require_positive("supply_voltage", self.supply_voltage)
        try:
            r = np.asarray(self.coil_resistance, dtype=float)
        except (TypeError, ValueError):
            r = np.array([np.nan])
        require(
            r.shape in ((), (4,)) and bool(np.all(np.isfinite(r)) and np.all(r > 0)),
            "coil_resistance",
            self.coil_resistance,
            "> 0 (one value or four)",
        )
        require_positive("driver_drop_v", self.driver_drop_v, allow_zero=True)
        require_positive("driver_drop_ohm", self.driver_drop_ohm, allow_zero=True)
        require(
            self.driver_drop_v < self.supply_voltage,
            "driver_drop_v",
            self.driver_drop_v,
            f"< supply_voltage ({self.supply_voltage})",
        )
        require_in_range("max_duty", self.max_duty, 0.0, 1.0, lo_open=True)

    @property
    def resistance(self) -> NDArray[np.float64]:
        """Coil resistances, shape (4,), Ω."""
        return np.broadcast_to(np.asarray(self.coil_resistance, dtype=float), (4,)).copy()

    @property
    def max_current(self) -> NDArray[np.float64]:
        """Current reached at ``max_duty`` per coil, shape (4,), A."""
        return self.currents(np.full(4, self.max_duty))

    def duties(self, currents: ArrayLike, *, clip: bool = True) -> NDArray[np.float64]:
        """PWM duties that drive the given coil currents.

        Parameters
        ----------
        currents : array_like, shape (..., 4)
            Coil currents, A, each >= 0 (the drivers run every coil in the
            same direction, so a coil only pulls).
        clip : bool
            Clip to ``[0, max_duty]`` (a current above :attr:`max_current`
            gives ``max_duty``); with ``False`` an unreachable current raises.

        Returns
        -------
        ndarray, shape (..., 4)
            Duties in ``[0, max_duty]``.

        Raises
        ------
        ParameterError
            On negative or non-finite currents, a last axis other than 4, or
            (``clip=False``) an unreachable current.
        """
        i = require_finite_array("currents", currents)
        require(i.ndim >= 1 and i.shape[-1] == 4, "currents", i, "an array of shape (..., 4)")
        require(bool(np.all(i >= 0)), "currents", i, ">= 0 A (coils only pull)")
        r = self.resistance
        headroom = self.supply_voltage - self.driver_drop_v - self.driver_drop_ohm * i
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.where(headroom > 0, i * r / np.where(headroom > 0, headroom, 1.0), np.inf)
        if not clip and np.any(d > self.max_duty * (1 + 1e-12)):
            raise ParameterError(
                "currents", i, f"<= max_current ({np.array2string(self.max_current)} A)"
            )
        return np.clip(d, 0.0, self.max_duty)

    def currents(self, duties: ArrayLike) -> NDArray[np.float64]:
        """Coil currents driven by the given duties (inverse of :meth:`duties`).

        Parameters
        ----------
        duties : array_like, shape (..., 4)
            PWM duties in [0, 1].

        Returns
        -------
        ndarray, shape (..., 4)
            Currents, A.
        """
        d = require_finite_array("duties", duties)
        require(d.ndim >= 1 and d.shape[-1] == 4, "duties", d, "an array of shape (..., 4)")
        require(bool(np.all((d >= 0) & (d <= 1))), "duties", d, "in [0, 1]")
        return (
            d
            * (self.supply_voltage - self.driver_drop_v)
            / (self.resistance + d * self.driver_drop_ohm)
        )

    @classmethod
    def from_spec(cls, **overrides: float) -> CoilCalibration:
        """The calibration matching the firmware's spec (supply, coil resistance, duty cap).

        Parameters
        ----------
        **overrides
            Fields to set differently (e.g. a measured ``driver_drop_v``).
        """
        from magcarrier.rig.link.protocol import SPEC

        lim = SPEC.limits
        params: dict = {
            "supply_voltage": float(lim["supply_voltage_v"]),
            "coil_resistance": float(lim["coil_resistance_ohm"]),
            "max_duty": SPEC.hard_max_duty / lim["duty_full_scale"],
        }
        params.update(overrides)
        return cls(**params)

    def to_dict(self) -> dict:
        """The parameters as a JSON-able dict (for a dataset's metadata)."""
        d = asdict(self)
        if isinstance(d["coil_resistance"], tuple):
            d["coil_resistance"] = list(d["coil_resistance"])
        return d
