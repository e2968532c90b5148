"""Adaptation study (issue 12): where each MIT rule adapts, where it diverges, which γ to use.

For the paper's MIT rule (Eq 26, ``adaptation="mit"``) and the normalised rule
(``"normalized"``, :mod:`magcarrier.control.controllers`), each adaptation rate
``γ_1, γ_2, γ_3`` is swept alone (the other two at 0) over several decades, starting
from the hand gains of each rule's gain file (``data/gains/anpid_hand.json``,
``anpid_hand_normalized.json``: same ``k_p, k_i, k_d, w_i``), on two tests:

* ``wall``: the Fig 15 scene (``wall_goal``) at :attr:`Params.wall_speed` with the
  meniscus on; the figure of merit is the steady-state error (SSE, µm);
* ``fig8``: the Fig 8 path (``paper`` scene) at :attr:`Params.fig8_speed` without the
  meniscus; the figure of merit is the ISE (x + y, mm²·s);

and on plant variants (:func:`plant_variants`): the paper model, the full four-coil
model, the true force 30 % below / above the controller's model, and the rig-like
combination of Fig 15. A **cell** is one (test, plant, rule, adapted gain, γ); every
cell runs over :attr:`Params.n_seeds` noise seeds (``seed, seed + 1, …``), and the
fixed-gain run (every γ = 0) runs on the same seeds (common random numbers). One (test,
plant group, rule) is one batch γ × seeds of :func:`magcarrier.control.simulator.simulate`
on the compiled kernel (``engine="numba"``), split over the seeds when it is large.

**Failure** (stated criterion, per run): a run fails when its output became
non-finite, or its ISE exceeds :attr:`Params.fail_factor` times the reference ISE, or
(wall test) its SSE exceeds ``fail_factor`` times the larger of the reference SSE and
:attr:`Params.sse_floor` (≈ the noise level): the adaptation diverges or makes the loop
markedly worse than not adapting. The reference is the fixed gains' **worst seed** (the
largest fixed-gain ISE / SSE over the seeds of that test and plant): the fixed-gain loop
can end in different states on different noise draws (on the full model the wall
test's SSE is bimodal over the seeds), and a γ too small to move the gains can switch a
seed between them, so a run is only called worse than not adapting when it is worse
than the fixed gains on every draw. The **paired** criterion (each run against the
fixed-gain run of its own seed) is computed too and reported beside. Per cell: the failure
fraction over the seeds with its Wilson score interval
(:func:`magcarrier.sweep.summary.wilson`), and the figures of merit's median with a
distribution-free interval (:func:`median_interval`, order statistics), both at the level
:data:`CONFIDENCE` (95 %).

**Boundaries** of a rule and gain (:func:`boundaries`), each the smallest swept γ at
which, in any test and plant,

* ``onset``: the failure fraction's 95 % Wilson lower bound exceeds 0 — i.e. at least
  one seed fails (a Wilson lower bound is > 0 exactly when ``k >= 1``);
* ``all``: every seed fails;
* ``single``: the first seed fails, against its own fixed-gain run (the one-noise-draw
  boundary of the earlier study);
* ``paired``: at least one seed fails by the paired criterion.

The **chosen γ** (a performance criterion with a robustness margin, not a fit to a
paper number): among ``γ = 0`` and the swept values at least :attr:`Params.margin`
below the ``onset`` boundary, the one that minimises, over tests and plants, the worst
case **over the seeds** of the figure of merit relative to the fixed gains' worst case
over the same seeds (max SSE / max SSE₀ on the wall test, max ISE / max ISE₀ on the
Fig 8 path). The chosen ``γ_1, γ_2, γ_3``
of each rule are then run together on every test, plant and seed, and their gains'
trajectories (first seed) are logged.

``python -m magcarrier.experiments.adaptation --write-gains data/gains`` runs the full
study and writes the chosen sets as ``anpid_adapted_mit.json`` and
``anpid_adapted_normalized.json`` (used by :mod:`magcarrier.experiments.ablation`).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.control.disturbances import Disturbances, Meniscus, Mismatch, Sampling
from magcarrier.control.metrics import M2_TO_MM2, M_TO_UM
from magcarrier.control.simulator import SimResult, System, simulate
from magcarrier.control.tuning import controller_from_gains, load_gains, save_gains
from magcarrier.reporting.report import Row
from magcarrier.resources import data_dir
from magcarrier.validation import require, require_int, require_positive

__all__ = [
    "BOUNDARY_KINDS",
    "CONFIDENCE",
    "GAIN_FILES",
    "PLANTS",
    "RULES",
    "TESTS",
    "Params",
    "PlantVariant",
    "Result",
    "boundaries",
    "failure_interval",
    "figures",
    "main",
    "median_interval",
    "plant_variants",
    "run",
    "section",
    "tables",
]

RULES = ("mit", "normalized")
"""The two adaptation rules: the paper's MIT rule and the normalised one."""

GAIN_FILES = {"mit": "anpid_hand.json", "normalized": "anpid_hand_normalized.json"}
"""Initial gains, τ weights and bounds of each rule (``data/gains``)."""

TESTS = ("wall", "fig8")
"""The two tests (see the module docstring)."""

PLANTS = ("paper", "full", "force -30 %", "force +30 %", "rig-like")
"""Names of :func:`plant_variants`."""

BOUNDARY_KINDS = ("onset", "all", "single", "paired")
"""The four boundaries of :func:`boundaries` (see the module docstring)."""

CONFIDENCE = 0.95
"""Confidence level of every interval (read at call time; the report's text says it)."""

MAX_RUNS = 600
"""Largest batch per :func:`~magcarrier.control.simulator.simulate` call (memory of the logs)."""

RULE_LABELS = {"mit": "paper's MIT rule", "normalized": "normalised MIT rule"}
RULE_TITLES = {"mit": "Paper's MIT rule", "normalized": "Normalised MIT rule"}
GAMMA_UNITS = {"mit": "loop units per (m²·s)", "normalized": "loop units per s"}
_MERIT = {"wall": "sse", "fig8": "ise"}
_ADAPTED = {"gamma1": "kp", "gamma2": "ki", "gamma3": "kd"}


@dataclass(frozen=True)
class PlantVariant:
    """One plant/sensor variant: its system and sampling, noise, Brownian motion, PWM."""

    name: str
    model: str = "paper"
    force_error: float = 0.0
    core_factor: float | None = None
    sampling: Sampling | None = None
    noise_std: float = 1e-6
    brownian: bool = False
    current_levels: int = 0

    def system(self) -> System:
        """The :class:`~magcarrier.control.simulator.System` (true force ``1 + force_error`` x model)."""
        mm = Mismatch(core_factor=float(np.sqrt(1.0 + self.force_error) - 1.0))
        return System.build(self.model, core_factor=self.core_factor, mismatch=mm)

    def disturbances(self, meniscus: bool) -> Disturbances:
        """The disturbances with the meniscus on or off."""
        return Disturbances(
            meniscus=Meniscus() if meniscus else None,
            noise_std=self.noise_std,
            brownian=self.brownian,
            current_levels=self.current_levels,
        )


