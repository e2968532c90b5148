"""The control reproductions of the paper (Fig 8 and Fig 15) as library functions.

The notebooks ``05_tracking_sim`` and ``08_steady_state`` only call these and plot.

* :func:`fig8` — three simulation tests on the paper scene's planned path with A-NPID
  on the paper's plant model (Eq 28), no disturbances (the paper's simulation):
  A/D hand gains at 1 mm/s, B/E the same gains at 250 µm/s, C/F tuned gains
  (``data/gains/*_tuned.json``, differential evolution) at 1 mm/s.
* :func:`fig15` — steady-state error of PID and A-NPID with the goal 0.6 mm from the
  reservoir wall (``data/scenes/wall_goal.toml``) where the meniscus acts, at the
  paper's experimental average speeds (35, 44, 58 µm/s), for three gain sets (hand
  gains with the paper's MIT rule, the same hand gains with the normalised MIT rule,
  DE-tuned gains), meniscus on and off, 1 µm measurement noise, 30 fps, one frame
  latency, and plant/actuator variants (:func:`default_scenarios`: full four-coil
  model, 8-bit PWM currents, model mismatch, a rig-like combination).
  "PID" is the same controller with the adaptation and τ terms removed, i.e. the
  A-NPID's *initial* ``k_p, k_i, k_d`` kept fixed ("only the PID gains left", §3.2).
* :func:`gap_conditions` — the SSE of PID and normalised A-NPID against the meniscus
  strength and the initial ``k_i``: what the paper's gap would need.
* :func:`normalized_sensitivity` — the normalised A-NPID's SSE against ``γ_i`` and ``α``.
* :func:`wall_meniscus` — what the meniscus does at the wall goal in closed-form terms
  (force, stiffness against the loop's, the lag of a fixed-gain PI loop behind the
  force that grows along the approach).
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from magcarrier.control.disturbances import (
    Disturbances,
    Meniscus,
    Mismatch,
    Sampling,
    apparent_weight,
)
from magcarrier.control.metrics import M2_TO_MM2, M_TO_UM, Metrics
from magcarrier.control.simulator import SimResult, System, simulate
from magcarrier.control.tuning import GAINS_DIR, controller_from_gains, load_gains
from magcarrier.validation import (
    require,
    require_int,
    require_positive,
    require_positive_array,
)

__all__ = [
    "FIG8_PAPER_ISE",
    "FIG15_GAIN_SETS",
    "FIG15_SPEEDS",
    "Fig8Test",
    "Fig15Row",
    "Fig15Scenario",
    "WallMeniscus",
    "default_scenarios",
    "fig8",
    "fig15",
    "gain_set",
    "gap_conditions",
    "normalized_sensitivity",
    "planned",
    "wall_meniscus",
]

#: Paper's Fig 8 ISEs per test (x, y), mm²·s.
FIG8_PAPER_ISE = {"A": (0.21, 0.31), "B": (0.28, 0.21), "C": (4e-4, 4e-4)}
#: Paper's experimental average speeds (Fig 13/15), m/s.
FIG15_SPEEDS = (35e-6, 44e-6, 58e-6)
#: Paper's Fig 15 steady-state errors, µm (A-NPID ≈ 4, PID ≈ 150 "in the best case").
FIG15_PAPER_SSE_UM = {"anpid": 4.0, "pid": 150.0}

#: Gain sets of Fig 15: ``data/gains/anpid_<name>.json``.
FIG15_GAIN_SETS = ("hand", "hand_normalized", "tuned")

_LINEAR = ("tf", "kp", "ki", "kd")


@functools.lru_cache(maxsize=8)
def planned(scene_name: str) -> tuple[Any, np.ndarray]:
    """``(scene, APF path (n, 2) m)`` of a shipped scene (cached)."""
    from magcarrier.planning.apf import plan
    from magcarrier.planning.scene import Scene, scene_path

    scene = Scene.load(scene_path(scene_name))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = plan(scene)
    if result.status != "reached":
        raise RuntimeError(f"planner did not reach the goal of {scene_name!r}: {result.status}")
    return scene, result.path


def gain_set(name: str, kind: str = "anpid") -> dict[str, Any]:
    """Loop-unit gains of ``data/gains/anpid_<name>.json`` for ``kind`` ("pid": linear part)."""
    _, gains = load_gains(GAINS_DIR / f"anpid_{name}.json")
    if kind == "pid":
        return {k: v for k, v in gains.items() if k in _LINEAR}
    return gains


@dataclass(frozen=True, eq=False)
class Fig8Test:
    """One Fig 8 test: its label, speed, gain set, the run, its metrics, and the
    duration of its reference (s; the run adds the settling time)."""

    label: str
    speed: float
    gains: str
    result: SimResult
    metrics: Metrics
    ref_duration: float = float("nan")


def fig8(*, quick: bool = False, model: str = "paper") -> tuple[Any, np.ndarray, list[Fig8Test]]:
    """Run the three Fig 8 tests.

    Parameters
    ----------
    quick : bool
        Shorter settling (1 s instead of 3 s).
    model : {"paper", "full"}
        Plant model level.

    Returns
    -------
    scene, path, tests
        The paper scene, its APF path (m) and the tests A, B, C.
    """
    from magcarrier.planning.trajectory import Trajectory

    scene, path = planned("paper")
    system = System.build(model)
    settle = 1.0 if quick else 3.0
    out = []
    for label, speed, gains in (("A", 1e-3, "hand"), ("B", 250e-6, "hand"), ("C", 1e-3, "tuned")):
        ctrl = controller_from_gains("anpid", gain_set(gains), system)
        traj = Trajectory.from_path(path, speed=speed)
        res = simulate(traj, ctrl, system, settle_time=settle)
        out.append(Fig8Test(label, speed, gains, res, res.metrics(scene), float(traj.t[-1])))
    return scene, path, out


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


def _run_configs(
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
            results = _run_configs(configs, trajs, system, sc.sampling, dist, seeds, settle_time)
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
    res = _run_configs(configs, trajs, system, None, dist, [seed] * len(trajs), settle_time)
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
        res = _run_configs(configs, trajs, system, None, dist, [seed] * len(trajs), settle_time)
        for ki in kis:
            sse = [
                tuple(float(v) for v in res[f"{ki:g}", kind].metrics(scene).sse * M_TO_UM)
                for kind in ("pid", "anpid")
            ]
            out.append((float(strength), float(ki), sse[0], sse[1]))
    return out
