"""Adaptation rates swept over noise seeds and plant variants, simulated in batches.

Where does an adaptive gain stop helping? A sweep answers it by running the A-NPID from
fixed initial gains with one adaptation rate ``γ_i`` at a time set to each value of a grid
(the other two at 0) beside the fixed-gain run (every γ = 0), on the same noise seeds
(common random numbers), on several plants (:class:`PlantVariant`). This module is the
simulation half: :func:`over_seeds` runs ``G`` gain sets × ``S`` seeds on every plant of a
group in batches of at most :data:`MAX_RUNS` runs on the compiled kernel, and
:func:`one_at_a_time` lays out the grid and keeps what each run leaves (:data:`RAW`).
Judging the runs (which failed, the boundary, the chosen γ) is
:mod:`magcarrier.analysis.adaptation_sweep`.

Plant variants that differ only in their force error share one batch: the true force's
scale becomes an array of one value per run (:func:`group_variants`), bit for bit the runs
each variant's own :class:`~magcarrier.control.simulator.System` gives.

A sweep starts each rule from its hand gains (:data:`GAIN_FILES`, :func:`base_gains`); the
rates it chooses are saved as ``data/gains/anpid_adapted_<rule>.json``, which
:func:`chosen_gains` reads back for the studies that use them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.control.disturbances import Disturbances, Meniscus, Mismatch, Sampling
from magcarrier.control.gains import controller_from_gains, load_gains
from magcarrier.control.metrics import M2_TO_MM2, M_TO_UM
from magcarrier.control.simulator import SimResult, System, simulate
from magcarrier.control.tuning import gain_motion_pct, run_ok
from magcarrier.resources import data_dir
from magcarrier.validation import require

__all__ = [
    "ADAPTED",
    "GAIN_FILES",
    "MAX_RUNS",
    "RAW",
    "RAW_CHOSEN",
    "RULES",
    "PlantVariant",
    "base_gains",
    "chosen_gains",
    "group_variants",
    "one_at_a_time",
    "over_seeds",
    "rerun_cell",
    "run_group",
]

RULES = ("mit", "normalized")
"""The two adaptation rules: the paper's MIT rule and the normalised one."""

GAIN_FILES = {"mit": "anpid_hand.json", "normalized": "anpid_hand_normalized.json"}
"""Initial gains, τ weights and bounds of each rule (``data/gains``)."""

MAX_RUNS = 600
"""Largest batch per :func:`~magcarrier.control.simulator.simulate` call (memory of the logs)."""

ADAPTED = {"gamma1": "kp", "gamma2": "ki", "gamma3": "kd"}
"""Adaptation rate → the gain it adapts (Eq 32–34)."""

GAINS = tuple(ADAPTED.values())

RAW = ("sse", "ise", "diverged", "ok", "change")
"""What each run of a sweep block leaves, (G, S) each: SSE (µm), ISE (mm²·s), diverged,
ok (:func:`~magcarrier.control.tuning.run_ok`), the swept gain's largest change (%)."""

RAW_CHOSEN = ("sse", "ise", "diverged", "ok", "change_kp", "change_ki", "change_kd")
"""What each seed of one gain set leaves, (S,) each: as :data:`RAW`, with every gain's change."""


def base_gains(rule: str) -> dict[str, Any]:
    """The initial gains of ``rule`` (``"mit"`` or ``"normalized"``, :data:`GAIN_FILES`) with
    every γ at 0, loop units, ``adaptation`` = ``rule``: the fixed-gain run, onto which a
    sweep sets one γ."""
    _, g = load_gains(data_dir("gains") / GAIN_FILES[rule])
    g = dict(g)
    g["adaptation"] = rule
    for i in (1, 2, 3):
        g[f"gamma{i}"] = 0.0
    return g


