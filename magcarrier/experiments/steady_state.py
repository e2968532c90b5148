"""Fig 15: steady-state error near the reservoir wall, PID vs A-NPID.

Goal 0.6 mm from the +x wall (``data/scenes/wall_goal.toml``) where the meniscus acts, at
the paper's experimental average speeds (:data:`magcarrier.paper.EXPERIMENT_SPEEDS`), for
three gain sets (hand gains with the paper's MIT rule, the same hand gains with the
normalised MIT rule, DE-tuned gains), meniscus on and off, 1 µm measurement noise, 30 fps,
one frame latency, and plant/actuator variants (:func:`default_scenarios`: full four-coil
model, 8-bit PWM currents, model mismatch, a rig-like combination). "PID" is the same
controller with the adaptation and τ terms removed, i.e. the A-NPID's *initial*
``k_p, k_i, k_d`` kept fixed ("only the PID gains left", §3.2).

* :func:`fig15` — the SSE of every configuration (all speeds and seeds in one batch);
* :func:`gap_conditions` — the SSE of PID and normalised A-NPID against the meniscus
  strength and the initial ``k_i``: what the paper's gap would need;
* :func:`normalized_sensitivity` — the normalised A-NPID's SSE against ``γ_i`` and ``α``;
* :func:`wall_meniscus` — the meniscus at the wall goal in closed-form terms.

:func:`run` (``Params`` → :class:`Result`) runs them; :func:`section`, :func:`tables`,
:func:`figures` and :func:`summary` report the result (beside
:data:`magcarrier.paper.paper.FIG15_PAPER_SSE_UM`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier import paper
from magcarrier.control.disturbances import (
    Disturbances,
    Meniscus,
    Mismatch,
    Sampling,
    apparent_weight,
)
from magcarrier.control.metrics import M2_TO_MM2, M_TO_UM
from magcarrier.control.simulator import SimResult, System, physical_core_factor, simulate
from magcarrier.control.tuning import controller_from_gains
from magcarrier.experiments._common import gain_set, planned
from magcarrier.reporting.report import Row
from magcarrier.validation import (
    require,
    require_int,
    require_positive,
    require_positive_array,
)

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = [
    "FIG15_GAIN_SETS",
    "FIG15_SPEEDS",
    "GAIN_LABELS",
    "RUNAWAY_UM",
    "Fig15Row",
    "Fig15Scenario",
    "Params",
    "Result",
    "WallMeniscus",
    "default_scenarios",
    "fig15",
    "figures",
    "find_row",
    "gap_conditions",
    "is_runaway",
    "normalized_sensitivity",
    "per_speed_note",
    "run",
    "run_configs",
    "section",
    "sse_range",
    "summary",
    "tables",
    "wall_meniscus",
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


#: Controller parameters that may differ between the runs of one batch.
_BATCHABLE = frozenset(
    ("kp", "ki", "kd", "tm", "gamma1", "gamma2", "gamma3", "w1", "w2", "w3", "v1", "v2", "v3")
)


def run_configs(
    configs: dict[tuple[str, str], dict[str, Any]],
    trajs: list[Any],
    system: System,
    sampling: Sampling | None,
    dist: Disturbances,
    seeds: list[int],
    settle_time: float,
) -> dict[tuple[str, str], SimResult]:
    """Simulate every ``(gain set, kind) → loop-unit gains`` on ``trajs`` (run ``j`` with
    noise seed ``seeds[j]``).

    Configurations of one controller kind whose non-batchable parameters agree run as
    one batch (gain arrays of shape (configs·speeds,), common random numbers), and
    identical configurations run once; each result is the configuration's own batch
    over ``trajs``.
    """
    groups: dict[tuple, list[tuple[str, str]]] = {}
    unique: dict[tuple, tuple[str, str]] = {}
    alias: dict[tuple[str, str], tuple[str, str]] = {}
    for name, g in configs.items():
        full = (name[1], tuple(sorted((k, repr(v)) for k, v in g.items())))
        if full in unique:
            alias[name] = unique[full]
            continue
        unique[full] = alias[name] = name
        fixed = tuple(sorted((k, repr(v)) for k, v in g.items() if k not in _BATCHABLE))
        groups.setdefault((name[1], fixed, tuple(sorted(g))), []).append(name)
    n = len(trajs)
    out: dict[tuple[str, str], SimResult] = {}
    for (kind, _, keys), names in groups.items():
        gains = {
            k: (
                np.repeat([float(configs[nm][k]) for nm in names], n)
                if k in _BATCHABLE and len(names) > 1
                else configs[names[0]][k]
            )
            for k in keys
        }
        ctrl = controller_from_gains(kind, gains, system)
        res = simulate(
            trajs * len(names),
            ctrl,
            system,
            sampling=sampling,
            disturbances=dist,
            seed=seeds * len(names),
            settle_time=settle_time,
        )
        for i, nm in enumerate(names):
            out[nm] = res.take(slice(i * n, (i + 1) * n)) if len(names) > 1 else res
    return {name: out[alias[name]] for name in configs}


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
                rows.append(
                    Fig15Row(
                        sc.label,
                        gains,
                        kind,
                        men,
                        tuple(float(v) for v in speeds),
                        tuple(float(v) for v in sse.mean(axis=1)),
                        tuple(
                            float(v) for v in (m.ise.sum(axis=1) * M2_TO_MM2).reshape(shape).mean(1)
                        ),
                        tuple(bool(v) for v in m.reached.reshape(shape).all(axis=1)),
                        tuple(bool(v) for v in res.info["diverged"].reshape(shape).any(axis=1)),
                        tuple(float(v) for v in sse.std(axis=1)),
                    )
                )
    return scene, path, rows, runs


@dataclass(frozen=True)
class WallMeniscus:
    """The meniscus at the Fig 15 goal in closed-form terms (SI).

    Attributes
    ----------
    goal : ndarray, shape (2,)
        The goal, m.
    wall_distance : float
        Goal to the nearest wall, m.
    force : ndarray, shape (2,)
        Meniscus force at the goal, N.
    stiffness : ndarray, shape (2, 2)
        ``-∂F/∂xy`` at the goal, N/m (:meth:`Meniscus.stiffness`).
    drag : float
        Stokes drag ``c``, N·s/m.
    drift_speed : float
        ``|F|/c``: the speed the uncompensated force would give, m/s.
    stiffness_rate : float
        ``K_xx/c``, 1/s: the meniscus's contribution to the loop's proportional rate
        (compare ``k_p`` in loop units, 1/s).
    force_gradient_along_path : float
        ``d|F|/ds`` over the last 1 mm of the path, N/m.
    """

    goal: np.ndarray
    wall_distance: float
    force: np.ndarray
    stiffness: np.ndarray
    drag: float
    drift_speed: float
    stiffness_rate: float
    force_gradient_along_path: float

    def ramp_lag(self, speed: ArrayLike, ki: ArrayLike) -> np.ndarray:
        """Lag of a fixed-gain PI loop behind the meniscus force growing along the path, m.

        A type-1 loop (``u = k_p e + k_i ∫e`` in loop units, 1/s and 1/s²) facing a
        disturbance velocity that ramps at ``ρ = v·(dF/ds)/c`` settles to the error
        ``ρ/k_i`` (independent of ``k_p``); it decays after the particle stops with the
        loop's slow root ``≈ k_i/k_p``. An upper bound of the SSE that a slow integrator
        leaves right after the arrival.

        Parameters
        ----------
        speed : array_like
            Average speed, m/s.
        ki : array_like
            Integral gain, loop units (1/s²), > 0.
        """
        ki = require_positive_array("ki", ki, unit="1/s², loop units")
        v = np.asarray(speed, dtype=float)
        return v * self.force_gradient_along_path / self.drag / ki


def wall_meniscus(meniscus: Meniscus | None = None) -> WallMeniscus:
    """Evaluate ``meniscus`` (default :class:`Meniscus`) at the Fig 15 goal and path.

    Returns
    -------
    WallMeniscus
    """
    from magcarrier.physics.particle import Particle

    men = meniscus or Meniscus()
    scene, path = planned("wall_goal")
    particle = Particle()
    weight = apparent_weight(particle)
    goal = np.asarray(scene.goal, dtype=float)
    f = men.force(goal, weight)
    k = men.stiffness(goal, weight)
    c = particle.drag_coefficient
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    last = s >= s[-1] - 1e-3
    fmag = np.linalg.norm(men.force(path[last], weight), axis=-1)
    grad = float(np.polyfit(s[last], fmag, 1)[0])
    return WallMeniscus(
        goal=goal,
        wall_distance=float(men.half_width - np.max(np.abs(goal))),
        force=f,
        stiffness=k,
        drag=c,
        drift_speed=float(np.linalg.norm(f) / c),
        stiffness_rate=float(k[0, 0] / c),
        force_gradient_along_path=grad,
    )


def normalized_sensitivity(
    *,
    gamma_scales: Sequence[float] = (0.2, 1.0, 5.0),
    alphas: Sequence[float] = (1e-14, 1e-12, 1e-10),
    speeds: Sequence[float] = FIG15_SPEEDS,
    noise_std: float = 1e-6,
    settle_time: float = 3.0,
    seed: int = 0,
) -> list[tuple[float, float, tuple[float, ...]]]:
    """SSE of the normalised A-NPID near the wall against its ``γ_i`` and ``α``.

    Paper model, meniscus on; ``anpid_hand_normalized.json`` with every ``γ_i`` times a
    scale and the regulariser ``α`` replaced (all scales of one ``α`` in one batch).

    Returns
    -------
    list of (gamma_scale, alpha, sse_um per speed)
    """
    from magcarrier.planning.trajectory import Trajectory

    scene, path = planned("wall_goal")
    trajs = [Trajectory.from_path(path, speed=v) for v in speeds]
    system = System.build("paper")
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
    res = run_configs(configs, trajs, system, None, dist, [seed] * len(trajs), settle_time)
    out = []
    for g in gamma_scales:
        for a in alphas:
            m = res[f"{g:g}/{a:g}", "anpid"].metrics(scene)
            out.append((float(g), float(a), tuple(float(v) for v in m.sse * M_TO_UM)))
    return out


def gap_conditions(
    *,
    strengths: Sequence[float] = (1.0, 3.0, 10.0),
    kis: Sequence[float] = (0.2, 0.05, 0.02),
    speeds: Sequence[float] = FIG15_SPEEDS,
    noise_std: float = 1e-6,
    settle_time: float = 3.0,
    seed: int = 0,
) -> list[tuple[float, float, tuple[float, ...], tuple[float, ...]]]:
    """What the paper's Fig 15 gap needs: SSE against meniscus strength and ``k_i``.

    Paper model; the hand gain set with its initial ``k_i`` replaced, as a PID (fixed
    gains) and as the normalised A-NPID (``anpid_hand_normalized.json``), both from the
    same ``k_p, k_i, k_d``, with the meniscus force scaled by ``strength``.

    Returns
    -------
    list of (strength, ki, PID sse_um per speed, A-NPID sse_um per speed)
        ``ki`` in loop units (1/s²).
    """
    from magcarrier.planning.trajectory import Trajectory

    scene, path = planned("wall_goal")
    trajs = [Trajectory.from_path(path, speed=v) for v in speeds]
    system = System.build("paper")
    norm = gain_set("hand_normalized")
    configs = {}
    for ki in kis:
        configs[f"{ki:g}", "pid"] = {**gain_set("hand_normalized", "pid"), "ki": float(ki)}
        configs[f"{ki:g}", "anpid"] = {**norm, "ki": float(ki)}
    out = []
    for strength in strengths:
        dist = Disturbances(meniscus=Meniscus(strength=float(strength)), noise_std=noise_std)
        res = run_configs(configs, trajs, system, None, dist, [seed] * len(trajs), settle_time)
        for ki in kis:
            sse = [
                tuple(float(v) for v in res[f"{ki:g}", kind].metrics(scene).sse * M_TO_UM)
                for kind in ("pid", "anpid")
            ]
            out.append((float(strength), float(ki), sse[0], sse[1]))
    return out


GAIN_LABELS = {
    "hand": "hand gains, paper's MIT rule",
    "hand_normalized": "hand gains, normalised MIT rule",
    "tuned": "tuned gains",
}
"""Report wording of each gain set of :data:`FIG15_GAIN_SETS`."""

PAPER_GAP_SSE_UM = f"{paper.FIG15_PAPER_SSE_UM['pid']:g} / {paper.FIG15_PAPER_SSE_UM['anpid']:g}"
"""The paper's PID / A-NPID SSE (µm), as a report cell."""

