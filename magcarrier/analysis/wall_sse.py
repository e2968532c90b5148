"""Fig 15's computation: steady-state error near the reservoir wall, PID vs A-NPID.

Goal 0.6 mm from the +x wall (``data/scenes/wall_goal.toml``) where the meniscus acts. "PID"
is the A-NPID of a gain set with the adaptation and τ terms removed, i.e. its *initial*
``k_p, k_i, k_d`` kept fixed ("only the PID gains left", §3.2).

* :class:`Fig15Scenario`, :func:`default_scenarios` — the plant/actuator/sensor variants;
* :func:`fig15` — the SSE of every configuration (all speeds and seeds in one batch), one
  :class:`Fig15Row` each; :func:`find_row`, :func:`is_runaway` and
  :func:`normalized_beats_pid` read those rows;
* :func:`gap_conditions` — the SSE of PID and normalised A-NPID against the meniscus
  strength and the initial ``k_i``: what the paper's gap would need;
* :func:`normalized_sensitivity` — the normalised A-NPID's SSE against ``γ_i`` and ``α``.

Every configuration runs through :func:`magcarrier.control.gain_batches.run_configs`
(configurations sharing batches where they can). The study that runs them is
:mod:`magcarrier.experiments.steady_state`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier import paper
from magcarrier.analysis.gain_sets import gain_set
from magcarrier.control.disturbances import Disturbances, Meniscus, Mismatch, Sampling
from magcarrier.control.gain_batches import run_configs
from magcarrier.control.metrics import M2_TO_MM2, M_TO_UM
from magcarrier.control.simulator import SimResult, System
from magcarrier.planning.shipped import planned
from magcarrier.validation import require, require_int, require_positive

__all__ = [
    "FIG15_GAIN_SETS",
    "FIG15_SPEEDS",
    "RUNAWAY_UM",
    "Fig15Row",
    "Fig15Scenario",
    "default_scenarios",
    "fig15",
    "find_row",
    "gap_conditions",
    "is_runaway",
    "normalized_beats_pid",
    "normalized_sensitivity",
]

FIG15_SPEEDS = paper.EXPERIMENT_SPEEDS
"""The paper's experimental average speeds (Fig 13/15), m/s."""

FIG15_GAIN_SETS = ("hand", "hand_normalized", "tuned")
"""Gain sets of Fig 15: ``data/gains/anpid_<name>.json``."""

RUNAWAY_UM = 5000.0
"""SSE above which a Fig 15 run counts as a runaway (drawn as × at the top), µm."""


@dataclass(frozen=True)
class Fig15Scenario:
    """A plant/actuator/sensor variant of the Fig 15 experiment.

    Parameters
    ----------
    label : str
        Name used in keys, plots and report rows (non-empty).
    model : {"paper", "full"}
        Plant model level.
    core_factor : float or None
        Coil core factor of truth and model (None: the paper's 100).
    current_levels : int
        Current quantisation (255: the rig's 8-bit PWM; 0: continuous).
    meniscus : tuple of bool
        Run with the meniscus on and/or off (non-empty).
    mismatch : Mismatch or None
        The true plant differs from the controller's model (None: no mismatch).
    noise_std : float or None
        Measurement noise, m (None: :func:`fig15`'s ``noise_std``).
    sampling : Sampling or None
        Camera rate and latency (None: ``Sampling()``, 30 fps, one frame).
    brownian : bool
        Brownian motion of the particle.
    """

    label: str
    model: str = "paper"
    core_factor: float | None = None
    current_levels: int = 0
    meniscus: tuple[bool, ...] = (True, False)
    mismatch: Mismatch | None = None
    noise_std: float | None = None
    sampling: Sampling | None = None
    brownian: bool = False

    def __post_init__(self) -> None:
        require(bool(self.label), "label", self.label, "a non-empty string")
        require(self.model in ("paper", "full"), "model", self.model, "'paper' or 'full'")
        require_int("current_levels", self.current_levels, minimum=0, maximum=1_000_000)
        require(
            len(self.meniscus) >= 1 and all(isinstance(m, bool) for m in self.meniscus),
            "meniscus",
            self.meniscus,
            "a non-empty tuple of bool",
        )
        if self.core_factor is not None:
            require_positive("core_factor", self.core_factor)
        if self.noise_std is not None:
            require_positive("noise_std", self.noise_std, allow_zero=True)

    def system(self) -> System:
        """The scenario's :class:`~magcarrier.control.simulator.System`."""
        return System.build(self.model, core_factor=self.core_factor, mismatch=self.mismatch)