def chosen_gains(rule: str) -> tuple[dict[str, Any], str]:
    """The adaptive part of ``rule``'s chosen set and the file it came from.

    ``data/gains/anpid_adapted_<rule>.json`` when present (the γ a sweep chose, written by
    ``magcarrier adapt --write-gains data/gains``), else the rule's hand gains
    (:data:`GAIN_FILES`).

    Parameters
    ----------
    rule : {"mit", "normalized"}

    Returns
    -------
    dict
        ``gamma1..3``, ``adaptation`` and what the file gives of ``alpha``, ``gain_max``,
        ``tm``.
    str
        The file's name.
    """
    require(rule in RULES, "rule", rule, f"one of {RULES}")
    d = data_dir("gains")
    name = f"anpid_adapted_{rule}.json"
    if not (d / name).is_file():
        name = GAIN_FILES[rule]
    _, g = load_gains(d / name)
    keep = ("gamma1", "gamma2", "gamma3", "alpha", "gain_max", "tm")
    out = {k: g[k] for k in keep if k in g}
    out["adaptation"] = rule
    for i in (1, 2, 3):
        out.setdefault(f"gamma{i}", 0.0)
    return out, name


@dataclass(frozen=True)
class PlantVariant:
    """One plant/sensor variant: its system and sampling, noise, Brownian motion, PWM.

    Parameters
    ----------
    name : str
        Its label.
    model : {"paper", "full"}
        Plant model level.
    force_error : float
        The true force over the modelled one, minus 1.
    core_factor : float, optional
        Core factor of the system (None: the model's).
    sampling : Sampling, optional
        Camera rate and latency (None: the simulator's default).
    noise_std : float
        Position noise of the camera, m.
    brownian : bool
        Brownian motion of the particle.
    current_levels : int
        PWM levels of the coil currents (0: continuous).
    """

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
        # F ∝ B² ∝ (1 + core_factor)²: the force error enters through the core factor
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


def group_variants(variants: tuple[PlantVariant, ...]) -> list[tuple[PlantVariant, ...]]:
    """Variants that differ only in the force error share one batch (force_scale array).

    Parameters
    ----------
    variants : tuple of PlantVariant

    Returns
    -------
    list of tuple of PlantVariant
        The groups, in the order of their first variant.
    """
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


def run_group(
    gains: Mapping[str, Any],
    traj: Any,
    group: tuple[PlantVariant, ...],
    meniscus: bool,
    settle_time: float,
    per_plant: int,
    seeds: int | ArrayLike = 0,
) -> tuple[SimResult, System]:
    """Simulate the (per_plant,) gain and seed batch once per plant of ``group``
    (plant-major) on the compiled kernel.

    Parameters
    ----------
    gains : mapping
        A-NPID loop-unit gains, each a scalar or shape (per_plant,).
    traj : Trajectory
        The reference.
    group : tuple of PlantVariant
        Variants sharing one batch (:func:`group_variants`).
    meniscus : bool
        The wall meniscus on.
    settle_time : float
        Time held at the goal, s.
    per_plant : int
        Runs per plant.
    seeds : int or array_like, shape (per_plant,)
        Noise seeds (one per run of a plant).

    Returns
    -------
    SimResult
        ``len(group) · per_plant`` runs, plant ``q`` at ``q·per_plant …``.
    System
        The group's system.
    """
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
            disturbances=group[0].disturbances(meniscus),
            seed=seed_arg,
            settle_time=settle_time,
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


