"""Plants drawn from stated priors: what a comparison of controllers is averaged over.

An interval over noise seeds alone says how repeatable one plant is, not whether one
controller beats another on the plants a user would meet. :class:`PlantPrior` states the
priors of the properties a rig's user does not know exactly; :func:`draw_plants` samples
them with a fixed seed, and each :class:`PlantDraw` builds the true
:class:`~magcarrier.control.simulator.System`, its :class:`Sampling` and its
:class:`Disturbances`. A paired comparison runs every controller on the same draws
(:func:`magcarrier.analysis.statistics.paired_difference`).

The priors, and why:

* **force error** (uniform, default ±30 %): the true magnetic force over the modelled one —
  the core factor (the paper's bare μr against a demagnetised steel core), the
  susceptibility and the Eq 9 fit are each uncertain by tens of percent; the rig
  calibration measures coil factors to about 0.1 % only once it is run;
* **drag error** (uniform, default ±20 %): the fluid's viscosity, which falls ~2.4 %/K
  near 20 °C (a lab 5-8 K off nominal) — a drag error no force calibration sees;
* **meniscus strength** (log-uniform, default ×0.5-×2): the wall meniscus's slope depends
  on the fill level and contact angle, neither controlled;
* **latency** (uniform over the listed frames, default 1 or 2): the camera-to-command
  delay of a real rig varies with exposure and processing.

Examples
--------
>>> draws = draw_plants(PlantPrior(), n=3, seed=0)
>>> len(draws), draws[0].index
(3, 0)
>>> draws == draw_plants(PlantPrior(), n=3, seed=0)  # reproducible
True
>>> system = draws[0].system()
>>> type(system.plant).__name__
'PaperPlant'
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from magcarrier.control.disturbances import Disturbances, Meniscus, Mismatch, Sampling
from magcarrier.validation import ParameterError, require, require_int

if TYPE_CHECKING:  # pragma: no cover
    from magcarrier.control.simulator import System

__all__ = ["PlantDraw", "PlantPrior", "draw_plants"]


def _interval(name: str, lo_hi: tuple[float, float], *, lo_min: float) -> None:
    lo, hi = lo_hi
    if not (math.isfinite(lo) and math.isfinite(hi) and lo_min < lo <= hi):
        raise ParameterError(name, lo_hi, f"(lo, hi) with {lo_min} < lo <= hi, finite")


@dataclass(frozen=True)
class PlantPrior:
    """Priors of the plant properties a comparison is averaged over.

    Parameters
    ----------
    force_error : (float, float)
        Uniform range of ``F_true / F_model − 1`` (each > −1).
    drag_error : (float, float)
        Uniform range of ``η_true / η_model − 1`` (each > −1).
    meniscus : (float, float)
        Log-uniform range of the meniscus strength factor (each > 0).
    latency_frames : tuple of int
        Latencies drawn with equal probability (each 0-10 frames).
    model : {"paper", "full"}
        The plant model level of every draw.
    fps : float
        Camera rate of every draw, frames/s.

    Raises
    ------
    ParameterError
        On an empty or inverted range, or a value outside its domain.
    """

    force_error: tuple[float, float] = (-0.3, 0.3)
    drag_error: tuple[float, float] = (-0.2, 0.2)
    meniscus: tuple[float, float] = (0.5, 2.0)
    latency_frames: tuple[int, ...] = (1, 2)
    model: str = "paper"
    fps: float = 30.0

    def __post_init__(self) -> None:
        _interval("force_error", self.force_error, lo_min=-1.0)
        _interval("drag_error", self.drag_error, lo_min=-1.0)
        _interval("meniscus", self.meniscus, lo_min=0.0)
        require(len(self.latency_frames) > 0, "latency_frames", self.latency_frames, "non-empty")
        for lat in self.latency_frames:
            require_int("latency_frames", lat, minimum=0, maximum=10)
        require(self.model in ("paper", "full"), "model", self.model, "'paper' or 'full'")
        require(math.isfinite(self.fps) and 1 <= self.fps <= 1000, "fps", self.fps, "in [1, 1000]")

    @property
    def varies(self) -> bool:
        """Whether the draws differ as plants (some range has width, or several latencies).

        Without spread every draw is one plant and differs from the others in its noise
        seed only: a paired comparison over them is over noise seeds, not plants.
        """
        ranges = (self.force_error, self.drag_error, self.meniscus)
        return any(lo != hi for lo, hi in ranges) or len(set(self.latency_frames)) > 1

    def describe(self) -> str:
        """The priors in one line, for a report's set-up.

        Returns
        -------
        str
        """
        f, d, m = self.force_error, self.drag_error, self.meniscus
        lat = "/".join(str(x) for x in self.latency_frames)
        return (
            f"force error U[{f[0] * 100:+g} %, {f[1] * 100:+g} %], drag error "
            f"U[{d[0] * 100:+g} %, {d[1] * 100:+g} %], meniscus ×logU[{m[0]:g}, {m[1]:g}], "
            f"latency {lat} frames, {self.model} model at {self.fps:g} fps"
        )


@dataclass(frozen=True)
class PlantDraw:
    """One plant drawn from a :class:`PlantPrior`.

    Parameters
    ----------
    index : int
        Its place in the draw (the pairing key of a comparison).
    force_error, drag_error : float
        Fractions (see :class:`PlantPrior`).
    meniscus : float
        Meniscus strength factor.
    latency_frames : int
        Frames of latency.
    model : str
        ``"paper"`` or ``"full"``.
    fps : float
        Camera rate, frames/s.
    """

    index: int
    force_error: float
    drag_error: float
    meniscus: float
    latency_frames: int
    model: str = "paper"
    fps: float = 30.0

    def system(self) -> System:
        """The true system: the nominal model with this draw's force and drag errors.

        Returns
        -------
        magcarrier.control.simulator.System
        """
        # lazy: the simulator pulls in the compiled kernel
        from magcarrier.control.simulator import System

        # the force error enters through the core factor: F ∝ B² ∝ (1 + core_factor)²
        mm = Mismatch(
            core_factor=float(np.sqrt(1.0 + self.force_error) - 1.0), viscosity=self.drag_error
        )
        return System.build(self.model, mismatch=mm)

    def sampling(self, substeps: int = 4) -> Sampling:
        """The draw's camera rate and latency.

        Parameters
        ----------
        substeps : int
            Plant steps per frame.

        Returns
        -------
        Sampling
        """
        return Sampling(fps=self.fps, substeps=substeps, latency_frames=self.latency_frames)

    def disturbances(
        self, *, meniscus: bool = True, noise_std: float = 1e-6, brownian: bool = False
    ) -> Disturbances:
        """The draw's disturbances.

        Parameters
        ----------
        meniscus : bool
            The wall meniscus on (at this draw's strength) or off.
        noise_std : float
            Position noise of the camera, m.
        brownian : bool
            Brownian motion of the particle.

        Returns
        -------
        Disturbances
        """
        return Disturbances(
            meniscus=Meniscus(strength=self.meniscus) if meniscus else None,
            noise_std=noise_std,
            brownian=brownian,
        )

    def label(self) -> str:
        """A short description, e.g. ``"F +12 %, η −5 %, meniscus ×1.3, 2 frames"``.

        Returns
        -------
        str
        """
        return (
            f"F {self.force_error * 100:+.0f} %, η {self.drag_error * 100:+.0f} %, "
            f"meniscus ×{self.meniscus:.2g}, {self.latency_frames} frame"
            + ("s" if self.latency_frames != 1 else "")
        )


def draw_plants(prior: PlantPrior, n: int, seed: int = 0) -> tuple[PlantDraw, ...]:
    """``n`` plants from ``prior``, reproducibly.

    Parameters
    ----------
    prior : PlantPrior
    n : int
        Number of draws (1-10,000).
    seed : int
        Seed of :func:`numpy.random.default_rng` (≥ 0).

    Returns
    -------
    tuple of PlantDraw
        Indexed 0 … n−1.

    Raises
    ------
    ParameterError
        On ``n`` or ``seed`` out of range.
    """
    require_int("n", n, minimum=1, maximum=10_000)
    require_int("seed", seed, minimum=0)
    rng = np.random.default_rng(seed)
    f = rng.uniform(*prior.force_error, size=n)
    d = rng.uniform(*prior.drag_error, size=n)
    m = np.exp(rng.uniform(np.log(prior.meniscus[0]), np.log(prior.meniscus[1]), size=n))
    lat = rng.choice(np.asarray(prior.latency_frames), size=n)
    return tuple(
        PlantDraw(i, float(f[i]), float(d[i]), float(m[i]), int(lat[i]), prior.model, prior.fps)
        for i in range(n)
    )
