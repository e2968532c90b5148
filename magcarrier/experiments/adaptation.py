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
combination of Fig 15. Every run of one (test, plant, rule) is one batch of
:func:`magcarrier.control.simulator.simulate` (γ arrays of shape (B,)), all on the same
noise seed (common random numbers), beside the fixed-gain run (every γ = 0).

**Failure** (stated criterion): a run fails when its output became non-finite, or
its ISE exceeds :attr:`Params.fail_factor` times the fixed-gain run's, or (wall test)
its SSE exceeds ``fail_factor`` times the larger of the fixed-gain SSE and
:attr:`Params.sse_floor` (≈ the noise level): the adaptation diverges or makes the loop
markedly worse than not adapting. The **boundary** of a rule and gain is the smallest
swept γ that fails in any test and plant. The **chosen γ** (a performance criterion
with a robustness margin, not a fit to a paper number): among ``γ = 0`` and the swept
values at least :attr:`Params.margin` below the boundary, the one that minimises the
worst case over tests and plants of the figure of merit relative to the fixed gains
(SSE/SSE₀ on the wall test, ISE/ISE₀ on the Fig 8 path). The chosen
``γ_1, γ_2, γ_3`` of each rule are then run together on every test and plant, and
their gains' trajectories are logged.

``python -m magcarrier.experiments.adaptation --write-gains data/gains`` runs the full
study and writes the chosen sets as ``anpid_adapted_mit.json`` and
``anpid_adapted_normalized.json`` (used by :mod:`magcarrier.experiments.ablation`).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.control.disturbances import Disturbances, Meniscus, Mismatch, Sampling
from magcarrier.control.metrics import M2_TO_MM2, M_TO_UM
from magcarrier.control.simulator import SimResult, System, simulate
from magcarrier.control.tuning import controller_from_gains, load_gains, save_gains
from magcarrier.reporting.report import Row
from magcarrier.resources import data_dir
from magcarrier.validation import require, require_positive