def plant_variants(names: tuple[str, ...] = PLANTS) -> tuple[PlantVariant, ...]:
    """The variants named (of :data:`PLANTS`); rig-like = Fig 15's (physical core factor,
    8-bit PWM, 25 fps, two frames of latency, 3 µm noise, force -30 %, Brownian motion)."""
    from magcarrier.control.simulator import physical_core_factor

    all_ = {
        "paper": PlantVariant("paper"),
        "full": PlantVariant("full", model="full"),
        "force -30 %": PlantVariant("force -30 %", force_error=-0.3),
        "force +30 %": PlantVariant("force +30 %", force_error=0.3),
        "rig-like": PlantVariant(
            "rig-like",
            force_error=-0.3,
            core_factor=physical_core_factor(),
            sampling=Sampling(fps=25.0, latency_frames=2),
            noise_std=3e-6,
            brownian=True,
            current_levels=255,
        ),
    }
    for n in names:
        require(n in all_, "plants", n, f"one of {PLANTS}")
    return tuple(all_[n] for n in names)


def _logspace(lo: float, hi: float, n: int) -> tuple[float, ...]:
    return tuple(float(v) for v in np.logspace(lo, hi, n))


@dataclass(frozen=True)
class Params:
    """Inputs of the study (SI; γ in loop units, see :data:`GAMMA_UNITS`).

    Parameters
    ----------
    quick : bool
        Small sizes for tests (paper plant, three γ per rule, three seeds, short settling).
    gammas_mit, gammas_normalized : tuple of float
        Swept γ of each rule (> 0, increasing).
    plants : tuple of str
        Plant variants (:data:`PLANTS`).
    wall_speed, fig8_speed : float
        Average speeds of the two tests, m/s (> 0).
    settle_time : float
        Time held at the goal, s (> 0).
    seed : int
        First noise seed (>= 0); the seeds are ``seed, seed + 1, …, seed + n_seeds - 1``.
    n_seeds : int
        Noise seeds per cell (>= 20 for the full study, >= 1 when ``quick``).
    fail_factor : float
        Divergence: ISE (and SSE) above this multiple of the fixed-gain run's (> 1).
    sse_floor : float
        Divergence on the wall test: SSE above ``fail_factor`` x max(fixed-gain SSE,
        ``sse_floor``); the floor (m, > 0, about the noise level) keeps a tiny fixed-gain
        SSE from making noise count as divergence.
    margin : float
        Chosen γ: at least this factor below the ``onset`` boundary (>= 1).
    """

    quick: bool = False
    gammas_mit: tuple[float, ...] = field(default_factory=lambda: _logspace(3, 10, 8))
    gammas_normalized: tuple[float, ...] = field(default_factory=lambda: _logspace(-3, 3, 7))
    plants: tuple[str, ...] = PLANTS
    wall_speed: float = 44e-6
    fig8_speed: float = 1e-3
    settle_time: float = 3.0
    seed: int = 0
    n_seeds: int = 20
    fail_factor: float = 2.0
    sse_floor: float = 1e-6
    margin: float = 10.0

    def __post_init__(self) -> None:
        for name in ("gammas_mit", "gammas_normalized"):
            g = np.asarray(getattr(self, name), dtype=float)
            require(
                g.ndim == 1 and g.size >= 1 and np.all(g > 0) and np.all(np.diff(g) > 0),
                name,
                getattr(self, name),
                "a non-empty increasing tuple of γ > 0",
            )
        require(len(self.plants) >= 1, "plants", self.plants, f"a non-empty subset of {PLANTS}")
        for n in self.plants:
            require(n in PLANTS, "plants", n, f"one of {PLANTS}")
        for name in ("wall_speed", "fig8_speed", "settle_time", "sse_floor"):
            require_positive(name, getattr(self, name))
        require_int("seed", self.seed, minimum=0)
        require_int("n_seeds", self.n_seeds, minimum=1 if self.quick else 20)
        require(self.fail_factor > 1, "fail_factor", self.fail_factor, "> 1")
        require(self.margin >= 1, "margin", self.margin, ">= 1")

    @classmethod
    def quick_params(cls) -> Params:
        """The quick configuration (seconds): paper plant, three γ per rule, three seeds, 200 µm/s."""
        return cls(
            quick=True,
            gammas_mit=(1e5, 1e7, 1e9),
            gammas_normalized=(0.1, 1.0, 10.0),
            plants=("paper",),
            wall_speed=200e-6,
            settle_time=1.0,
            n_seeds=3,
        )

    @classmethod
    def of(cls, quick: bool) -> Params:
        """:meth:`quick_params` when ``quick``, else the full study ``Params()``."""
        return cls.quick_params() if quick else cls()

    def gammas(self, rule: str) -> tuple[float, ...]:
        """The swept γ of ``rule``."""
        return self.gammas_mit if rule == "mit" else self.gammas_normalized

    @property
    def seeds(self) -> NDArray[np.int64]:
        """The noise seeds, shape (n_seeds,)."""
        return self.seed + np.arange(self.n_seeds, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class Result:
    """What the study computed.

    Attributes
    ----------
    params : Params
    sweep : dict of str to ndarray
        Flat columns, one entry per run and seed: ``rule, test, plant, gain``
        (``"gamma1"`` …, ``"none"`` for the fixed-gain run), ``gamma``, ``seed``,
        ``sse_um``, ``ise_mm2s``, ``failed`` (bool, the stated criterion against the fixed
        gains' worst seed), ``failed_paired`` (against the same seed's), ``change_pct`` (largest relative change of the swept gain
        over the run, %).
    cells : dict of str to ndarray
        One entry per cell (rule, test, plant, gain, γ) over the seeds: ``n_seeds,
        n_failed, fail_frac, fail_lo, fail_hi`` (95 % Wilson), ``failed_first`` (the
        first seed failed, paired), ``n_failed_paired``, ``sse_med_um, sse_lo_um, sse_hi_um, ise_med_mm2s,
        ise_lo_mm2s, ise_hi_mm2s`` (median and its 95 % interval, :func:`median_interval`),
        ``rel_worst`` (the test's figure of merit's worst seed / the fixed gains' worst
        seed), ``rel_med_paired`` (median over seeds of merit / the same seed's fixed-gain
        merit) and ``change_pct_max`` (over seeds).
    boundary : dict of str to dict of (rule, gain) to float
        ``boundary[kind][rule, gain]`` for kind in :data:`BOUNDARY_KINDS` (inf: none in
        the swept range).
    chosen : dict of str to dict of str to float
        Per rule, the chosen ``gamma1..3``.
    chosen_runs : dict of (rule, test, plant) to SimResult
        The chosen sets' runs on the first seed (batch of one).
    chosen_metrics : dict of (rule, test, plant) to dict
        Over the seeds: ``sse_um, sse_lo_um, sse_hi_um, ise_mm2s, ise_lo_mm2s,
        ise_hi_mm2s`` (median, 95 % interval), ``fixed_sse_um, fixed_ise_mm2s`` (the
        fixed gains' medians), ``n_failed, n_seeds, fail_lo, fail_hi, failed`` (any seed
        failed), ``n_failed_paired``, ``rel_worst``, ``rel_med_paired`` and ``change_pct_kp|ki|kd`` (largest relative change over
        both axes and the seeds, %).
    scale : float
        Output scale of the paper system (A per loop unit).
    b_label : str
        The paper model's ``b`` (:func:`magcarrier.paper.b_label`).
    """

    params: Params
    sweep: dict[str, NDArray]
    cells: dict[str, NDArray]
    boundary: dict[str, dict[tuple[str, str], float]]
    chosen: dict[str, dict[str, float]]
    chosen_runs: dict[tuple[str, str, str], SimResult]
    chosen_metrics: dict[tuple[str, str, str], dict[str, Any]]
    scale: float
    b_label: str


# ---------------------------------------------------------------- statistics over seeds


def _confidence(confidence: float | None) -> float:
    """``confidence``, or :data:`CONFIDENCE` when None; validated to lie in (0, 1)."""
    c = CONFIDENCE if confidence is None else confidence
    require(0.0 < c < 1.0, "confidence", c, "in (0, 1)")
    return float(c)


def _level(confidence: float | None = None) -> str:
    """The confidence level as the report prints it, e.g. ``"95 %"``."""
    return f"{_confidence(confidence) * 100:g} %"


def failure_interval(
    k: ArrayLike, n: ArrayLike, confidence: float | None = None
) -> tuple[NDArray, NDArray]:
    """Wilson score interval of a failure fraction ``k / n`` at level ``confidence``.

    :func:`magcarrier.sweep.summary.wilson` with ``z`` the standard normal quantile
    of ``(1 + confidence) / 2``, with the bounds set exactly to 0 at ``k = 0`` and 1 at
    ``k = n`` (the closed form leaves ±1e-17 there).

    Parameters
    ----------
    k, n : array_like of int
        Failed runs and runs (n >= 1), same shape.
    confidence : float, optional
        In (0, 1); default :data:`CONFIDENCE`.

    Returns
    -------
    lo, hi : ndarray
        The bounds, in [0, 1].
    """
    from scipy.stats import norm

    from magcarrier.sweep.summary import wilson

    z = float(norm.ppf(0.5 + _confidence(confidence) / 2))
    k = np.asarray(k)
    n = np.asarray(n)
    lo, hi = wilson(k, n, z=z)
    return np.where(k == 0, 0.0, np.clip(lo, 0, 1)), np.where(k == n, 1.0, np.clip(hi, 0, 1))


def median_interval(x: ArrayLike, confidence: float | None = None) -> tuple[NDArray, ...]:
    """Median over the last axis and its distribution-free confidence interval.

    The interval is ``[x_(l), x_(n+1-l)]`` (order statistics, 1-based) with ``l`` the
    largest integer whose ``P(K <= l - 1) <= (1 - confidence) / 2`` for
    ``K ~ Binomial(n, 1/2)``, as :func:`scipy.stats.quantile_test` gives for ``p = 0.5``;
    NaN when no ``l >= 1`` qualifies (fewer than 6 samples at 95 %). Non-finite samples
    count as ``+inf`` (a diverged run is the worst).

    Parameters
    ----------
    x : array_like, shape (..., n)
        Samples.
    confidence : float, optional
        In (0, 1); default :data:`CONFIDENCE`.

    Returns
    -------
    median, lo, hi : ndarray, shape (...)
    """
    from scipy.stats import binom

    confidence = _confidence(confidence)
    x = np.asarray(x, dtype=float)
    x = np.sort(np.where(np.isfinite(x), x, np.inf), axis=-1)
    n = x.shape[-1]
    with np.errstate(invalid="ignore"):
        med = np.median(x, axis=-1)
    ls = np.arange(1, n // 2 + 1)
    ok = ls[binom.cdf(ls - 1, n, 0.5) <= (1.0 - confidence) / 2]
    if ok.size == 0:
        nan = np.full(med.shape, np.nan)
        return med, nan, nan.copy()
    lo_i = int(ok.max())
    return med, x[..., lo_i - 1], x[..., n - lo_i]


def boundaries(cells: dict[str, NDArray], rule: str, gain: str) -> dict[str, float]:
    """The four boundaries of ``rule`` and ``gain`` (see the module docstring).

    Parameters
    ----------
    cells : dict of str to ndarray
        Columns ``rule, gain, gamma, n_failed, n_seeds, fail_lo, failed_first,
        n_failed_paired`` (one row per cell; every test and plant of the rule and gain
        pooled).
    rule : str
        The adaptation rule, one of :data:`RULES`.
    gain : str
        The adapted rate, ``"gamma1"``, ``"gamma2"`` or ``"gamma3"`` (adapting ``k_p``,
        ``k_i``, ``k_d``); the other two rates are 0 in its cells.

    Returns
    -------
    dict
        ``{"onset", "all", "single", "paired"} → γ`` (inf: no swept γ meets the criterion).
    """
    sel = (cells["rule"] == rule) & (cells["gain"] == gain)
    crit = {
        "onset": cells["fail_lo"] > 0,
        "all": cells["n_failed"] == cells["n_seeds"],
        "single": cells["failed_first"].astype(bool),
        "paired": cells["n_failed_paired"] > 0,
    }
    out = {}
    for kind in BOUNDARY_KINDS:
        hit = sel & crit[kind]
        out[kind] = float(cells["gamma"][hit].min()) if hit.any() else float("inf")
    return out


# ---------------------------------------------------------------- running the batches


def _base_gains(rule: str) -> dict[str, Any]:
    _, g = load_gains(data_dir("gains") / GAIN_FILES[rule])
    g = dict(g)
    g["adaptation"] = rule
    for i in (1, 2, 3):
        g[f"gamma{i}"] = 0.0
    return g


def _tests(p: Params) -> dict[str, tuple[Any, Any, bool]]:
    """test → (scene, trajectory, meniscus)."""
    from magcarrier.experiments._common import planned
    from magcarrier.planning.trajectory import Trajectory

    out = {}
    for test, scene_name, speed, men in (
        ("wall", "wall_goal", p.wall_speed, True),
        ("fig8", "paper", p.fig8_speed, False),
    ):
        scene, path = planned(scene_name)
        out[test] = (scene, Trajectory.from_path(path, speed=speed), men)
    return out


def _change_pct(res: SimResult, name: str) -> NDArray:
    """Largest |k - k(0)|/k(0) over time and both axes, %, shape (B,)."""
    g = res.gains[name]
    g0 = g[:1]
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(g - g0) / np.where(g0 > 0, g0, np.nan)
    return np.nanmax(np.where(np.isfinite(rel), rel, np.inf), axis=(0, 2)) * 100.0


def _groups(variants: tuple[PlantVariant, ...]) -> list[tuple[PlantVariant, ...]]:
    """Variants that differ only in the force error share one batch (force_scale array)."""
    groups: dict[tuple, list[PlantVariant]] = {}
    for v in variants:
        key = (v.model, v.core_factor, v.sampling, v.noise_std, v.brownian, v.current_levels)
        groups.setdefault(key, []).append(v)
    return [tuple(g) for g in groups.values()]


def _group_system(group: tuple[PlantVariant, ...], per_plant: int) -> System:
    """One system for the group: the first variant's, with a (B,) force scale."""
    system = group[0].system()
    if len(group) == 1:
        return system
    fs = np.repeat([(1.0 + v.force_error) for v in group], per_plant)
    return replace(system, plant=replace(system.plant, force_scale=fs))


def _simulate(
    gains: dict[str, Any],
    traj: Any,
    group: tuple[PlantVariant, ...],
    men: bool,
    p: Params,
    per_plant: int,
    seeds: int | ArrayLike = 0,
) -> tuple[SimResult, System]:
    """Simulate the (per_plant,) gain and seed batch once per plant of ``group``
    (plant-major) on the compiled kernel."""
    system = _group_system(group, per_plant)
    tiled = {
        k: (np.tile(v, len(group)) if isinstance(v, np.ndarray) else v) for k, v in gains.items()
    }
    if len(group) > 1:  # every field batched the same way (scalars broadcast)
        tiled = {
            k: (
                np.full(per_plant * len(group), v)
                if k.startswith("gamma") and np.ndim(v) == 0
                else v
            )
            for k, v in tiled.items()
        }
    seed_arg = int(seeds) if np.ndim(seeds) == 0 else [int(s) for s in np.tile(seeds, len(group))]
    ctrl = controller_from_gains("anpid", tiled, system)
    with np.errstate(all="ignore"):
        res = simulate(
            traj,
            ctrl,
            system,
            sampling=group[0].sampling,
            disturbances=group[0].disturbances(men),
            seed=seed_arg,
            settle_time=p.settle_time,
            engine="numba",
        )
    return res, system


def _copy_run(res: SimResult) -> SimResult:
    """A batch of one that owns its arrays (no view keeping a large batch alive)."""
    changes: dict[str, Any] = {}
    for f in fields(res):
        v = getattr(res, f.name)
        if isinstance(v, np.ndarray):
            changes[f.name] = v.copy()
        elif isinstance(v, dict):
            changes[f.name] = {
                k: (x.copy() if isinstance(x, np.ndarray) else x) for k, x in v.items()
            }
    return replace(res, **changes)


def _over_seeds(
    gammas: dict[str, NDArray],
    rule: str,
    test: tuple[Any, Any, bool],
    group: tuple[PlantVariant, ...],
    p: Params,
    seeds: NDArray,
    keep_first: bool = False,
) -> tuple[dict[str, NDArray], list[SimResult]]:
    """Run ``G`` gain sets × ``seeds`` on every plant of ``group``, split over the seeds
    into batches of at most :data:`MAX_RUNS` runs.

    Parameters
    ----------
    gammas : dict
        ``gamma1..3`` arrays of shape (G,).

    Returns
    -------
    out : dict
        ``sse`` (µm), ``ise`` (mm²·s), ``diverged``, ``change_kp|ki|kd`` (%), each of
        shape (P, G, S).
    first : list of SimResult
        With ``keep_first``: per plant, gain set 0 on the first seed (own arrays).
    """
    scene, traj, men = test
    n_g = next(iter(gammas.values())).size
    n_p, n_s = len(group), seeds.size
    chunk = max(1, MAX_RUNS // (n_p * n_g))
    parts: dict[str, list[NDArray]] = {}
    first: list[SimResult] = []
    for start in range(0, n_s, chunk):
        cs = seeds[start : start + chunk]
        c = cs.size
        gains = {**_base_gains(rule), **{k: np.repeat(v, c) for k, v in gammas.items()}}
        res, _ = _simulate(gains, traj, group, men, p, n_g * c, np.tile(cs, n_g))
        m = res.metrics(scene)
        vals = {
            "sse": m.sse * M_TO_UM,
            "ise": m.ise.sum(axis=1) * M2_TO_MM2,
            "diverged": np.asarray(res.info["diverged"], dtype=bool),
            **{f"change_{k}": _change_pct(res, k) for k in ("kp", "ki", "kd")},
        }
        for k, v in vals.items():
            parts.setdefault(k, []).append(v.reshape(n_p, n_g, c))
        if keep_first and start == 0:
            first = [_copy_run(res.run(q * n_g * c)) for q in range(n_p)]
        del res, m
    return {k: np.concatenate(v, axis=2) for k, v in parts.items()}, first


def _worst(x: NDArray) -> NDArray:
    """Largest finite value along the last axis, kept as a (..., 1) axis (inf if none).

    With no finite value (every fixed-gain seed diverged) the reference is ``+inf``: no
    run is then "markedly worse than not adapting", only a non-finite run fails, and a
    γ that stays finite there scores 0 relative to it (better than diverging)."""
    x = np.asarray(x, dtype=float)
    fin = np.isfinite(x)
    w = np.max(np.where(fin, x, -np.inf), axis=-1, keepdims=True)
    return np.where(fin.any(axis=-1, keepdims=True), w, np.inf)


def _failed(
    diverged: NDArray, sse: NDArray, ise: NDArray, test: str, p: Params, paired: bool = False
) -> NDArray:
    """The stated failure criterion, arrays (G, S) whose row 0 is the fixed-gain runs
    on the same seeds: against the fixed gains' worst seed, or (``paired``) each run
    against its own seed's."""
    ise0, sse0 = (ise[:1], sse[:1]) if paired else (_worst(ise[:1]), _worst(sse[:1]))
    with np.errstate(invalid="ignore"):
        bad = diverged | ~np.isfinite(ise) | (ise > p.fail_factor * ise0)
        if test == "wall":
            floor = np.maximum(sse0, p.sse_floor * M_TO_UM)
            bad |= ~np.isfinite(sse) | (sse > p.fail_factor * floor)
    return bad


def _ratio(a: NDArray, b: NDArray) -> NDArray:
    """a / b with a non-finite ratio counted as +inf (worst)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.asarray(a, dtype=float) / np.asarray(b, dtype=float)
    return np.where(np.isfinite(r), r, np.inf)


def _by_seed(sweep: dict[str, NDArray], sel: NDArray, col: str) -> tuple[NDArray, NDArray]:
    order = np.argsort(sweep["seed"][sel], kind="stable")
    return sweep["seed"][sel][order], np.asarray(sweep[col][sel], dtype=float)[order]


def _choose(sweep: dict[str, NDArray], rule: str, gname: str, allowed: NDArray) -> float:
    """γ (0 or one of ``allowed``) minimising, over tests and plants, the figure of
    merit's worst seed relative to the fixed gains' worst seed (same seeds)."""
    best, best_score = 0.0, 1.0
    sel_r = sweep["rule"] == rule
    for g in allowed:
        score = -np.inf
        for test, metric in (("wall", "sse_um"), ("fig8", "ise_mm2s")):
            sel_t = sel_r & (sweep["test"] == test)
            for plant in np.unique(sweep["plant"][sel_t]):
                base = sel_t & (sweep["plant"] == plant)
                s_a, a = _by_seed(
                    sweep, base & (sweep["gain"] == gname) & (sweep["gamma"] == g), metric
                )
                s_b, b = _by_seed(sweep, base & (sweep["gain"] == "none"), metric)
                require(np.array_equal(s_a, s_b), "sweep", "seeds", "the same seeds per cell")
                if a.size:
                    worst = np.where(np.isfinite(a), a, np.inf).max()
                    score = max(score, float(_ratio(worst, _worst(b)[0])))
        if score < best_score:
            best, best_score = float(g), score
    return best


_SWEEP_COLUMNS = ("rule", "test", "plant", "gain", "gamma", "seed", "sse_um", "ise_mm2s",
                  "failed", "failed_paired", "change_pct")  # fmt: skip


def _summary(block: dict[str, NDArray], test: str) -> dict[str, NDArray]:
    """Per gain row of a (G, S) block: the cell statistics over the seeds."""
    n = block["sse"].shape[1]
    k = block["failed"].sum(axis=1)
    lo, hi = failure_interval(k, np.full(k.shape, n))
    sse = median_interval(block["sse"])
    ise = median_interval(block["ise"])
    merit = block[_MERIT[test]]
    return {
        "n_seeds": np.full(k.shape, n),
        "n_failed": k,
        "fail_frac": k / n,
        "fail_lo": lo,
        "fail_hi": hi,
        "failed_first": block["failed_paired"][:, 0],
        "n_failed_paired": block["failed_paired"].sum(axis=1),
        "sse_med_um": sse[0],
        "sse_lo_um": sse[1],
        "sse_hi_um": sse[2],
        "ise_med_mm2s": ise[0],
        "ise_lo_mm2s": ise[1],
        "ise_hi_mm2s": ise[2],
        "rel_worst": _ratio(
            np.where(np.isfinite(merit), merit, np.inf).max(axis=1), _worst(merit[:1])[0]
        ),
        "rel_med_paired": np.median(_ratio(merit, merit[:1]), axis=1),
        "change_pct_max": block["change"].max(axis=1),
    }


def run(params: Params | None = None) -> Result:
    """Run the sweep over the seeds, find the boundaries, choose γ and run the chosen sets.

    Parameters
    ----------
    params : Params, optional
        Default ``Params()`` (the full study).

    Returns
    -------
    Result
    """
    from magcarrier.paper import b_label

    p = params or Params()
    seeds = p.seeds
    tests = _tests(p)
    groups = _groups(plant_variants(p.plants))
    blocks: dict[tuple[str, str, str], dict[str, NDArray]] = {}
    for group in groups:
        for test, spec in tests.items():
            for rule in RULES:
                gs = np.asarray(p.gammas(rule))
                names = np.array(["none"] + [f"gamma{i}" for i in (1, 2, 3) for _ in gs])
                gam = np.concatenate([[0.0], gs, gs, gs])
                gammas = {f"gamma{i}": np.where(names == f"gamma{i}", gam, 0.0) for i in (1, 2, 3)}
                out, _ = _over_seeds(gammas, rule, spec, group, p, seeds)
                for q, variant in enumerate(group):
                    d = {k: v[q] for k, v in out.items()}
                    change = np.zeros_like(d["sse"])
                    for gname, k in _ADAPTED.items():
                        change[names == gname] = d[f"change_{k}"][names == gname]
                    blocks[rule, test, variant.name] = {
                        "gain": names,
                        "gamma": gam,
                        "sse": d["sse"],
                        "ise": d["ise"],
                        "failed": _failed(d["diverged"], d["sse"], d["ise"], test, p),
                        "failed_paired": _failed(d["diverged"], d["sse"], d["ise"], test, p, True),
                        "change": change,
                    }
    sweep, cells = _tables_of(blocks, seeds)
    boundary: dict[str, dict[tuple[str, str], float]] = {k: {} for k in BOUNDARY_KINDS}
    chosen: dict[str, dict[str, float]] = {}
    for rule in RULES:
        gs = np.asarray(p.gammas(rule))
        chosen[rule] = {}
        for gname in _ADAPTED:
            b = boundaries(cells, rule, gname)
            for kind in BOUNDARY_KINDS:
                boundary[kind][rule, gname] = b[kind]
            ok = gs[gs <= b["onset"] / p.margin * (1 + 1e-9)]
            chosen[rule][gname] = _choose(sweep, rule, gname, ok)
    chosen_runs: dict[tuple[str, str, str], SimResult] = {}
    chosen_metrics: dict[tuple[str, str, str], dict[str, Any]] = {}
    for group in groups:
        for test, spec in tests.items():
            for rule in RULES:
                gammas = {k: np.array([v]) for k, v in chosen[rule].items()}
                out, first = _over_seeds(gammas, rule, spec, group, p, seeds, keep_first=True)
                for q, variant in enumerate(group):
                    key = (rule, test, variant.name)
                    fixed = blocks[key]
                    two = {k: np.vstack([fixed[k][0], out[k][q, 0]]) for k in ("sse", "ise")}
                    div = np.vstack([np.zeros(seeds.size, bool), out["diverged"][q, 0]])
                    block = {
                        **two,
                        "failed": _failed(div, two["sse"], two["ise"], test, p),
                        "failed_paired": _failed(div, two["sse"], two["ise"], test, p, True),
                        "change": np.zeros_like(two["sse"]),
                    }
                    s = {k: v[1] for k, v in _summary(block, test).items()}
                    chosen_runs[key] = first[q]
                    chosen_metrics[key] = {
                        "sse_um": float(s["sse_med_um"]),
                        "sse_lo_um": float(s["sse_lo_um"]),
                        "sse_hi_um": float(s["sse_hi_um"]),
                        "ise_mm2s": float(s["ise_med_mm2s"]),
                        "ise_lo_mm2s": float(s["ise_lo_mm2s"]),
                        "ise_hi_mm2s": float(s["ise_hi_mm2s"]),
                        "fixed_sse_um": float(np.median(two["sse"][0])),
                        "fixed_ise_mm2s": float(np.median(two["ise"][0])),
                        "n_failed": int(s["n_failed"]),
                        "n_seeds": int(s["n_seeds"]),
                        "fail_lo": float(s["fail_lo"]),
                        "fail_hi": float(s["fail_hi"]),
                        "failed": bool(s["n_failed"] > 0),
                        "n_failed_paired": int(s["n_failed_paired"]),
                        "rel_worst": float(s["rel_worst"]),
                        "rel_med_paired": float(s["rel_med_paired"]),
                        **{
                            f"change_pct_{k}": float(out[f"change_{k}"][q, 0].max())
                            for k in ("kp", "ki", "kd")
                        },
                    }
    scale = System.build("paper").output_scale
    return Result(p, sweep, cells, boundary, chosen, chosen_runs, chosen_metrics, scale, b_label())


def _tables_of(
    blocks: dict[tuple[str, str, str], dict[str, NDArray]], seeds: NDArray
) -> tuple[dict[str, NDArray], dict[str, NDArray]]:
    """The flat per-seed sweep and the per-cell summary of the (G, S) blocks."""
    sweep: dict[str, list[NDArray]] = {k: [] for k in _SWEEP_COLUMNS}
    cells: dict[str, list[NDArray]] = {}
    for (rule, test, plant), b in blocks.items():
        n_g, n_s = b["sse"].shape
        label = {"rule": rule, "test": test, "plant": plant}
        for k, v in label.items():
            sweep[k].append(np.full(n_g * n_s, v))
            cells.setdefault(k, []).append(np.full(n_g, v))
        sweep["gain"].append(np.repeat(b["gain"], n_s))
        sweep["gamma"].append(np.repeat(b["gamma"], n_s))
        sweep["seed"].append(np.tile(seeds, n_g))
        for col, k in (("sse_um", "sse"), ("ise_mm2s", "ise"), ("failed", "failed"),
                       ("failed_paired", "failed_paired"), ("change_pct", "change")):  # fmt: skip
            sweep[col].append(b[k].ravel())
        cells.setdefault("gain", []).append(b["gain"])
        cells.setdefault("gamma", []).append(b["gamma"])
        for k, v in _summary(b, test).items():
            cells.setdefault(k, []).append(v)
    return (
        {k: np.concatenate(v) for k, v in sweep.items()},
        {k: np.concatenate(v) for k, v in cells.items()},
    )


def tables(res: Result) -> dict[str, dict[str, NDArray]]:
    """CSV tables: the per-seed sweep, the per-cell summary and the chosen sets' metrics.

    Parameters
    ----------
    res : Result

    Returns
    -------
    dict
        ``adaptation_sweep`` (one row per run and seed: γ in loop units, SSE µm, ISE
        mm²·s, failed, gain change %), ``adaptation_cells`` (one row per cell: failure
        fraction and its 95 % Wilson interval, medians and 95 % intervals) and
        ``adaptation_chosen``.
    """
    keys = list(res.chosen_metrics)
    chosen = {
        "rule": np.array([k[0] for k in keys]),
        "test": np.array([k[1] for k in keys]),
        "plant": np.array([k[2] for k in keys]),
        **{
            f"chosen_{g}": np.array([res.chosen[k[0]][g] for k in keys])
            for g in ("gamma1", "gamma2", "gamma3")
        },
        **{
            c: np.array([res.chosen_metrics[k][c] for k in keys])
            for c in next(iter(res.chosen_metrics.values()))
        },
    }
    return {
        "adaptation_sweep": dict(res.sweep),
        "adaptation_cells": dict(res.cells),
        "adaptation_chosen": chosen,
    }


def figures(res: Result) -> dict[str, Any]:
    """The failure fractions over the seeds, the figures of merit (median and 95 %
    interval: SSE on the wall test, ISE on the Fig 8 path) and the chosen sets' gain
    trajectories (first seed) (:mod:`magcarrier.plotting.adaptation`)."""
    from magcarrier.plotting import adaptation as pl

    b = res.boundary
    return {
        "adaptation_failure": pl.plot_adaptation_failure(
            res.cells, b["onset"], b["all"], res.chosen, res.params.n_seeds, CONFIDENCE
        ),
        "adaptation_sse": pl.plot_adaptation_map(
            res.cells,
            b["onset"],
            res.chosen,
            "wall",
            ("sse_med_um", "sse_lo_um", "sse_hi_um"),
            "SSE on the wall test (µm)",
            CONFIDENCE,
        ),
        "adaptation_ise": pl.plot_adaptation_map(
            res.cells,
            b["onset"],
            res.chosen,
            "fig8",
            ("ise_med_mm2s", "ise_lo_mm2s", "ise_hi_mm2s"),
            "ISE on the Fig 8 path (mm²·s)",
            CONFIDENCE,
        ),
        "adaptation_gains": pl.plot_adaptation_gains(
            {k: v for k, v in res.chosen_runs.items() if k[2] == "paper"}, res.scale
        ),
    }


def _pct(lo: float, hi: float) -> str:
    return f"{_level()} CI {lo * 100:.0f}–{hi * 100:.0f} %"


def _sel(res: Result, rule: str, gname: str, gamma: float | None = None) -> NDArray:
    c = res.cells
    sel = (c["rule"] == rule) & (c["gain"] == gname)
    return sel if gamma is None else sel & (c["gamma"] == gamma)


def _at(res: Result, rule: str, gname: str, gamma: float, col: str = "n_failed") -> str:
    """Where cells fail at ``gamma`` (count column ``col``): how many cells, the worst one
    with its 95 % Wilson interval."""
    c = res.cells
    idx = np.flatnonzero(_sel(res, rule, gname, gamma))
    bad = idx[c[col][idx] > 0]
    n = int(c["n_seeds"][idx[0]])
    if bad.size == 0:
        hi = float(failure_interval(0, n)[1])
        return f"0/{n} seeds fail in each of the {idx.size} test/plant cells ({_pct(0.0, hi)})"
    w = bad[np.argmax(c[col][bad])]
    k = int(c[col][w])
    lo, hi = (float(v) for v in failure_interval(k, n))
    return (
        f"failures in {bad.size} of {idx.size} test/plant cells, most in {c['test'][w]}/{c['plant'][w]}: "
        f"{k}/{n} seeds ({_pct(lo, hi)})"
    )


def _below(res: Result, rule: str, gname: str, gamma: float) -> float | None:
    """The largest swept γ below ``gamma`` (None if ``gamma`` is the smallest)."""
    gs = np.asarray(res.params.gammas(rule))
    lower = gs[gs < gamma]
    return float(lower.max()) if lower.size else None


def _survives(res: Result, rule: str, gname: str) -> str:
    b = {k: res.boundary[k][rule, gname] for k in BOUNDARY_KINDS}
    n, s0 = res.params.n_seeds, int(res.params.seed)
    every = (
        f"every seed fails from {b['all']:.3g}"
        if np.isfinite(b["all"])
        else "no swept γ fails on every seed"
    )
    if not np.isfinite(b["onset"]) and not np.isfinite(b["single"]):
        return f"no seed of {n} fails in the swept range, nor seed {s0} alone"
    if b["single"] == b["onset"] == b["all"]:
        return (
            f"the single-seed boundary (seed {s0}) survives: failures start and every one of the "
            f"{n} seeds fails at the same γ"
        )
    if b["single"] == b["onset"]:
        return (
            f"the single-seed boundary (seed {s0}) survives as the onset, but not every seed fails "
            f"there ({every})"
        )
    return (
        f"the single-seed boundary (seed {s0}: {_fmt_g(b['single'])}) does not survive: over {n} "
        f"seeds failures start at {_fmt_g(b['onset'])}, {every}"
    )


def _worst_rel(res: Result, rule: str, gname: str, gamma: float) -> float:
    if gamma == 0:
        return 1.0
    return float(res.cells["rel_worst"][_sel(res, rule, gname, gamma)].max())


def _fmt_g(g: float) -> str:
    return "none in the swept range" if not np.isfinite(g) else f"{g:.3g}"


def _fixed_spread(res: Result) -> str:
    """The widest spread over the seeds of the fixed gains' figure of merit (test/plant)."""
    sw = res.sweep
    best = None
    for test, col, unit in (("wall", "sse_um", "µm"), ("fig8", "ise_mm2s", "mm²·s")):
        for plant in res.params.plants:
            sel = (sw["rule"] == RULES[0]) & (sw["test"] == test) & (sw["plant"] == plant)
            v = np.asarray(sw[col][sel & (sw["gain"] == "none")], dtype=float)
            v = v[np.isfinite(v)]
            if v.size and v.min() > 0 and (best is None or v.max() / v.min() > best[0]):
                best = (v.max() / v.min(), test, plant, col, unit, v.min(), v.max())
    if best is None:
        return ""
    r, test, plant, col, unit, lo, hi = best
    what = "SSE" if col == "sse_um" else "ISE"
    return (
        f"The fixed gains' own outcome depends on the noise draw, most on {test}/{plant}: {what} "
        f"{lo:.3g}–{hi:.3g} {unit} over the {res.params.n_seeds} seeds (max/min {r:.3g})."
    )


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows and notes of the adaptation study.

    Parameters
    ----------
    res : Result

    Returns
    -------
    rows : list of Row
        Per rule and gain: the four boundaries (onset, every-seed and paired onset over
        the seeds, single seed) and the chosen γ; per rule and test: the chosen set's SSE / ISE
        (median over the seeds, 95 % interval) against the fixed gains (paper plant)
        and how far the gains moved (%).
    notes : str
        Markdown notes, every number formatted from ``res``.
    """
    p = res.params
    n = p.n_seeds
    rows: list[Row] = []
    for rule in RULES:
        swept = f"swept {min(p.gammas(rule)):.3g}–{max(p.gammas(rule)):.3g}"
        for i, k in zip((1, 2, 3), ("k_p", "k_i", "k_d"), strict=True):
            g = f"gamma{i}"
            b = {kind: res.boundary[kind][rule, g] for kind in BOUNDARY_KINDS}

            def val(x: float) -> float | str:
                return x if np.isfinite(x) else "none in range"

            what = f"γ{i} ({k})"
            on = b["onset"]
            rows += [
                Row("Eq 26", f"{what} failure onset over {n} seeds, {RULE_LABELS[rule]}", "not given",
                    val(on), GAMMA_UNITS[rule],
                    f"smallest swept γ{i} with the failure fraction's {_level()} Wilson lower bound > 0 (≥ 1 of {n} seeds "
                    f"fails) on any test/plant ({', '.join(p.plants)}); {swept}"
                    + (f"; there {_at(res, rule, g, on)}" if np.isfinite(on) else "")),
                Row("Eq 26", f"{what} every-seed failure, {RULE_LABELS[rule]}", "not given",
                    val(b["all"]), GAMMA_UNITS[rule],
                    f"smallest swept γ{i} at which all {n} seeds fail on some test/plant; {swept}"),
                Row("Eq 26", f"{what} single-seed boundary (seed {p.seed}), {RULE_LABELS[rule]}", "not given",
                    val(b["single"]), GAMMA_UNITS[rule], _survives(res, rule, g)),
                Row("Eq 26", f"{what} paired failure onset over {n} seeds, {RULE_LABELS[rule]}", "not given",
                    val(b["paired"]), GAMMA_UNITS[rule],
                    f"smallest swept γ{i} at which ≥ 1 seed fails against the fixed-gain run of its own seed"
                    + (f"; there {_at(res, rule, g, b['paired'], 'n_failed_paired')}"
                       if np.isfinite(b["paired"]) else "")),
                Row("Eq 26", f"{what} chosen, {RULE_LABELS[rule]}", "not given", res.chosen[rule][g],
                    GAMMA_UNITS[rule],
                    f"γ ≥ {p.margin:g}x below the onset minimising, over tests and plants, the worst seed's "
                    f"SSE (wall) / ISE (Fig 8) relative to the fixed gains' worst of the {n} seeds: "
                    f"{_worst_rel(res, rule, g, res.chosen[rule][g]):.3g}"),
            ]  # fmt: skip
    plant = "paper" if "paper" in p.plants else p.plants[0]
    for rule in RULES:
        for test, metric, unit in (("wall", "sse", "µm"), ("fig8", "ise", "mm²·s")):
            cm = res.chosen_metrics[rule, test, plant]
            col = {"sse": "sse_um", "ise": "ise_mm2s"}[metric]
            lo, hi = cm[col.replace("_", "_lo_", 1)], cm[col.replace("_", "_hi_", 1)]
            ci = (
                f"[{lo:.3g}, {hi:.3g}]"
                if np.isfinite(lo) and np.isfinite(hi)
                else "n/a (too few seeds)"
            )
            rows.append(
                Row(
                    "Eq 26",
                    f"{metric.upper()}, {test} test, chosen γ, {RULE_LABELS[rule]} ({plant} plant)",
                    "—",
                    cm[col],
                    unit,
                    f"median over {cm['n_seeds']} seeds, {_level()} interval {ci} {unit}; fixed gains (all γ = 0) "
                    f"median {cm['fixed_' + col]:.3g} {unit}; fails on {cm['n_failed']}/{cm['n_seeds']} seeds; "
                    f"gains moved by at most k_p {cm['change_pct_kp']:.3g} %, k_i {cm['change_pct_ki']:.3g} %, "
                    f"k_d {cm['change_pct_kd']:.3g} %",
                )
            )
    rows += _shipped_rows(res)
    return rows, _notes(res, plant)


def _shipped_rows(res: Result) -> list[Row]:
    """Whether the shipped ``anpid_adapted_<rule>.json`` hold this run's chosen γ."""
    out = []
    for rule in RULES:
        path = data_dir("gains") / f"anpid_adapted_{rule}.json"
        chosen = " / ".join(f"{res.chosen[rule][g]:.3g}" for g in ("gamma1", "gamma2", "gamma3"))
        if not path.is_file():
            out.append(Row("Eq 26", f"shipped {path.name}", "—", "missing", "",
                           f"this run chose {chosen}; write it with `python -m magcarrier.experiments.adaptation --write-gains data/gains`"))  # fmt: skip
            continue
        _, g = load_gains(path)
        shipped = tuple(float(g.get(f"gamma{i}", 0.0)) for i in (1, 2, 3))
        same = np.allclose(shipped, [res.chosen[rule][f"gamma{i}"] for i in (1, 2, 3)], rtol=1e-9)
        out.append(
            Row(
                "Eq 26",
                f"shipped {path.name}: γ1 / γ2 / γ3",
                "—",
                " / ".join(f"{v:.3g}" for v in shipped),
                GAMMA_UNITS[rule],
                "equal to this run's choice"
                if same
                else f"differs from this run's choice ({chosen}; quick run or changed inputs): regenerate with "
                "`python -m magcarrier.experiments.adaptation --write-gains data/gains`",
            )
        )
    return out


def _notes(res: Result, plant: str) -> str:
    p = res.params
    n = p.n_seeds
    lines = [
        f"**Set-up.** Each γ_i swept alone from the hand gains (the other two at 0); paper model "
        f"{res.b_label}; wall test at {p.wall_speed * 1e6:.0f} µm/s with the meniscus, Fig 8 path at "
        f"{p.fig8_speed * 1e3:g} mm/s; plants: {', '.join(p.plants)}; every cell on {n} noise seeds "
        f"({p.seed}–{p.seed + n - 1}), the fixed gains on the same seeds. "
        f"A run fails when its output becomes non-finite, its ISE exceeds {p.fail_factor:g}x the "
        f"fixed gains' worst ISE over the seeds, or (wall) its SSE exceeds {p.fail_factor:g}x "
        f"max(fixed gains' worst SSE, {p.sse_floor * 1e6:g} µm); **paired**, each run is instead "
        "compared with the fixed-gain run of its own seed. Boundaries, each the smallest swept γ at "
        f"which on some test/plant: **onset** — the failure fraction's {_level()} Wilson lower bound exceeds 0 "
        f"(at least one seed fails); **every seed** — all {n} seeds fail; **single seed** — seed "
        f"{p.seed} fails, paired (the one-draw boundary of the earlier study); **paired onset** — at "
        f"least one seed fails, paired. {_fixed_spread(res)} Chosen γ: among 0 and the swept values at "
        f"least {p.margin:g}x below the onset, the one minimising, over tests and plants, the worst "
        "seed's SSE (wall) / ISE (Fig 8) relative to the fixed gains' worst seed, 0 = fixed gains. "
        f"Figure `adaptation_failure.png`: failure fraction vs γ with its {_level()} Wilson interval per test "
        "and plant.",
        "",
    ]
    for rule in RULES:
        parts = []
        for i in (1, 2, 3):
            g = f"gamma{i}"
            on = res.boundary["onset"][rule, g]
            if np.isfinite(on):
                s = f"γ{i}: failures start at {on:.3g} ({_at(res, rule, g, on)})"
                below = _below(res, rule, g, on)
                if below is not None:
                    s += f"; at {below:.3g} {_at(res, rule, g, below)}"
            else:
                top = max(p.gammas(rule))
                s = f"γ{i} does not fail up to {top:.3g} ({_at(res, rule, g, top)})"
            s += f"; {_survives(res, rule, g)}"
            pb = res.boundary["paired"][rule, g]
            if np.isfinite(pb) and pb < on:
                s += (
                    f"; paired, failures start already at {pb:.3g} "
                    f"({_at(res, rule, g, pb, 'n_failed_paired')})"
                )
            parts.append(s)
        ch = res.chosen[rule]
        moved = []
        for test in TESTS:
            cm = res.chosen_metrics[rule, test, plant]
            moved.append(
                f"{test}: k_p {cm['change_pct_kp']:.2g} %, k_i {cm['change_pct_ki']:.2g} %, "
                f"k_d {cm['change_pct_kd']:.2g} %"
            )
        nd = [(k, v) for k, v in res.chosen_metrics.items() if k[0] == rule and v["failed"]]
        n_cases = len(p.plants) * len(TESTS)
        where = [f"{t}/{pl} on {v['n_failed']}/{n} seeds" for (_, t, pl), v in nd]
        lines.append(
            f"**{RULE_TITLES[rule]}** ({GAMMA_UNITS[rule]}). " + ". ".join(parts)
            + f". Chosen γ1, γ2, γ3 = {ch['gamma1']:.3g}, {ch['gamma2']:.3g}, {ch['gamma3']:.3g}; together, "
            f"on the {plant} plant, the gains move by at most ({'; '.join(moved)}) over {n} seeds. "
            + (f"The combined set fails in {len(nd)} of {n_cases} test/plant cases "
               f"({', '.join(where)})." if nd else
               f"The combined set fails on none of the {n} seeds in any of the {n_cases} test/plant cases.")
        )  # fmt: skip
        lines.append("")
    return "\n".join(lines).strip()


def _gain_note(rule: str, p: Params) -> str:
    """The ``note`` of the written ``anpid_adapted_<rule>.json``."""
    return (
        f"{GAIN_FILES[rule]}'s initial gains with the γ chosen by the adaptation study: γ at least "
        f"{p.margin:g}x below the failure onset (any of {p.n_seeds} seeds fails, against the fixed "
        "gains' worst seed) minimising, over the tests "
        f"{TESTS} and plants {p.plants}, the worst seed's SSE (wall) / ISE (fig8) relative to the "
        "fixed gains' worst seed; regenerate with "
        "`python -m magcarrier.experiments.adaptation --write-gains data/gains`"
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m magcarrier.experiments.adaptation --write-gains DIR``: run the full study
    and write the chosen sets as gain files (``anpid_adapted_<rule>.json``)."""
    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--write-gains", type=str, default=None, metavar="DIR")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    res = run(Params.quick_params() if args.quick else Params())
    for rule in RULES:
        onset = {g: res.boundary["onset"][rule, g] for g in res.chosen[rule]}
        print(rule, res.chosen[rule], onset)
        if args.write_gains:
            g = {**_base_gains(rule), **res.chosen[rule]}
            save_gains(
                f"{args.write_gains}/anpid_adapted_{rule}.json",
                "anpid",
                g,
                source="magcarrier.experiments.adaptation (chosen γ)",
                note=_gain_note(rule, res.params),
                boundary={g_: (b if np.isfinite(b) else None) for g_, b in onset.items()},
            )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