SENSITIVITY_RANGE = "γ x0.2–5 and α = 1e-14–1e-10 m²"
"""The γ and α ranges of :func:`normalized_sensitivity`."""

GAP_STRENGTHS = (1.0, 3.0)
"""Meniscus strengths of the full run's gap-condition study."""

GAP_KIS = (0.2, 0.05)
"""Initial k_i (loop units, 1/s²) of the full run's gap-condition study."""

Sensitivity = list[tuple[float, float, tuple[float, ...]]]
Gap = list[tuple[float, float, tuple[float, ...], tuple[float, ...]]]


@dataclass(frozen=True)
class Params:
    """Inputs of Fig 15.

    Parameters
    ----------
    quick : bool
        Small run for tests: 58 µm/s only, the two hand gain sets, 1 s at the goal, the
        quick scenarios, one seed, no side studies.
    n_seeds : int
        Noise seeds per speed of the full run (>= 1; the SSE is their mean).
    """

    quick: bool = False
    n_seeds: int = 5

    def __post_init__(self) -> None:
        require_int("n_seeds", self.n_seeds, minimum=1, maximum=1000)


@dataclass(frozen=True, eq=False)
class Result:
    """Everything the ``08_steady_state`` notebook reports.

    Parameters
    ----------
    scene : Scene
        The wall-goal scene.
    path : ndarray, shape (n, 2)
        Its planned path, m.
    rows : list of Fig15Row
        SSE per configuration (µm).
    runs : dict of str to SimResult
        The runs, keyed ``"<scenario>/<gains>/<controller>/<on|off>"``.
    sensitivity : list of (float, float, tuple of float)
        ``(γ scale, α m², SSE µm per speed)`` (empty in quick mode).
    gap : list of (float, float, tuple of float, tuple of float)
        ``(meniscus strength, k_i 1/s², PID SSE µm, A-NPID SSE µm per speed)`` (empty in quick mode).
    wall : WallMeniscus
        The meniscus at the goal in closed-form terms.
    scale : float
        The paper system's output scale (A per loop unit).
    speeds : tuple of float
        The speeds of the SSE rows, m/s.
    """

    scene: Any
    path: NDArray[np.float64]
    rows: list[Fig15Row]
    runs: dict[str, SimResult]
    sensitivity: Sensitivity
    gap: Gap
    wall: WallMeniscus
    scale: float
    speeds: tuple[float, ...] = FIG15_SPEEDS

    @property
    def hand(self) -> dict[str, Any]:
        """The hand gain set's linear part (loop units)."""
        return gain_set("hand", "pid")

    @property
    def ramp_lag(self) -> NDArray[np.float64]:
        """Lag of the hand-gain PI loop behind the ramping meniscus load at each of
        :data:`FIG15_SPEEDS`, m, shape (3,)."""
        return self.wall.ramp_lag(np.array(FIG15_SPEEDS), self.hand["ki"])