__all__ = [
    "GAIN_FILES",
    "PLANTS",
    "RULES",
    "TESTS",
    "Params",
    "PlantVariant",
    "Result",
    "figures",
    "main",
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

RULE_LABELS = {"mit": "paper's MIT rule", "normalized": "normalised MIT rule"}
RULE_TITLES = {"mit": "Paper's MIT rule", "normalized": "Normalised MIT rule"}
GAMMA_UNITS = {"mit": "loop units per (m²·s)", "normalized": "loop units per s"}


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
        Small sizes for tests (paper plant, three γ per rule, short settling).
    gammas_mit, gammas_normalized : tuple of float
        Swept γ of each rule (> 0, increasing).
    plants : tuple of str
        Plant variants (:data:`PLANTS`).
    wall_speed, fig8_speed : float
        Average speeds of the two tests, m/s (> 0).
    settle_time : float
        Time held at the goal, s (> 0).
    seed : int
        Noise seed shared by every run.
    fail_factor : float
        Divergence: ISE (and SSE) above this multiple of the fixed-gain run's (> 1).
    sse_floor : float
        Divergence on the wall test: SSE above ``fail_factor`` x max(fixed-gain SSE,
        ``sse_floor``); the floor (m, > 0, about the noise level) keeps a tiny fixed-gain
        SSE from making noise count as divergence.
    margin : float
        Chosen γ: at least this factor below the boundary (>= 1).
    """

    quick: bool = False
    gammas_mit: tuple[float, ...] = field(default_factory=lambda: _logspace(3, 10, 8))
    gammas_normalized: tuple[float, ...] = field(default_factory=lambda: _logspace(-3, 3, 7))
    plants: tuple[str, ...] = PLANTS
    wall_speed: float = 44e-6
    fig8_speed: float = 1e-3
    settle_time: float = 3.0
    seed: int = 0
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
        require(self.fail_factor > 1, "fail_factor", self.fail_factor, "> 1")
        require(self.margin >= 1, "margin", self.margin, ">= 1")

    @classmethod
    def quick_params(cls) -> Params:
        """The quick configuration (seconds): paper plant, three γ per rule, 200 µm/s."""
        return cls(
            quick=True,
            gammas_mit=(1e5, 1e7, 1e9),
            gammas_normalized=(0.1, 1.0, 10.0),
            plants=("paper",),
            wall_speed=200e-6,
            settle_time=1.0,
        )

    @classmethod
    def of(cls, quick: bool) -> Params:
        """:meth:`quick_params` when ``quick``, else the full study ``Params()``."""
        return cls.quick_params() if quick else cls()

    def gammas(self, rule: str) -> tuple[float, ...]:
        """The swept γ of ``rule``."""
        return self.gammas_mit if rule == "mit" else self.gammas_normalized


@dataclass(frozen=True, eq=False)
class Result:
    """What the study computed.

    Attributes
    ----------
    params : Params
    sweep : dict of str to ndarray
        Flat columns, one entry per run: ``rule, test, plant, gain`` (``"gamma1"`` …,
        ``"none"`` for the fixed-gain run), ``gamma``, ``sse_um``, ``ise_mm2s``,
        ``failed`` (bool, the stated criterion), ``change_pct`` (largest relative change of the swept gain
        over the run, %).
    boundary : dict of (rule, gain) to float
        Smallest diverging γ (inf: none in the swept range).
    chosen : dict of str to dict of str to float
        Per rule, the chosen ``gamma1..3``.
    chosen_runs : dict of (rule, test, plant) to SimResult
        The chosen sets' runs (batch of one).
    chosen_metrics : dict of (rule, test, plant) to dict
        ``sse_um, ise_mm2s, failed, fixed_sse_um, fixed_ise_mm2s`` and
        ``change_pct`` per gain (largest relative change, %, over both axes).
    scale : float
        Output scale of the paper system (A per loop unit).
    b_label : str
        The paper model's ``b`` (:func:`magcarrier.paper.b_label`).
    """

    params: Params
    sweep: dict[str, NDArray]
    boundary: dict[tuple[str, str], float]
    chosen: dict[str, dict[str, float]]
    chosen_runs: dict[tuple[str, str, str], SimResult]
    chosen_metrics: dict[tuple[str, str, str], dict[str, Any]]
    scale: float
    b_label: str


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
    from dataclasses import replace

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
) -> tuple[SimResult, System]:
    """Simulate the (B,) gain batch once per plant of ``group`` (plant-major)."""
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
    ctrl = controller_from_gains("anpid", tiled, system)
    with np.errstate(all="ignore"):
        res = simulate(
            traj,
            ctrl,
            system,
            sampling=group[0].sampling,
            disturbances=group[0].disturbances(men),
            seed=p.seed,
            settle_time=p.settle_time,
        )
    return res, system


def _failed(
    res: SimResult, sse: NDArray, ise: NDArray, test: str, p: Params, ref: int = 0
) -> NDArray:
    """The stated failure criterion against the fixed-gain run ``ref`` of the batch."""
    bad = res.info["diverged"] | ~np.isfinite(ise) | (ise > p.fail_factor * ise[ref])
    if test == "wall":
        bad |= sse > p.fail_factor * max(sse[ref], p.sse_floor * M_TO_UM)
    return bad


def _choose(sweep: dict[str, NDArray], rule: str, gname: str, allowed: NDArray) -> float:
    """γ (0 or one of ``allowed``) minimising the worst relative figure of merit."""
    best, best_score = 0.0, 1.0
    sel_r = sweep["rule"] == rule
    for g in allowed:
        sel = sel_r & (sweep["gain"] == gname) & (sweep["gamma"] == g)
        score = -np.inf
        for test, metric in (("wall", "sse_um"), ("fig8", "ise_mm2s")):
            for plant in np.unique(sweep["plant"][sel]):
                row = sel & (sweep["test"] == test) & (sweep["plant"] == plant)
                ref = (
                    sel_r
                    & (sweep["gain"] == "none")
                    & (sweep["test"] == test)
                    & (sweep["plant"] == plant)
                )
                score = max(score, float(sweep[metric][row][0] / sweep[metric][ref][0]))
        if score < best_score:
            best, best_score = float(g), score
    return best


_COLUMNS = (
    "rule",
    "test",
    "plant",
    "gain",
    "gamma",
    "sse_um",
    "ise_mm2s",
    "failed",
    "change_pct",
)


def run(params: Params | None = None) -> Result:
    """Run the sweep, find the boundaries, choose γ and run the chosen sets.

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
    tests = _tests(p)
    groups = _groups(plant_variants(p.plants))
    cols: dict[str, list] = {k: [] for k in _COLUMNS}
    fixed: dict[tuple[str, str, str], tuple[float, float]] = {}
    for group in groups:
        for test, (scene, traj, men) in tests.items():
            for rule in RULES:
                gs = np.asarray(p.gammas(rule))
                n = gs.size
                per = 1 + 3 * n  # run 0: fixed gains; then the γ1, γ2, γ3 sweeps
                batch = {
                    f"gamma{i}": np.concatenate(
                        [[0.0], *(gs if j == i else np.zeros(n) for j in (1, 2, 3))]
                    )
                    for i in (1, 2, 3)
                }
                res, _ = _simulate({**_base_gains(rule), **batch}, traj, group, men, p, per)
                m = res.metrics(scene)
                sse_all = m.sse * M_TO_UM
                ise_all = m.ise.sum(axis=1) * M2_TO_MM2
                chg = {k: _change_pct(res, k) for k in ("kp", "ki", "kd")}
                names = ["none"] + [f"gamma{i}" for i in (1, 2, 3) for _ in range(n)]
                gam = np.concatenate([[0.0], gs, gs, gs])
                for q, variant in enumerate(group):
                    sl = slice(q * per, (q + 1) * per)
                    sse, ise = sse_all[sl], ise_all[sl]
                    bad = _failed(res.take(sl), sse, ise, test, p)
                    fixed[rule, test, variant.name] = (float(sse[0]), float(ise[0]))
                    for j, gname in enumerate(names):
                        adapted = {"gamma1": "kp", "gamma2": "ki", "gamma3": "kd"}.get(gname)
                        cp = float(chg[adapted][q * per + j]) if adapted else 0.0
                        row = (rule, test, variant.name, gname, gam[j], sse[j], ise[j], bad[j], cp)
                        for k, v in zip(_COLUMNS, row, strict=True):
                            cols[k].append(v)
    sweep = {k: np.array(v) for k, v in cols.items()}
    boundary: dict[tuple[str, str], float] = {}
    chosen: dict[str, dict[str, float]] = {}
    for rule in RULES:
        gs = np.asarray(p.gammas(rule))
        chosen[rule] = {}
        for i in (1, 2, 3):
            gname = f"gamma{i}"
            sel = (sweep["rule"] == rule) & (sweep["gain"] == gname) & sweep["failed"]
            b = float(sweep["gamma"][sel].min()) if sel.any() else float("inf")
            boundary[rule, gname] = b
            ok = gs[gs <= b / p.margin * (1 + 1e-9)]
            chosen[rule][gname] = _choose(sweep, rule, gname, ok)
    chosen_runs: dict[tuple[str, str, str], SimResult] = {}
    chosen_metrics: dict[tuple[str, str, str], dict[str, Any]] = {}
    for group in groups:
        for test, (scene, traj, men) in tests.items():
            for rule in RULES:
                gains = {**_base_gains(rule), **{k: np.array([v]) for k, v in chosen[rule].items()}}
                res, _ = _simulate(gains, traj, group, men, p, 1)
                m = res.metrics(scene)
                for q, variant in enumerate(group):
                    fs, fi = fixed[rule, test, variant.name]
                    sse = float(m.sse[q] * M_TO_UM)
                    ise = float(m.ise[q].sum() * M2_TO_MM2)
                    one = res.run(q)
                    chosen_runs[rule, test, variant.name] = one
                    bad = _failed(one, np.array([fs, sse]), np.array([fi, ise]), test, p)
                    chosen_metrics[rule, test, variant.name] = {
                        "sse_um": sse,
                        "ise_mm2s": ise,
                        "failed": bool(bad[-1]),
                        "fixed_sse_um": fs,
                        "fixed_ise_mm2s": fi,
                        **{
                            f"change_pct_{k}": float(_change_pct(one, k)[0])
                            for k in ("kp", "ki", "kd")
                        },
                    }
    scale = System.build("paper").output_scale
    return Result(p, sweep, boundary, chosen, chosen_runs, chosen_metrics, scale, b_label())


def tables(res: Result) -> dict[str, dict[str, NDArray]]:
    """CSV tables: the sweep and the chosen sets' metrics.

    Parameters
    ----------
    res : Result

    Returns
    -------
    dict
        ``adaptation_sweep`` (one row per run: γ in loop units, SSE µm, ISE mm²·s,
        diverged, gain change %) and ``adaptation_chosen``.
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
    return {"adaptation_sweep": dict(res.sweep), "adaptation_chosen": chosen}


def figures(res: Result) -> dict[str, Any]:
    """The stability maps (SSE on the wall test, ISE on the Fig 8 path) and the chosen
    sets' gain trajectories (:mod:`magcarrier.plotting.adaptation`)."""
    from magcarrier.plotting import adaptation as pl

    return {
        "adaptation_sse": pl.plot_adaptation_map(
            res.sweep, res.boundary, res.chosen, "wall", "sse_um", "SSE on the wall test (µm)"
        ),
        "adaptation_ise": pl.plot_adaptation_map(
            res.sweep, res.boundary, res.chosen, "fig8", "ise_mm2s", "ISE on the Fig 8 path (mm²·s)"
        ),
        "adaptation_gains": pl.plot_adaptation_gains(
            {k: v for k, v in res.chosen_runs.items() if k[2] == "paper"}, res.scale
        ),
    }


def _fmt_g(g: float) -> str:
    return "none up to the largest swept" if not np.isfinite(g) else f"{g:.3g}"


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows and notes of the adaptation study.

    Parameters
    ----------
    res : Result

    Returns
    -------
    rows : list of Row
        Per rule and gain: the failure boundary and the chosen γ; per rule and test:
        the chosen set's SSE / ISE against the fixed gains (paper plant) and how far the
        gains moved (%).
    notes : str
        Markdown notes, every number formatted from ``res``.
    """
    p = res.params
    rows: list[Row] = []
    for rule in RULES:
        for i, k in zip((1, 2, 3), ("k_p", "k_i", "k_d"), strict=True):
            g = f"gamma{i}"
            b = res.boundary[rule, g]
            rows.append(
                Row(
                    "Eq 26",
                    f"γ{i} ({k}) failure boundary, {RULE_LABELS[rule]}",
                    "not given",
                    b if np.isfinite(b) else "none in range",
                    GAMMA_UNITS[rule],
                    f"smallest swept γ{i} that fails on any test/plant ({', '.join(p.plants)}); "
                    f"swept {min(p.gammas(rule)):.3g}–{max(p.gammas(rule)):.3g}",
                )
            )
            rows.append(
                Row(
                    "Eq 26",
                    f"γ{i} ({k}) chosen, {RULE_LABELS[rule]}",
                    "not given",
                    res.chosen[rule][g],
                    GAMMA_UNITS[rule],
                    f"γ ≥ {p.margin:g}x below the boundary minimising the worst SSE/SSE₀, ISE/ISE₀ over tests and plants",
                )
            )
    plant = "paper" if "paper" in p.plants else p.plants[0]
    for rule in RULES:
        for test, metric, unit in (("wall", "sse_um", "µm"), ("fig8", "ise_mm2s", "mm²·s")):
            cm = res.chosen_metrics[rule, test, plant]
            what = "SSE" if metric == "sse_um" else "ISE"
            rows.append(
                Row(
                    "Eq 26",
                    f"{what}, {test} test, chosen γ, {RULE_LABELS[rule]} ({plant} plant)",
                    "—",
                    cm[metric],
                    unit,
                    f"fixed gains (all γ = 0): {cm['fixed_' + metric]:.3g} {unit}; gains moved by at most "
                    f"k_p {cm['change_pct_kp']:.3g} %, k_i {cm['change_pct_ki']:.3g} %, k_d {cm['change_pct_kd']:.3g} %"
                    + ("; FAILS (criterion above)" if cm["failed"] else ""),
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
    lines = [
        f"**Set-up.** Each γ_i swept alone from the hand gains (the other two at 0); paper model "
        f"{res.b_label}; wall test at {p.wall_speed * 1e6:.0f} µm/s with the meniscus, Fig 8 path at "
        f"{p.fig8_speed * 1e3:g} mm/s; plants: {', '.join(p.plants)}; one noise seed shared by all runs. "
        f"A run fails when its output becomes non-finite, its ISE exceeds {p.fail_factor:g}x the "
        f"fixed-gain run's, or (wall) its SSE exceeds {p.fail_factor:g}x max(fixed-gain SSE, "
        f"{p.sse_floor * 1e6:g} µm). Chosen γ: among 0 and the swept values at least {p.margin:g}x below the "
        "boundary, the one minimising the worst case (over tests and plants) of SSE/SSE₀ (wall) and ISE/ISE₀ (Fig 8), "
        "0 = fixed gains.",
        "",
    ]
    sw = res.sweep
    for rule in RULES:
        parts = []
        for i in (1, 2, 3):
            g = f"gamma{i}"
            b = res.boundary[rule, g]
            if np.isfinite(b):
                sel = (sw["rule"] == rule) & (sw["gain"] == g) & (sw["gamma"] == b) & sw["failed"]
                where = sorted(
                    {f"{t}/{pl}" for t, pl in zip(sw["test"][sel], sw["plant"][sel], strict=True)}
                )
                parts.append(f"γ{i} fails from {b:.3g} (first in {', '.join(where)})")
            else:
                parts.append(f"γ{i} does not fail up to {max(p.gammas(rule)):.3g}")
        ch = res.chosen[rule]
        moved = []
        for test in TESTS:
            cm = res.chosen_metrics[rule, test, plant]
            moved.append(
                f"{test}: k_p {cm['change_pct_kp']:.2g} %, k_i {cm['change_pct_ki']:.2g} %, "
                f"k_d {cm['change_pct_kd']:.2g} %"
            )
        nd = [k for k, v in res.chosen_metrics.items() if k[0] == rule and v["failed"]]
        lines.append(
            f"**{RULE_TITLES[rule]}** ({GAMMA_UNITS[rule]}): " + "; ".join(parts)
            + f". Chosen γ1, γ2, γ3 = {ch['gamma1']:.3g}, {ch['gamma2']:.3g}, {ch['gamma3']:.3g}; together, "
            f"on the {plant} plant, the gains move by at most ({'; '.join(moved)}). "
            + (f"The combined set fails in {len(nd)} of {len(p.plants) * len(TESTS)} test/plant cases "
               f"({', '.join(f'{t}/{pl}' for _, t, pl in nd)})." if nd else
               f"The combined set fails in none of the {len(p.plants) * len(TESTS)} test/plant cases.")
        )  # fmt: skip
        lines.append("")
    return "\n".join(lines).strip()


def main(argv: list[str] | None = None) -> int:
    """``python -m magcarrier.experiments.adaptation --write-gains DIR``: run the full study
    and write the chosen sets as gain files (``anpid_adapted_<rule>.json``)."""
    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--write-gains", type=str, default=None, metavar="DIR")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    res = run(Params.quick_params() if args.quick else Params())
    for rule in RULES:
        print(rule, res.chosen[rule], {g: res.boundary[rule, g] for g in res.chosen[rule]})
        if args.write_gains:
            g = {**_base_gains(rule), **res.chosen[rule]}
            save_gains(
                f"{args.write_gains}/anpid_adapted_{rule}.json",
                "anpid",
                g,
                source="magcarrier.experiments.adaptation (chosen γ)",
                note=(
                    f"{GAIN_FILES[rule]}'s initial gains with the γ chosen by the adaptation study: "
                    f"γ at least {res.params.margin:g}x below the failure boundary minimising the worst "
                    "SSE/SSE0, ISE/ISE0 "
                    f"over the tests {TESTS} and plants {res.params.plants}; regenerate with "
                    "`python -m magcarrier.experiments.adaptation --write-gains data/gains`"
                ),
                boundary={
                    g_: (b if np.isfinite(b := res.boundary[rule, g_]) else None)
                    for g_ in res.chosen[rule]
                },
            )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