def over_seeds(
    base: Mapping[str, Any],
    gammas: Mapping[str, NDArray],
    case: tuple[Any, Any, bool],
    group: tuple[PlantVariant, ...],
    settle_time: float,
    seeds: NDArray,
    keep_first: bool = False,
) -> tuple[dict[str, NDArray], list[SimResult]]:
    """Run ``G`` gain sets × ``seeds`` on every plant of ``group``, split over the seeds
    into batches of at most :data:`MAX_RUNS` runs.

    Parameters
    ----------
    base : mapping
        The fixed A-NPID gains (loop units) the rates are set on.
    gammas : mapping
        ``gamma1..3`` arrays of shape (G,).
    case : (Scene, Trajectory, bool)
        The test: its scene, reference and whether the meniscus is on.
    group : tuple of PlantVariant
    settle_time : float
        Time held at the goal, s.
    seeds : ndarray, shape (S,)
    keep_first : bool
        Keep each plant's first run (gain set 0, first seed).

    Returns
    -------
    out : dict
        ``sse`` (µm), ``ise`` (mm²·s), ``diverged``, ``ok``
        (:func:`~magcarrier.control.tuning.run_ok`), ``change_kp|ki|kd`` (largest
        deviation from the start, %), each of shape (P, G, S).
    first : list of SimResult
        With ``keep_first``: per plant, gain set 0 on the first seed (own arrays).
    """
    scene, traj, men = case
    n_g = next(iter(gammas.values())).size
    n_p, n_s = len(group), seeds.size
    chunk = max(1, MAX_RUNS // (n_p * n_g))
    parts: dict[str, list[NDArray]] = {}
    first: list[SimResult] = []
    for start in range(0, n_s, chunk):
        cs = seeds[start : start + chunk]
        c = cs.size
        gains = {**base, **{k: np.repeat(v, c) for k, v in gammas.items()}}
        res, _ = run_group(gains, traj, group, men, settle_time, n_g * c, np.tile(cs, n_g))
        m = res.metrics(scene)
        vals = {
            "sse": m.sse * M_TO_UM,
            "ise": m.ise.sum(axis=1) * M2_TO_MM2,
            "diverged": np.asarray(res.info["diverged"], dtype=bool),
            "ok": run_ok(res, m),
            **{f"change_{k}": gain_motion_pct(res.gains, k, "deviation") for k in GAINS},
        }
        for k, v in vals.items():
            parts.setdefault(k, []).append(v.reshape(n_p, n_g, c))
        if keep_first and start == 0:
            first = [_copy_run(res.run(q * n_g * c)) for q in range(n_p)]
        del res, m
    return {k: np.concatenate(v, axis=2) for k, v in parts.items()}, first


def one_at_a_time(
    base: Mapping[str, Any],
    grid: ArrayLike,
    case: tuple[Any, Any, bool],
    group: tuple[PlantVariant, ...],
    settle_time: float,
    seeds: NDArray,
) -> dict[str, dict[str, NDArray]]:
    """Sweep each rate of :data:`ADAPTED` alone over ``grid`` beside the fixed gains.

    Parameters
    ----------
    base : mapping
        The fixed A-NPID gains (every γ = 0).
    grid : array_like, shape (n,)
        The swept values (the same for each rate).
    case : (Scene, Trajectory, bool)
    group : tuple of PlantVariant
    settle_time : float
        s.
    seeds : ndarray, shape (S,)

    Returns
    -------
    dict of str to dict
        Per variant name: ``gain`` (``"none"`` for row 0, the fixed gains, then
        ``"gamma1"`` × n, ``"gamma2"`` × n, ``"gamma3"`` × n), ``gamma`` (G,) and :data:`RAW`
        (G, S) with ``change`` the swept gain's.
    """
    gs = np.asarray(grid)
    names = np.array(["none"] + [g for g in ADAPTED for _ in gs])
    gam = np.concatenate([[0.0], gs, gs, gs])
    gammas = {g: np.where(names == g, gam, 0.0) for g in ADAPTED}
    out, _ = over_seeds(base, gammas, case, group, settle_time, seeds)
    blocks = {}
    for q, variant in enumerate(group):
        d = {k: v[q] for k, v in out.items()}
        change = np.zeros_like(d["sse"])
        for gname, k in ADAPTED.items():
            change[names == gname] = d[f"change_{k}"][names == gname]
        blocks[variant.name] = {
            "gain": names,
            "gamma": gam,
            **{k: d[k] for k in RAW if k != "change"},
            "change": change,
        }
    return blocks


def rerun_cell(
    base: Mapping[str, Any],
    gain: str,
    gamma: float,
    case: tuple[Any, Any, bool],
    variant: PlantVariant,
    settle_time: float,
    seeds: NDArray,
) -> dict[str, NDArray]:
    """One cell of a sweep run again on its own, beside the fixed gains (a check of a
    saved sweep).

    Parameters
    ----------
    base : mapping
        The fixed gains.
    gain : str
        ``"gamma1"``, ``"gamma2"`` or ``"gamma3"``.
    gamma : float
        The swept value.
    case : (Scene, Trajectory, bool)
    variant : PlantVariant
    settle_time : float
        s.
    seeds : ndarray, shape (S,)

    Returns
    -------
    dict
        :data:`RAW`, each (2, S): row 0 the fixed gains, row 1 the cell.
    """
    gammas = {g: np.array([0.0, gamma if g == gain else 0.0]) for g in ADAPTED}
    out, _ = over_seeds(base, gammas, case, (variant,), settle_time, seeds)
    res = {k: out[k][0] for k in RAW if k != "change"}
    change = out[f"change_{ADAPTED[gain]}"][0]
    res["change"] = np.vstack([np.zeros_like(change[0]), change[1]])
    return res