def _force_mismatch(fraction: float) -> Mismatch:
    """A mismatch whose true coil force is ``(1 + fraction)`` times the modelled one."""
    return Mismatch(core_factor=float(np.sqrt(1.0 + fraction) - 1.0))


def default_scenarios(quick: bool = False) -> tuple[Fig15Scenario, ...]:
    """The Fig 15 variants.

    Paper model (meniscus on and off); full four-coil model; 8-bit PWM currents at the
    paper's μr = 100 and at the physically estimated core factor; the true coil force
    30 % below and above the controller's model; and a rig-like combination (physical
    core factor, 8-bit PWM, 25 frames/s with two frames of latency, 3 µm noise, force
    30 % low, Brownian motion). ``quick``: the paper model with the meniscus only.
    """
    from magcarrier.control.simulator import physical_core_factor

    if quick:
        return (Fig15Scenario("paper model", meniscus=(True,)),)
    cf = physical_core_factor()
    on = (True,)
    return (
        Fig15Scenario("paper model"),
        Fig15Scenario("full model", model="full", meniscus=on),
        Fig15Scenario("paper model, 8-bit PWM", current_levels=255, meniscus=on),
        Fig15Scenario(
            f"paper model, core {cf:.1f}x, 8-bit PWM",
            core_factor=cf,
            current_levels=255,
            meniscus=on,
        ),
        Fig15Scenario("paper model, true force -30 %", mismatch=_force_mismatch(-0.3), meniscus=on),
        Fig15Scenario("paper model, true force +30 %", mismatch=_force_mismatch(0.3), meniscus=on),
        Fig15Scenario(
            f"rig-like: core {cf:.1f}x, PWM, 25 fps, 2 frames, 3 µm noise, force -30 %",
            core_factor=cf,
            current_levels=255,
            meniscus=on,
            mismatch=_force_mismatch(-0.3),
            noise_std=3e-6,
            sampling=Sampling(fps=25.0, latency_frames=2),
            brownian=True,
        ),
    )


@dataclass(frozen=True)
class Fig15Row:
    """Steady-state error of one configuration at each speed (µm).

    ``sse_um`` and ``ise_mm2s`` are means over the noise seeds, ``sse_sd_um`` the standard
    deviation of the SSE across them; ``reached`` holds for every seed, ``diverged`` for
    any.
    """

    scenario: str
    gains: str
    controller: str
    meniscus: bool
    speeds: tuple[float, ...]
    sse_um: tuple[float, ...]
    ise_mm2s: tuple[float, ...]
    reached: tuple[bool, ...]
    diverged: tuple[bool, ...]
    sse_sd_um: tuple[float, ...] = ()


def _floats(x: NDArray) -> tuple[float, ...]:
    return tuple(float(v) for v in x)