def run(params: Params | None = None) -> Result:
    """Run Fig 15 (and, unless ``params.quick``, the sensitivity and gap-condition studies).

    Returns
    -------
    Result
    """
    params = params or Params()
    if params.quick:
        speeds: tuple[float, ...] = (58e-6,)
        scene, path, rows, runs = fig15(
            speeds=speeds,
            gain_sets=("hand", "hand_normalized"),
            settle_time=1.0,
            scenarios=default_scenarios(quick=True),
        )
        sens: Sensitivity = []
        gap: Gap = []
    else:
        speeds = FIG15_SPEEDS
        scene, path, rows, runs = fig15(n_seeds=params.n_seeds)
        sens = normalized_sensitivity()
        gap = gap_conditions(strengths=GAP_STRENGTHS, kis=GAP_KIS)
    scale = System.build("paper").output_scale
    return Result(scene, path, rows, runs, sens, gap, wall_meniscus(), scale, speeds)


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
    for r in rows:
        if (r.scenario, r.gains, r.controller, r.meniscus) == (
            scenario,
            gains,
            controller,
            meniscus,
        ):
            return r
    return None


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


def _fmt(row: Fig15Row, agg: Callable[[Sequence[float]], float]) -> float | str:
    return "runaway" if is_runaway(row) else agg(row.sse_um)


def per_speed_note(row: Fig15Row) -> str:
    """Report note listing the SSE per speed.

    Parameters
    ----------
    row : Fig15Row

    Returns
    -------
    str
        ``"per speed a / b / c µm"`` (three significant digits), with a warning when the
        goal was not reached, or a statement that the loop ran away.
    """
    if is_runaway(row):
        return "particle leaves the goal (unstable loop)"
    return (
        "per speed "
        + " / ".join(f"{s:.3g}" for s in row.sse_um)
        + " µm"
        + ("" if all(row.reached) else "; goal not reached within 50 µm")
    )


def sse_range(row: Fig15Row | None) -> str:
    """The SSE range over the speeds, as quoted in the notes.

    Parameters
    ----------
    row : Fig15Row or None

    Returns
    -------
    str
        ``"lo–hi µm"`` (two significant digits), ``"runaway"``, or ``"n/a"`` for ``None``.
    """
    if row is None:
        return "n/a"
    return "runaway" if is_runaway(row) else f"{min(row.sse_um):.2g}–{max(row.sse_um):.2g} µm"


def _gap_txt(gap: Gap, strength: float, ki: float) -> str:
    for a, b, sp, _ in gap:
        if (a, b) == (strength, ki):
            return "–".join(f"{x:.0f}" for x in (min(sp), max(sp))) + " µm"
    return "n/a"


def tables(res: Result) -> dict[str, dict[str, NDArray]]:
    """CSV columns: SSE per configuration and speed, and (full run) the side studies.

    Parameters
    ----------
    res : Result

    Returns
    -------
    dict
        ``fig15_sse`` (µm/s, µm, mm²·s) and, when present,
        ``fig15_normalized_sensitivity`` and ``fig15_gap_conditions`` (µm).
    """
    cols: dict[str, list] = {k: [] for k in ("speed_um_per_s", "scenario", "gains", "controller", "meniscus",
                                              "sse_um", "sse_sd_um", "ise_mm2s", "reached", "diverged")}  # fmt: skip
    for r in res.rows:
        for v, s, sd, i, ok, d in zip(
            r.speeds, r.sse_um, r.sse_sd_um, r.ise_mm2s, r.reached, r.diverged, strict=True
        ):
            for k, val in zip(
                cols,
                (v * 1e6, r.scenario, r.gains, r.controller, r.meniscus, s, sd, i, ok, d),
                strict=True,
            ):
                cols[k].append(val)  # fmt: skip
    out: dict[str, dict[str, NDArray]] = {"fig15_sse": {k: np.array(v) for k, v in cols.items()}}
    sens, gap = res.sensitivity, res.gap
    if sens:
        out["fig15_normalized_sensitivity"] = {
            "gamma_scale": np.array([g for g, _, _ in sens]),
            "alpha_m2": np.array([a for _, a, _ in sens]),
            **{f"sse_um_{v * 1e6:.0f}um_per_s": np.array([s[i] for _, _, s in sens]) for i, v in enumerate(FIG15_SPEEDS)},
        }  # fmt: skip
    if gap:
        out["fig15_gap_conditions"] = {
            "meniscus_strength": np.array([r[0] for r in gap]),
            "ki_loop_per_s2": np.array([r[1] for r in gap]),
            **{f"pid_sse_um_{v * 1e6:.0f}um_per_s": np.array([r[2][i] for r in gap]) for i, v in enumerate(FIG15_SPEEDS)},
            **{f"anpid_sse_um_{v * 1e6:.0f}um_per_s": np.array([r[3][i] for r in gap]) for i, v in enumerate(FIG15_SPEEDS)},
        }  # fmt: skip
    return out