def fig15(
    *,
    speeds: Sequence[float] = FIG15_SPEEDS,
    gain_sets: Sequence[str] = FIG15_GAIN_SETS,
    scenarios: Sequence[Fig15Scenario] | None = None,
    noise_std: float = 1e-6,
    settle_time: float = 3.0,
    seed: int = 0,
    n_seeds: int = 1,
) -> tuple[Any, np.ndarray, list[Fig15Row], dict[str, SimResult]]:
    """Run the Fig 15 comparison (all speeds and seeds of one configuration in one batch).

    For every scenario, gain set and meniscus setting the A-NPID of the gain set and the
    PID made of its linear part (same ``tf, k_p, k_i, k_d``; adaptation and τ terms off)
    run on the same noise. Gain sets with the same linear part share one PID run.

    Parameters
    ----------
    speeds : sequence of float
        Average speeds along the planned path, m/s.
    gain_sets : sequence of str
        Names of ``data/gains/anpid_<name>.json``.
    scenarios : sequence of Fig15Scenario, optional
        Default :func:`default_scenarios`.
    noise_std : float
        Measurement noise where the scenario does not set it, m.
    settle_time : float
        Time held at the goal after the reference ends, s (the SSE is the mean distance
        to the goal over its last 1 s).
    seed : int
        First noise seed; every configuration runs on the same seeds.
    n_seeds : int
        Seeds ``seed .. seed + n_seeds - 1`` per speed (>= 1); the SSE is their mean.

    Returns
    -------
    scene, path, rows, runs
        The wall scene, its path, one :class:`Fig15Row` per configuration, and the runs
        keyed ``"<scenario>/<gains>/<controller>/<meniscus on|off>"`` (batch of
        ``len(speeds)·n_seeds``, speed-major: run ``j`` has speed ``j // n_seeds``).
    """
    from magcarrier.planning.trajectory import Trajectory

    scene, path = planned("wall_goal")
    n_seeds = require_int("n_seeds", n_seeds, minimum=1, maximum=1000)
    trajs = [Trajectory.from_path(path, speed=v) for v in speeds for _ in range(n_seeds)]
    seeds = [seed + i for _ in speeds for i in range(n_seeds)]
    shape = (len(speeds), n_seeds)
    rows, runs = [], {}
    for sc in scenarios if scenarios is not None else default_scenarios():
        system = sc.system()
        for men in sc.meniscus:
            dist = Disturbances(
                meniscus=Meniscus() if men else None,
                noise_std=noise_std if sc.noise_std is None else sc.noise_std,
                current_levels=sc.current_levels,
                brownian=sc.brownian,
            )
            configs: dict[tuple[str, str], dict[str, Any]] = {}
            for gains in gain_sets:
                for kind in ("pid", "anpid"):
                    configs[gains, kind] = gain_set(gains, kind)
            results = run_configs(configs, trajs, system, sc.sampling, dist, seeds, settle_time)
            for (gains, kind), res in results.items():
                m = res.metrics(scene)
                runs[f"{sc.label}/{gains}/{kind}/{'on' if men else 'off'}"] = res
                sse = (m.sse * M_TO_UM).reshape(shape)
                ise = (m.ise.sum(axis=1) * M2_TO_MM2).reshape(shape)
                rows.append(Fig15Row(
                    sc.label, gains, kind, men, tuple(float(v) for v in speeds),
                    _floats(sse.mean(axis=1)), _floats(ise.mean(axis=1)),
                    tuple(bool(v) for v in m.reached.reshape(shape).all(axis=1)),
                    tuple(bool(v) for v in res.info["diverged"].reshape(shape).any(axis=1)),
                    _floats(sse.std(axis=1)),
                ))  # fmt: skip
    return scene, path, rows, runs


Sensitivity = list[tuple[float, float, tuple[float, ...]]]
Gap = list[tuple[float, float, tuple[float, ...], tuple[float, ...]]]


def _paper_wall_sse(
    configs: dict[tuple[str, str], dict[str, Any]],
    speeds: Sequence[float],
    dist: Disturbances,
    seed: int,
    settle_time: float,
) -> dict[tuple[str, str], tuple[float, ...]]:
    """SSE (µm, per speed) of each configuration on the paper model's wall path, one seed."""
    from magcarrier.planning.trajectory import Trajectory

    scene, path = planned("wall_goal")
    trajs = [Trajectory.from_path(path, speed=v) for v in speeds]
    res = run_configs(configs, trajs, System.build("paper"), None, dist, [seed] * len(trajs), settle_time)  # fmt: skip
    return {k: tuple(float(v) for v in r.metrics(scene).sse * M_TO_UM) for k, r in res.items()}