def summary(res: Result) -> str:
    """A printable digest of the run.

    Parameters
    ----------
    res : Result

    Returns
    -------
    str
        One line on the meniscus at the goal (nN, mm/s, 1/s, nN/mm, µm), one per SSE row
        (µm ± standard deviation over the seeds), one per side-study point.
    """
    wall = res.wall
    lines = [
        f"meniscus at the goal: |F| = {np.linalg.norm(wall.force) * 1e9:.2f} nN, drift {wall.drift_speed * 1e3:.2f} mm/s, "
        f"K_xx/c = {wall.stiffness_rate:.3f} 1/s, dF/ds = {wall.force_gradient_along_path * 1e3:.3g} nN/mm, "
        f"ramp lag {np.round(res.ramp_lag * 1e6, 1)} µm"
    ]  # fmt: skip
    for r in res.rows:
        lines.append(f"{r.scenario[:46]:46s} {r.gains:16s} {r.controller:6s} {'on ' if r.meniscus else 'off'} "
                     f"{np.round(r.sse_um, 2)} ± {np.round(r.sse_sd_um, 2)}")  # fmt: skip
    for g, a, s in res.sensitivity:
        lines.append(f"normalised A-NPID, gamma x {g} alpha {a} {np.round(s, 2)}")
    for st, ki, sp, sa in res.gap:
        lines.append(
            f"meniscus x{st:g}, k_i {ki:g}: PID {np.round(sp, 1)}  normalised A-NPID {np.round(sa, 2)}"
        )
    return "\n".join(lines)


def _meniscus_rows(res: Result) -> list[Row]:
    wall, hand, lag = res.wall, res.hand, res.ramp_lag
    tuned_kp = float(gain_set("tuned", "pid")["kp"])
    return [
        Row("Fig 14", "meniscus force at the goal (0.6 mm from the wall)", "not given", float(np.linalg.norm(wall.force) * 1e9), "nN",
            f"down-slope apparent weight on the capillary profile; uncompensated it would drift the particle at {wall.drift_speed * 1e3:.2f} mm/s, "
            f"{wall.drift_speed / max(res.speeds):.0f}–{wall.drift_speed / min(res.speeds):.0f}x the paper's speeds"),
        Row("Fig 14", "meniscus stiffness at the goal, K_xx/c", "not given", wall.stiffness_rate, "1/s",
            f"position dependence: adds to the loop's proportional rate k_p = {hand['kp']:g}/s (hand) or {tuned_kp:g}/s (tuned), i.e. "
            f"{wall.stiffness_rate / hand['kp'] * 100:.0f} % / {wall.stiffness_rate / tuned_kp * 100:.0f} %: a small change of the effective plant"),
        Row("Fig 14", "meniscus force gradient along the last 1 mm of the path", "not given", wall.force_gradient_along_path * 1e6, "nN/mm",
            "a fixed-gain PI loop lags a ramping load by v·(dF/ds)/(c·k_i): with the hand k_i = "
            f"{hand['ki']:g}/s² that is " + " / ".join(f"{x * 1e6:.0f}" for x in lag) + " µm at 35 / 44 / 58 µm/s during the approach: the scale of the PID's error at arrival, which then decays slowly"),
    ]  # fmt: skip


def _sse_rows(res: Result) -> list[Row]:
    rows, psse = res.rows, paper.FIG15_PAPER_SSE_UM
    out = []
    for sc in dict.fromkeys(r.scenario for r in rows):
        for men, tag, agg_a, agg_p in (
            (True, "", "max over speeds", "min over speeds"),
            (False, ", no meniscus", "max", "min"),
        ):
            for gains in ("hand", "hand_normalized", "tuned"):
                a = find_row(rows, sc, gains, "anpid", men)
                if a is not None:
                    out.append(Row("Fig 15", f"A-NPID SSE, {GAIN_LABELS[gains]}, {sc}{tag} ({agg_a})",
                                   psse["anpid"] if men else "—", _fmt(a, max), "µm", per_speed_note(a)))  # fmt: skip
            for gains in ("hand", "tuned"):
                p = find_row(rows, sc, gains, "pid", men)
                if p is not None:
                    out.append(Row("Fig 15", f"PID SSE, linear part of the {gains} gains, {sc}{tag} ({agg_p})",
                                   psse["pid"] if men else "—", _fmt(p, min), "µm", per_speed_note(p)))  # fmt: skip
    return out


def _study_rows(res: Result) -> list[Row]:
    out = []
    for st, ki, sp, sa in res.gap:
        if (st, ki) == (1.0, res.hand["ki"]):
            continue
        out.append(Row("Fig 15", f"PID / normalised A-NPID SSE with meniscus x{st:g}, initial k_i = {ki:g}/s² (max over speeds)", PAPER_GAP_SSE_UM,
                       f"{max(sp):.3g} / {max(sa):.2g}", "µm", "paper model; per speed PID " + " / ".join(f"{x:.3g}" for x in sp)
                       + ", A-NPID " + " / ".join(f"{x:.2g}" for x in sa) + " µm (fig15_gap_conditions.csv)"))  # fmt: skip
    if res.sensitivity:
        sens = res.sensitivity
        lo, hi = min(min(s) for _, _, s in sens), max(max(s) for _, _, s in sens)
        out.append(Row("Fig 15", f"A-NPID SSE, normalised MIT rule: range over {SENSITIVITY_RANGE}", "—", f"{lo:.2g}–{hi:.2g}", "µm",
                       "paper model, meniscus on, the three speeds (fig15_normalized_sensitivity.csv): the result does not hinge on the chosen γ, α"))  # fmt: skip
    return out


def _notes(res: Result) -> str:
    rows, wall, hand, gap_rows = res.rows, res.wall, res.hand, res.gap

    def pick(*key: Any, men: bool = True) -> Fig15Row | None:
        return find_row(rows, "paper model", *key, men)

    pm = {k: pick(*k) for k in (("hand", "pid"), ("hand", "anpid"), ("hand_normalized", "anpid"), ("tuned", "pid"), ("tuned", "anpid"))}  # fmt: skip
    pm_off = {k: pick(*k, men=False) for k in (("hand", "pid"), ("hand_normalized", "anpid"))}
    _p, _a = pm[("hand", "pid")], pm[("hand_normalized", "anpid")]
    g = res.runs["paper model/hand_normalized/anpid/on"].gains
    scale = res.scale
    ki_end = float(g["ki"][-1, 0, 0] / scale)
    kp_lo, kp_hi = 0.0, gain_set("hand_normalized")["gain_max"]
    kp_bound = float(
        np.mean((g["kp"][:, 0] / scale <= kp_lo + 1e-9) | (g["kp"][:, 0] / scale >= kp_hi - 1e-9))
    )
    gap = ("n/a" if _p is None or _a is None else
           " / ".join(f"{x / y:.0f}x" for x, y in zip(_p.sse_um, _a.sse_um, strict=True)) + " at "
           + " / ".join(f"{v * 1e6:.0f}" for v in _p.speeds) + " µm/s")  # fmt: skip
    rng = sse_range
    psse = paper.FIG15_PAPER_SSE_UM
    tuned_kp = float(gain_set("tuned", "pid")["kp"])
    fps = Sampling().fps
    k_paper = 1.0 / scale  # m/s per A of the paper's plant (loop unit = 1/scale A)
    step = paper.MAX_CURRENT / 255
    cf = physical_core_factor()
    scenarios = list(dict.fromkeys(r.scenario for r in rows if r.meniscus))

    def better(sc: str) -> bool:
        p_, a_ = find_row(rows, sc, "hand", "pid"), find_row(rows, sc, "hand_normalized", "anpid")
        return (
            p_ is not None
            and a_ is not None
            and not is_runaway(a_)
            and all(x < y for x, y in zip(a_.sse_um, p_.sse_um, strict=True))
        )

    good = [sc for sc in scenarios if better(sc)]
    holds = f"{len(good)} of {len(scenarios)} plant variants" + (
        "" if len(good) == len(scenarios) else
        " (not in: " + "; ".join(sc for sc in scenarios if sc not in good) + ")"
    )  # fmt: skip

    def runaway(g1: str, k1: str, g2: str, k2: str) -> str:
        bad = []
        for sc in scenarios:
            kinds = [n for g, k, n in ((g1, k1, "PID"), (g2, k2, "A-NPID"))
                     if (r := find_row(rows, sc, g, k)) is not None and is_runaway(r)]  # fmt: skip
            if kinds:
                bad.append(f"{sc} ({' and '.join(kinds)})")
        return "; ".join(bad) if bad else "no variant"

    def worst(g1: str, k1: str, g2: str, k2: str) -> str:
        cand = [(max(r.sse_um), sc) for sc in scenarios for g, k in ((g1, k1), (g2, k2))
                if (r := find_row(rows, sc, g, k)) is not None and not is_runaway(r)]  # fmt: skip
        return f"{max(cand)[0]:.3g} µm ({max(cand)[1]})" if cand else "n/a"

    gh = (
        res.runs["paper model/hand/anpid/on"].gains["ki"][:, 0, 0]
        if "paper model/hand/anpid/on" in res.runs
        else None
    )
    ki_swing: tuple[str, float] = ("n/a", float("nan"))
    if gh is not None and gh[0] != 0:
        far = np.flatnonzero(np.abs(gh / gh[0] - 1) > 0.5)
        t_run = res.runs["paper model/hand/anpid/on"].t
        ki_swing = (
            f"{t_run[far[0]]:.0f} s" if far.size else "never (within the run)",
            float(np.max(gh) / gh[0]),
        )
    return f"""**A fair test of the paper's claim.** The paper's PID is its A-NPID with "only the PID gains left", so the PID here
uses the *same* k_p, k_i, k_d (and derivative filter) as the A-NPID starts from; both run on the same noise. The hand gains
are those of Fig 8 (chosen there to give the paper's test-A ISE), not chosen for this figure.

**What the meniscus does in our model.** At the goal it is a force of {np.linalg.norm(wall.force) * 1e9:.2f} nN toward the
centre (a {wall.drift_speed * 1e3:.2f} mm/s drift if uncompensated). Its position dependence is a spring of K/c =
{wall.stiffness_rate:.2f}/s, small against the loop's k_p, so a fixed-gain loop sees nearly the same plant at the wall as in
the middle; what matters is the *load*, which grows by {wall.force_gradient_along_path * 1e6:.2f} nN per mm along the
approach. Integral action rejects a constant load exactly, and a ramping load leaves the lag v·(dF/ds)/(c·k_i) (grows with
the speed), which decays only with the loop's slow root ≈ k_i/k_p after the particle stops.

**Result (paper model, meniscus on, 35–58 µm/s).** PID with the A-NPID's initial (hand) gains: {rng(pm[("hand", "pid")])}
(no meniscus: {rng(pm_off[("hand", "pid")])}). A-NPID with the paper's MIT rule, same gains: {rng(pm[("hand", "anpid")])}:
*worse* than the PID, because the un-normalised rule's adaptation speed grows with the signal level (Åström & Wittenmark §5.3)
and near the wall the integral sensitivity σ_i is large: k_i leaves ±50 % of its start after {ki_swing[0]}
and reaches {ki_swing[1]:.2g}x its initial value, the loop goes into a growing oscillation (`fig15_gains.png`) and the goal is not held. A-NPID with the **normalised MIT rule** (`ANPID(adaptation="normalized")`, `data/gains/anpid_hand_normalized.json`;
not in the paper), same initial gains: {rng(pm[("hand_normalized", "anpid")])} (no meniscus: {rng(pm_off[("hand_normalized", "anpid")])}).
What the adaptation does (`fig15_gains_normalized.png`, 35 µm/s): k_i rises from {hand["ki"]:g} to {ki_end:.2g}/s² ({ki_end / hand["ki"]:.0f}x) and the
loop ends as a much faster PI loop; k_p does *not* settle but chatters between 0 and its bound during the approach (at a
bound {kp_bound:.0%} of the time: the sign of e_m·σ_p keeps flipping, and the normalised step is large); on a rig that chatter
would be visible as jerky motion. Its SSE against γ and α is in the rows below. So with a *working* adaptation the
direction of the paper's claim is reproduced (PID/A-NPID ratio {gap}, the PID's SSE growing with the speed); the
normalised A-NPID's SSE is below the hand PID's at every speed in {holds}. But the gap is {gap}, not the
paper's {psse["pid"]:g}/{psse["anpid"]:g} ≈ {psse["pid"] / psse["anpid"]:.0f}x, and it is *mostly not a meniscus effect*: without the meniscus the same PID still sits at {rng(pm_off[("hand", "pid")])}, because
its slow integrator (slow root ≈ {hand["ki"] / hand["kp"]:.2g}/s) has not settled in the 3 s at the goal. A PID tuned for the loop (Fig 8C's tuned
linear part): {rng(pm[("tuned", "pid")])}, as good as any A-NPID; the tuned A-NPID (paper's rule): {rng(pm[("tuned", "anpid")])}.
The tuned gains sit close to the stability limit of the 30 fps, one-frame-latency loop (k_p·dt ≈ {tuned_kp / fps:.2g}): the
tuned controllers run away (or sit above {RUNAWAY_UM:g} µm) in {runaway("tuned", "pid", "tuned", "anpid")}; the hand PID and the
normalised A-NPID in {runaway("hand", "pid", "hand_normalized", "anpid")}. Otherwise the largest SSE of the tuned controllers is
{worst("tuned", "pid", "tuned", "anpid")}, of the hand PID and normalised A-NPID {worst("hand", "pid", "hand_normalized", "anpid")}.

**Actuator quantisation.** With the paper's μr = 100 the plant gain is ≈ {k_paper:.2g} m/s per A, so one 8-bit PWM step ({step * 1e3:.2g} mA) is
≈ {k_paper * step * 1e3:.2g} mm/s: every controller hunts between levels (the SSE of the 8-bit PWM rows; the adaptive one no better). At the
physically estimated core factor (≈ {cf:.2g}x, `magcarrier.physics.iron_core`) a step is ≈ {k_paper * step * (cf / 100) ** 2 * 1e6:.2g} µm/s and harmless.

**What the paper's gap (PID ≈ 150 µm, A-NPID ≈ 4 µm) would need.** In our model a fixed-gain PID with working integral
action cannot keep 150 µm at a static load; it can lag that much behind a load that keeps growing as it arrives. The rows
"meniscus x…" (`gap_conditions`) show the two ways to get there while the normalised A-NPID, started from the same gains,
stays at {rng(pm[("hand_normalized", "anpid")])} with the meniscus on: (i) a PID integrator ≈ {hand["ki"] / min(GAP_KIS):.0f}x slower than our hand gains (k_i = {min(GAP_KIS):g}/s² with k_p = {hand["kp"]:g}/s: PID
{_gap_txt(gap_rows, 1.0, min(GAP_KIS))}), i.e. initial gains that are poor for the wall, or an observation window shorter than the PID's settling
time; (ii) a meniscus load ≈ {max(GAP_STRENGTHS):g}x ours near the goal (PID {_gap_txt(gap_rows, max(GAP_STRENGTHS), hand["ki"])}), e.g. a lower contact angle, a goal
closer to the contact line, or a steeper ("sudden") inclination than the capillary profile; (iii) a non-smooth force the integrator cannot follow, e.g. pinning/stick–slip of the floating
particle at the contact line; or (iv) actuation so coarse that the PID limit-cycles (μr = 100 with 8-bit PWM) while the
A-NPID, unlike ours, does not. None of these is described in the paper. Meniscus physics and magnitude:
`magcarrier.control.disturbances`. Full model: force from the four-coil actuation map, allocation with cross terms."""


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 15.

    Parameters
    ----------
    res : Result
        Must hold the ``"paper model"`` scenario's ``hand_normalized`` A-NPID run with
        the meniscus on (the notes quote its adapted gains).

    Returns
    -------
    rows : list of Row
        The meniscus at the goal (nN, 1/s, nN/mm), SSE per scenario, gain set and
        controller (µm, beside the paper's 4 µm A-NPID / 150 µm PID; ``"runaway"``
        where the loop is unstable), and the side studies.
    notes : str
        Markdown notes quoting the key numbers.

    Raises
    ------
    ParameterError
        When the run the notes need is missing.
    """
    key = "paper model/hand_normalized/anpid/on"
    require(key in res.runs, "res.runs", sorted(res.runs), f"must contain {key!r}")
    out = _meniscus_rows(res) + _sse_rows(res) + _study_rows(res)
    return out, _notes(res)


def figures(res: Result) -> dict[str, Figure]:
    """``fig15_sse`` (SSE vs speed per scenario), ``fig15_tracks`` (the three hand-gain
    controllers at the slowest speed) and the A-NPID gains of both rules (``fig15_gains``,
    ``fig15_gains_normalized``)."""
    from magcarrier.plotting.gains import plot_gains
    from magcarrier.plotting.steady_state import plot_fig15_sse, plot_fig15_tracks

    v = f"{res.speeds[0] * 1e6:.0f} µm/s"
    out = {"fig15_sse": plot_fig15_sse(res.rows, paper.FIG15_PAPER_SSE_UM, RUNAWAY_UM)}
    panels = [
        (res.runs[f"paper model/{g}/{k}/on"], f"{name}, {v}, meniscus on")
        for g, k, name in (
            ("hand", "pid", "PID (A-NPID's initial gains)"),
            ("hand", "anpid", "A-NPID, paper's MIT rule"),
            ("hand_normalized", "anpid", "A-NPID, normalised MIT rule"),
        )
        if f"paper model/{g}/{k}/on" in res.runs
    ]
    if panels:
        out["fig15_tracks"] = plot_fig15_tracks(res.scene, panels)
    for g, rule, stem in (
        ("hand", "paper's MIT rule", "fig15_gains"),
        ("hand_normalized", "normalised MIT rule", "fig15_gains_normalized"),
    ):
        key = f"paper model/{g}/anpid/on"
        if key in res.runs:
            title = f"A-NPID gains, hand, {rule} (paper model, meniscus on, {v})"
            out[stem] = plot_gains(res.runs[key], res.scale, title=title)
    return out