def normalized_sensitivity(
    *,
    gamma_scales: Sequence[float] = (0.2, 1.0, 5.0),
    alphas: Sequence[float] = (1e-14, 1e-12, 1e-10),
    speeds: Sequence[float] = FIG15_SPEEDS,
    noise_std: float = 1e-6,
    settle_time: float = 3.0,
    seed: int = 0,
) -> Sensitivity:
    """SSE of the normalised A-NPID near the wall against its ``γ_i`` and ``α``.

    Paper model, meniscus on; ``anpid_hand_normalized.json`` with every ``γ_i`` times a
    scale and the regulariser ``α`` replaced (all scales of one ``α`` in one batch).

    Returns
    -------
    list of (gamma_scale, alpha, sse_um per speed)
    """
    dist = Disturbances(meniscus=Meniscus(), noise_std=noise_std)
    base = gain_set("hand_normalized")
    configs = {
        (f"{g:g}/{a:g}", "anpid"): {
            **base,
            "alpha": float(a),
            **{f"gamma{i}": float(base.get(f"gamma{i}", 0.0)) * g for i in (1, 2, 3)},
        }
        for g in gamma_scales
        for a in alphas
    }
    sse = _paper_wall_sse(configs, speeds, dist, seed, settle_time)
    return [
        (float(g), float(a), sse[f"{g:g}/{a:g}", "anpid"]) for g in gamma_scales for a in alphas
    ]


def gap_conditions(
    *,
    strengths: Sequence[float] = (1.0, 3.0, 10.0),
    kis: Sequence[float] = (0.2, 0.05, 0.02),
    speeds: Sequence[float] = FIG15_SPEEDS,
    noise_std: float = 1e-6,
    settle_time: float = 3.0,
    seed: int = 0,
) -> Gap:
    """What the paper's Fig 15 gap needs: SSE against meniscus strength and ``k_i``.

    Paper model; the hand gain set with its initial ``k_i`` replaced, as a PID (fixed
    gains) and as the normalised A-NPID (``anpid_hand_normalized.json``), both from the
    same ``k_p, k_i, k_d``, with the meniscus force scaled by ``strength``.

    Returns
    -------
    list of (strength, ki, PID sse_um per speed, A-NPID sse_um per speed)
        ``ki`` in loop units (1/s²).
    """
    norm = gain_set("hand_normalized")
    configs = {}
    for ki in kis:
        configs[f"{ki:g}", "pid"] = {**gain_set("hand_normalized", "pid"), "ki": float(ki)}
        configs[f"{ki:g}", "anpid"] = {**norm, "ki": float(ki)}
    out = []
    for strength in strengths:
        dist = Disturbances(meniscus=Meniscus(strength=float(strength)), noise_std=noise_std)
        sse = _paper_wall_sse(configs, speeds, dist, seed, settle_time)
        out += [(float(strength), float(ki), sse[f"{ki:g}", "pid"], sse[f"{ki:g}", "anpid"]) for ki in kis]  # fmt: skip
    return out


def find_row(
    rows: Sequence[Fig15Row], scenario: str, gains: str, controller: str, meniscus: bool = True
) -> Fig15Row | None:
    """The row of one configuration.

    Parameters
    ----------
    rows : sequence of Fig15Row
    scenario, gains, controller : str
        Scenario label, gain set (``"hand"``, ``"hand_normalized"``, ``"tuned"``) and
        controller (``"pid"`` or ``"anpid"``).
    meniscus : bool
        Meniscus on or off.

    Returns
    -------
    Fig15Row or None
        ``None`` when that configuration was not run.
    """
    key = (scenario, gains, controller, meniscus)
    return next((r for r in rows if (r.scenario, r.gains, r.controller, r.meniscus) == key), None)


def is_runaway(row: Fig15Row) -> bool:
    """Whether the loop ran away.

    Parameters
    ----------
    row : Fig15Row

    Returns
    -------
    bool
        ``True`` when any run diverged or any SSE exceeds :data:`RUNAWAY_UM` (µm).
    """
    return any(row.diverged) or max(row.sse_um) > RUNAWAY_UM


def normalized_beats_pid(rows: Sequence[Fig15Row], scenario: str) -> bool:
    """Whether in ``scenario``, meniscus on, the normalised A-NPID holds (no runaway) with an
    SSE below the hand PID's at every speed: the direction of the paper's claim (``False``
    when either was not run)."""
    pid = find_row(rows, scenario, "hand", "pid")
    anpid = find_row(rows, scenario, "hand_normalized", "anpid")
    return (
        pid is not None
        and anpid is not None
        and not is_runaway(anpid)
        and all(a < p for a, p in zip(anpid.sse_um, pid.sse_um, strict=True))
    )
