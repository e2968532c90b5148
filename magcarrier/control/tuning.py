"""Gain tuning by differential evolution on the batch simulator; sweeps.

The paper tuned its gains with the "COVID-19" (Coronavirus Optimization) metaheuristic;
we use :func:`scipy.optimize.differential_evolution` instead and do not implement the
former, so no comparison between the two optimisers is made.

Gains are stored in **loop units** (``k_p`` 1/s, ``k_i`` 1/s², ``k_d`` dimensionless,
``v_i`` likewise, ``γ_i`` per (m²·s) of ``e_m·σ``), i.e. per unit of commanded velocity;
:func:`magcarrier.control.gains.controller_from_gains` multiplies by
:attr:`magcarrier.control.simulator.System.output_scale` (A or N per m/s) so one gain file
serves the paper and the full model; the gain files are read and written by
:mod:`magcarrier.control.gains`.

The objective of one candidate is ``ISE_x + ISE_y`` (mm²·s) plus penalties: 1 per
collision with the scene, ``saturation_weight``·(fraction of saturated ticks), 0.1 if
the goal is not reached, 10 for a diverging (non-finite) run. Each generation is simulated as one
batch (``vectorized=True``), or split into chunks handed to any map-like ``executor``
(``executor(func, iterable)`` like :func:`map`, e.g. a ``concurrent.futures`` pool's
``map`` or :func:`dask_map` of a ``dask.distributed`` client): same numbers either way.

``python -m magcarrier.cli.tune --out data/gains`` (``make tune``) re-tunes the PID and the
A-NPID of Fig 8C (:func:`fig8_problem`) on the paper scene and writes ``pid_tuned.json`` and
``anpid_tuned.json``.

**The paper's A-NPID** (:func:`paper_anpid_problem`, a :class:`MeritProblem`): §2.4 has the
linear gains "estimated directly by the adjustment mechanism" (Eq 32–34) and the optimiser
find "the three constants γ1, γ2, and γ3" with "the values of w1, w2, and w3 ... estimated
once along with" them. So the free parameters are ``γ_1..3`` and ``w_1..3`` (log10 bounds
:data:`PAPER_ANPID_SPACE`), and the initial ``k_p, k_i, k_d`` (and ``t_f``, ``T_m``) are held
at the hand gains (``data/gains/anpid_hand.json``), the start the adaptation study sweeps
from: the adaptation, not a re-tuned PID, has to do the work. The objective is over two tests
together, the Fig 8 path (ISE) and the Fig 15 wall test (SSE), each relative to the fixed
gains (every γ = 0) on the same plant and noise seed (see :class:`MeritProblem`).
``magcarrier tune --paper-anpid`` (:mod:`magcarrier.cli.tune`) runs it.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import differential_evolution

from magcarrier.control.disturbances import Disturbances, Sampling
from magcarrier.control.gains import KINDS, controller_from_gains
from magcarrier.control.metrics import M2_TO_MM2, M_TO_UM
from magcarrier.control.plant_draws import PlantDraw
from magcarrier.control.simulator import SimResult, System, simulate
from magcarrier.validation import require, require_int, require_positive

__all__ = [
    "NOMINAL_PLANT",
    "PAPER_ANPID_SPACE",
    "SPACES",
    "Case",
    "CaseRuns",
    "MeritProblem",
    "Problem",
    "TuneResult",
    "bounds_hit",
    "dask_map",
    "fig8_case",
    "fig8_problem",
    "gain_motion_pct",
    "paper_anpid_problem",
    "run_ok",
    "sweep",
    "tune",
    "wall_case",
]

_PID_SPACE = {"kp": (-0.5, 1.6), "ki": (-1.5, 1.8), "kd": (-3.0, -0.5)}
_W_SPACE = {"w1": (1.0, 4.5), "w2": (1.0, 4.5), "w3": (1.0, 4.5)}
_GAMMA_SPACE = {"gamma1": (3.0, 9.0), "gamma2": (3.0, 9.0), "gamma3": (1.0, 7.0)}

#: Parameter spaces in loop units: name → (log10 low, log10 high) (A-NPID: the gains, γ_i, w_i).
SPACES: dict[str, dict[str, tuple[float, float]]] = {
    "pid": dict(_PID_SPACE),
    "npid": {**_PID_SPACE, **_W_SPACE},
    "anpid": {**_PID_SPACE, **_GAMMA_SPACE, **_W_SPACE},
}

#: Search space of :func:`paper_anpid_problem`, log10 loop units: γ over 14 decades (the
#: adaptation study finds failures from 1e7–1e9; below ~1e2 a gain does not move at all), w
#: over 6 (cosh(w·e) is 1 to 1e-4 for w·e < 0.01, i.e. w < 100 /m at 100 µm of error).
PAPER_ANPID_SPACE: dict[str, tuple[float, float]] = {
    "gamma1": (-2.0, 12.0),
    "gamma2": (-2.0, 12.0),
    "gamma3": (-4.0, 10.0),
    "w1": (0.0, 6.0),
    "w2": (0.0, 6.0),
    "w3": (0.0, 6.0),
}

NOMINAL_PLANT = PlantDraw(0, 0.0, 0.0, 1.0, 1)
"""The nominal plant as a draw: paper model, no force or drag error, meniscus ×1, 30 fps,
one frame of latency (the simulator's defaults)."""


def dask_map(client: Any) -> Callable[[Callable, Iterable], list]:
    """A map-like executor on a ``dask.distributed.Client`` (results in order)."""

    def _map(func: Callable, items: Iterable) -> list:
        return client.gather(client.map(func, list(items), pure=False))

    return _map


def sweep(
    func: Callable[[Any], Any], items: Iterable[Any], executor: Callable | None = None
) -> list[Any]:
    """Evaluate ``func`` over ``items`` with a map-like ``executor`` (default: built-in map).

    Returns
    -------
    list
        ``[func(item) for item in items]`` in order.
    """
    run = map if executor is None else executor
    return list(run(func, list(items)))


def _penalised(j: NDArray, m: Any, res: SimResult, saturation_weight: float) -> NDArray:
    """``j`` plus the penalties: 1 per collision, ``saturation_weight`` x the saturated
    fraction, 0.1 when the goal is not reached, 10 for a diverging (non-finite) run."""
    j = j + m.collided + saturation_weight * m.saturation
    return j + 0.1 * (~m.reached) + 10.0 * res.info["diverged"]


class _LogSpace:
    """A search over log10 parameters: ``bounds_map`` (name → bounds) and ``fixed`` are the
    subclass's; the vector ↔ gains mapping and the row-wise objective for executors."""

    def _check_bounds(self) -> None:
        for name, (lo, hi) in self.bounds_map.items():
            require(
                np.isfinite(lo) and np.isfinite(hi) and lo < hi,
                f"space.{name}",
                (lo, hi),
                "finite log10 bounds with low < high",
            )

    @property
    def names(self) -> list[str]:
        """Tuned parameter names, in the order of the optimisation vector."""
        return list(self.bounds_map)

    def gains(self, x: ArrayLike) -> dict[str, Any]:
        """Loop-unit gains for log10 vector(s) ``x`` of shape (d,) or (d, S)."""
        arr = np.asarray(x, dtype=float)
        out: dict[str, Any] = dict(self.fixed)
        for i, name in enumerate(self.names):
            out[name] = 10.0 ** arr[i]
        return out

    def cost(self, x: ArrayLike) -> NDArray[np.float64]:  # pragma: no cover - abstract
        raise NotImplementedError

    def cost_chunk(self, xs: ArrayLike) -> NDArray[np.float64]:
        """Objective of candidates given row-wise, ``xs`` (S, d) → (S,) (for executors)."""
        return self.cost(np.asarray(xs, dtype=float).T)


@dataclass(frozen=True, eq=False)
class Problem(_LogSpace):
    """A tuning problem: one scenario (or several, averaged) and the penalties.

    Parameters
    ----------
    kind : {"pid", "npid", "anpid"}
        Controller to tune.
    trajectories : sequence of Trajectory
        Scenarios; the objective is the mean over them.
    system : System
        Plant and allocation.
    space : mapping of str to (float, float), optional
        Tuned parameters and their log10 bounds in loop units (default ``SPACES[kind]``).
    fixed : mapping, optional
        Further loop-unit parameters held fixed (e.g. ``{"tf": 0.03, "tm": 0.3}``).
    sampling, disturbances : optional
        As for :func:`magcarrier.control.simulator.simulate`.
    scene : Scene, optional
        For the collision penalty.
    settle_time : float
        s after each reference ends.
    seed : int
        Noise seed (common random numbers across candidates).
    saturation_weight : float
        Penalty per unit fraction of saturated ticks.
    """

    kind: str
    trajectories: Sequence[Any]
    system: System
    space: Mapping[str, tuple[float, float]] | None = None
    fixed: Mapping[str, Any] = field(default_factory=dict)
    sampling: Sampling | None = None
    disturbances: Disturbances | None = None
    scene: Any = None
    settle_time: float = 2.0
    seed: int = 0
    saturation_weight: float = 0.05

    def __post_init__(self) -> None:
        require(self.kind in KINDS, "kind", self.kind, f"one of {sorted(KINDS)}")
        require(len(self.trajectories) >= 1, "trajectories", self.trajectories, "non-empty")
        require_positive("settle_time", self.settle_time, allow_zero=True)
        self._check_bounds()

    @property
    def bounds_map(self) -> dict[str, tuple[float, float]]:
        """The tuned parameters and their log10 bounds."""
        return dict(self.space if self.space is not None else SPACES[self.kind])

    def cost(self, x: ArrayLike) -> NDArray[np.float64]:
        """Objective of candidates ``x`` (d, S) → (S,), all simulated as one batch."""
        arr = np.asarray(x, dtype=float)
        if arr.ndim == 1:
            arr = arr[:, None]
        s = arr.shape[1]
        total = np.zeros(s)
        for traj in self.trajectories:
            ctrl = controller_from_gains(self.kind, self.gains(arr), self.system)
            with np.errstate(all="ignore"):
                res = simulate(
                    traj,
                    ctrl,
                    self.system,
                    sampling=self.sampling,
                    disturbances=self.disturbances,
                    seed=self.seed,
                    settle_time=self.settle_time,
                )
                m = res.metrics(self.scene)
                j = _penalised(M2_TO_MM2 * m.ise.sum(axis=1), m, res, self.saturation_weight)
            total += np.where(np.isfinite(j), j, 10.0)
        return total / len(self.trajectories)


class _ChunkedWorkers:
    """``workers=`` for differential_evolution: split a generation into chunks and map them.

    SciPy calls ``workers(func, population)``; we evaluate the population with the
    problem's batch objective in ``n_chunks`` chunks through ``executor`` (func is the
    same objective, wrapped by SciPy, and is not used).
    """

    def __init__(
        self, problem: Problem, executor: Callable, n_chunks: int, count: list[int]
    ) -> None:
        self.problem = problem
        self.executor = executor
        self.n_chunks = n_chunks
        self.count = count

    def __call__(self, func: Callable, population: Iterable) -> list[float]:
        xs = np.array(list(population), dtype=float)
        self.count[0] += len(xs)
        chunks = [c for c in np.array_split(xs, min(self.n_chunks, len(xs))) if len(c)]
        parts = self.executor(self.problem.cost_chunk, chunks)
        return [float(v) for part in parts for v in np.atleast_1d(part)]


@dataclass(frozen=True)
class TuneResult:
    """Result of :func:`tune`: loop-unit gains, objective, evaluations, timing."""

    kind: str
    gains: dict[str, Any]
    x: NDArray[np.float64]
    cost: float
    nfev: int
    nit: int
    wall_time_s: float
    simulated_s: float
    success: bool
    message: str

    @property
    def sim_rate(self) -> float:
        """Closed-loop seconds simulated per wall-clock second."""
        return self.simulated_s / self.wall_time_s if self.wall_time_s > 0 else float("nan")


def tune(
    problem: Problem,
    *,
    maxiter: int = 40,
    popsize: int = 8,
    seed: int = 0,
    executor: Callable | None = None,
    n_chunks: int = 2,
    progress: bool = True,
    tol: float = 1e-3,
) -> TuneResult:
    """Tune ``problem`` by differential evolution (log10 parameters, seeded).

    Parameters
    ----------
    problem : Problem
    maxiter, popsize, tol : int, int, float
        As for :func:`scipy.optimize.differential_evolution` (population = popsize·d).
    seed : int
        Optimiser seed.
    executor : callable, optional
        Map-like ``executor(func, iterable)``; None simulates each generation as one
        vectorised batch in this process.
    n_chunks : int
        Chunks per generation handed to ``executor``.
    progress : bool
        Show a tqdm progress bar (one tick per generation).

    Returns
    -------
    TuneResult
    """
    from tqdm.auto import tqdm

    maxiter = require_int("maxiter", maxiter, minimum=1)
    popsize = require_int("popsize", popsize, minimum=2)
    bounds = [problem.bounds_map[n] for n in problem.names]
    per_run = np.mean([tr.t[-1] + problem.settle_time for tr in problem.trajectories])
    bar = tqdm(total=maxiter, desc=f"tune {problem.kind}", disable=not progress, leave=False)

    count = [0]

    def _cb(intermediate_result: Any = None) -> None:
        bar.update(1)

    def _vec(x: NDArray) -> NDArray:
        count[0] += np.shape(x)[1] if np.ndim(x) == 2 else 1
        return problem.cost(x)

    t0 = time.perf_counter()
    kw: dict[str, Any] = dict(
        maxiter=maxiter,
        popsize=popsize,
        seed=seed,
        tol=tol,
        polish=False,
        init="latinhypercube",
        callback=_cb,
        updating="deferred",
    )
    if executor is None:
        res = differential_evolution(_vec, bounds, vectorized=True, **kw)
    else:
        workers = _ChunkedWorkers(problem, executor, n_chunks, count)
        res = differential_evolution(problem.cost, bounds, workers=workers, **kw)
    wall = time.perf_counter() - t0
    bar.close()
    nfev = int(count[0])
    return TuneResult(
        kind=problem.kind,
        gains=problem.gains(res.x),
        x=np.asarray(res.x),
        cost=float(res.fun),
        nfev=nfev,
        nit=int(res.nit),
        wall_time_s=wall,
        simulated_s=float(nfev * per_run * len(problem.trajectories)),
        success=bool(res.success),
        message=str(res.message),
    )


def fig8_problem(kind: str, *, speed: float = 1e-3, model: str = "paper") -> Problem:
    """The Fig 8C tuning scenario: the paper scene's planned path at ``speed`` (m/s)."""
    from magcarrier.planning.trajectory import Trajectory

    scene, path = _planned("paper")
    traj = Trajectory.from_path(path, speed=speed)
    fixed: dict[str, Any] = {"tf": 0.03}
    if kind == "anpid":
        fixed.update(tm=0.2)
    return Problem(kind, [traj], System.build(model), fixed=fixed, scene=scene, settle_time=2.0)


@functools.lru_cache(maxsize=4)
def _planned(scene_name: str) -> tuple[Any, NDArray[np.float64]]:
    """A shipped scene and its APF path (m) (cached: the path is deterministic)."""
    from magcarrier.planning.apf import plan
    from magcarrier.planning.scene import Scene, scene_path

    scene = Scene.load(scene_path(scene_name))
    return scene, plan(scene).path


def run_ok(res: SimResult, metrics: Any) -> NDArray[np.bool_]:
    """Which runs of a batch went as a run should, shape (B,): reached the goal, touched
    no obstacle, were not stopped (left the reservoir, ran away, non-finite) and did not
    diverge (:func:`magcarrier.analysis.statistics.failed_runs`' ``ok``).

    Parameters
    ----------
    res : SimResult
    metrics : Metrics
        ``res.metrics(scene)``.
    """
    stopped = np.asarray(res.info["outcome"]) != "ok"
    return metrics.reached & ~metrics.collided & ~stopped & ~np.asarray(res.info["diverged"], bool)


def gain_motion_pct(
    gains: Mapping[str, ArrayLike], name: str, how: Literal["range", "deviation"] = "range"
) -> NDArray[np.float64]:
    """How far a logged gain moved over each run, % of its initial value, shape (B,).

    Parameters
    ----------
    gains : mapping
        :attr:`~magcarrier.control.simulator.SimResult.gains`: ``name`` → (n, B, 2).
    name : str
        ``"kp"``, ``"ki"`` or ``"kd"``.
    how : {"range", "deviation"}
        ``"range"``: ``(max_t k − min_t k) / k(0)``; ``"deviation"``: ``max_t |k − k(0)| /
        k(0)``; the larger of the two axes either way.

    Returns
    -------
    ndarray, shape (B,)
        Percent; ``inf`` when the gain became non-finite or started at 0.
    """
    g = np.asarray(gains[name], dtype=float)
    g0 = g[:1]
    with np.errstate(divide="ignore", invalid="ignore"):
        moved = (
            g.max(axis=0, keepdims=True) - g.min(axis=0, keepdims=True)
            if how == "range"
            else np.abs(g - g0)
        )
        rel = moved / np.where(g0 > 0, g0, np.nan)
    return np.nanmax(np.where(np.isfinite(rel), rel, np.inf), axis=(0, 2)) * 100.0


@dataclass(frozen=True, eq=False)
class Case:
    """One test of a :class:`MeritProblem`: a reference path and its figure of merit.

    Parameters
    ----------
    name : str
        Its label (e.g. ``"fig8"``).
    trajectory : Trajectory
        The reference.
    merit : {"ise", "sse"}
        ``ISE_x + ISE_y`` (mm²·s) or the steady-state error (µm).
    scene : Scene, optional
        For the collision penalty.
    meniscus : bool
        The wall meniscus on (at the plant's strength).
    noise_std : float
        Position noise of the camera, m (>= 0).
    floor : float
        The fixed gains' merit counts as at least this (the merit's unit, >= 0), so that a
        tiny reference does not turn noise into a large ratio.
    speed : float, optional
        The average speed the reference was made with, m/s (for :meth:`MeritProblem.describe`).
    """

    name: str
    trajectory: Any
    merit: Literal["ise", "sse"]
    scene: Any = None
    meniscus: bool = False
    noise_std: float = 1e-6
    floor: float = 0.0
    speed: float | None = None

    def __post_init__(self) -> None:
        require(self.merit in ("ise", "sse"), "merit", self.merit, "'ise' or 'sse'")
        require_positive("noise_std", self.noise_std, allow_zero=True)
        require_positive("floor", self.floor, allow_zero=True)


@dataclass(frozen=True, eq=False)
class CaseRuns:
    """One case's runs: ``B`` gain sets x ``S`` noise seeds on one plant, beside the fixed
    gains on the same seeds.

    Attributes
    ----------
    ise, sse : ndarray, shape (B, S)
        ``ISE_x + ISE_y`` (mm²·s) and steady-state error (µm).
    ise_axes : ndarray, shape (B, S, 2)
        ``ISE_x``, ``ISE_y`` (mm²·s).
    merit : ndarray, shape (B, S)
        The case's figure of merit (one of the two).
    ok : ndarray of bool, shape (B, S)
        :func:`run_ok`.
    score : ndarray, shape (B, S)
        ``merit / max(reference merit, floor)`` plus the penalties of :class:`Problem`
        (non-finite: 10).
    motion : dict of str to ndarray, shape (B, S)
        ``kp, ki, kd``: range over the run, % of the initial value (:func:`gain_motion_pct`).
    reference : CaseRuns or None
        The fixed gains' runs (batch of one, ``reference`` None).
    """

    ise: NDArray[np.float64]
    sse: NDArray[np.float64]
    ise_axes: NDArray[np.float64]
    merit: NDArray[np.float64]
    ok: NDArray[np.bool_]
    score: NDArray[np.float64]
    motion: dict[str, NDArray[np.float64]]
    reference: CaseRuns | None = None


@dataclass(frozen=True, eq=False)
class MeritProblem(_LogSpace):
    """An A-NPID tuning over several tests, each judged against the fixed gains.

    The objective of a gain set is the mean over the cases and seeds of its score
    (:attr:`CaseRuns.score`: the figure of merit relative to the fixed ``reference`` gains on
    the same plant and seed, plus penalties), so 1 is "as good as not adapting"; with
    ``min_motion``, a run whose gain ``k`` moves less than ``min_motion[k]`` % adds
    ``10·(1 − motion / min_motion[k])`` (a constraint as a steep penalty).

    Parameters
    ----------
    cases : sequence of Case
    fixed : mapping
        Loop-unit parameters held fixed (the initial gains, ``tf``, ``tm``, ``adaptation``).
    reference : mapping
        The fixed-gain set every score is relative to (same keys as a candidate's gains).
    space : mapping of str to (float, float), optional
        Tuned parameters and log10 bounds (default :data:`PAPER_ANPID_SPACE`).
    seeds : tuple of int
        Noise seeds every candidate runs on (common random numbers).
    settle_time : float
        s after each reference ends (>= 0).
    saturation_weight : float
        As for :class:`Problem`.
    min_motion : mapping of str to float
        Gain → the range (%) it must reach on every case and seed (default: none).
    plant : PlantDraw
        The plant tuned on (default :data:`NOMINAL_PLANT`).
    """

    cases: Sequence[Case]
    fixed: Mapping[str, Any]
    reference: Mapping[str, Any]
    space: Mapping[str, tuple[float, float]] | None = None
    seeds: tuple[int, ...] = (0, 1, 2)
    settle_time: float = 3.0
    saturation_weight: float = 0.05
    min_motion: Mapping[str, float] = field(default_factory=dict)
    plant: PlantDraw = NOMINAL_PLANT

    kind = "anpid"
    """The controller tuned (for :func:`tune`)."""

    def __post_init__(self) -> None:
        require(len(self.cases) >= 1, "cases", self.cases, "non-empty")
        require(len(self.seeds) >= 1, "seeds", self.seeds, "non-empty")
        for s in self.seeds:
            require_int("seeds", s, minimum=0)
        require_positive("settle_time", self.settle_time, allow_zero=True)
        for k, v in self.min_motion.items():
            require(k in ("kp", "ki", "kd") and v > 0, f"min_motion.{k}", v, "kp/ki/kd → % > 0")
        keys = set(self.fixed) | set(self.bounds_map)
        require(
            set(self.reference) == keys,
            "reference",
            sorted(self.reference),
            f"the keys of a candidate's gains, {sorted(keys)}",
        )
        self._check_bounds()

    @property
    def bounds_map(self) -> dict[str, tuple[float, float]]:
        """The tuned parameters and their log10 bounds."""
        return dict(self.space if self.space is not None else PAPER_ANPID_SPACE)

    @property
    def trajectories(self) -> list[Any]:
        """One reference per run a candidate costs (case x seed; :func:`tune` times them)."""
        return [c.trajectory for c in self.cases for _ in self.seeds]

    def describe(self) -> str:
        """The objective in one paragraph (what a gain file's provenance quotes).

        Returns
        -------
        str
        """
        what = {"ise": "ISE x + y", "sse": "SSE"}
        cases = "; ".join(
            f"{c.name}: {what[c.merit]} at {(c.speed or _mean_speed(c.trajectory)) * 1e6:.4g} µm/s, meniscus "
            f"{'on' if c.meniscus else 'off'}, {c.noise_std * 1e6:g} µm noise"
            + (f", fixed-gain floor {c.floor:g}" if c.floor else "")
            for c in self.cases
        )
        motion = "".join(
            f"; + 10·(1 − range/{v:g} %) per run where {k}'s range over the run is below {v:g} %"
            for k, v in self.min_motion.items()
        )
        return (
            f"mean over the cases ({cases}) and noise seeds {list(self.seeds)} of the figure of "
            "merit relative to the fixed gains (every γ = 0) on the same seed, plus penalties "
            f"(+1 collision, +{self.saturation_weight:g}·saturated fraction, +0.1 goal not "
            f"reached, +10 diverged){motion}; plant: {self.plant.label()}, {self.plant.model} "
            f"model, {self.plant.fps:g} fps, settling {self.settle_time:g} s"
        )

    def runs(self, gains: Mapping[str, Any], plant: PlantDraw | None = None) -> dict[str, CaseRuns]:
        """Run ``B`` gain sets (values scalars or shape (B,)) and the reference on every case
        and seed, on ``plant`` (default :attr:`plant`): one batch per case.

        Returns
        -------
        dict of str to CaseRuns
            Case name → its runs, shape (B, S) (with the reference's, (1, S)).
        """
        plant = plant or self.plant
        require(set(gains) == set(self.reference), "gains", sorted(gains), "the reference's keys")
        sizes = [np.size(v) for v in gains.values() if not isinstance(v, str)]
        b = max(sizes, default=1)
        cols: dict[str, Any] = {}
        for k, v in gains.items():
            if isinstance(v, str) or (np.ndim(v) == 0 and v == self.reference[k]):
                # shared by every run (and some, e.g. tf and tm, can only be scalars)
                require(v == self.reference[k], f"gains.{k}", v, f"{self.reference[k]!r}")
                cols[k] = v
            else:
                col = np.concatenate([[float(self.reference[k])], np.broadcast_to(v, (b,))])
                cols[k] = np.repeat(col, len(self.seeds))
        system, n_s = plant.system(), len(self.seeds)
        ctrl = controller_from_gains(self.kind, cols, system)
        seeds = [int(s) for s in np.tile(self.seeds, b + 1)]
        out = {}
        for case in self.cases:
            with np.errstate(all="ignore"):
                res = simulate(
                    case.trajectory,
                    ctrl,
                    system,
                    sampling=plant.sampling(),
                    disturbances=plant.disturbances(
                        meniscus=case.meniscus, noise_std=case.noise_std
                    ),
                    seed=seeds,
                    settle_time=self.settle_time,
                )
                m = res.metrics(case.scene)
                ise = (M2_TO_MM2 * m.ise.sum(axis=1)).reshape(b + 1, n_s)
                sse = (M_TO_UM * m.sse).reshape(b + 1, n_s)
                merit = ise if case.merit == "ise" else sse
                rel = merit / np.maximum(merit[:1], case.floor)
                score = _penalised(rel.ravel(), m, res, self.saturation_weight).reshape(rel.shape)
            fields = {
                "ise": ise,
                "sse": sse,
                "ise_axes": (M2_TO_MM2 * m.ise).reshape(b + 1, n_s, 2),
                "merit": merit,
                "ok": run_ok(res, m).reshape(b + 1, n_s),
                "score": np.where(np.isfinite(score), score, 10.0),
                "motion": {k: gain_motion_pct(res.gains, k).reshape(b + 1, n_s) for k in ("kp", "ki", "kd")},
            }  # fmt: skip
            ref = CaseRuns(**_rows(fields, slice(0, 1)))
            out[case.name] = CaseRuns(**_rows(fields, slice(1, None)), reference=ref)
        return out

    def objective(
        self, runs: Mapping[str, CaseRuns], min_motion: Mapping[str, float] | None = None
    ) -> NDArray[np.float64]:
        """The objective of each gain set of :meth:`runs`, shape (B,).

        Parameters
        ----------
        runs : mapping of str to CaseRuns
        min_motion : mapping, optional
            The motion constraints (default :attr:`min_motion`; ``{}``: none).
        """
        need = self.min_motion if min_motion is None else min_motion
        total = 0.0
        for r in runs.values():
            j = r.score.copy()
            for k, pct in need.items():
                j += 10.0 * np.clip(1.0 - r.motion[k] / pct, 0.0, None)
            total = total + j.mean(axis=1)
        return np.asarray(total, dtype=float) / len(runs)

    def cost(self, x: ArrayLike) -> NDArray[np.float64]:
        """Objective of candidates ``x`` (d, S) → (S,), one batch per case."""
        arr = np.asarray(x, dtype=float)
        if arr.ndim == 1:
            arr = arr[:, None]
        return self.objective(self.runs(self.gains(arr)))


def _mean_speed(traj: Any) -> float:
    """Path length over duration of a reference, m/s."""
    return float(np.sum(np.linalg.norm(np.diff(traj.pos, axis=0), axis=1)) / traj.t[-1])


def _rows(fields: Mapping[str, Any], rows: slice) -> dict[str, Any]:
    """The ``rows`` of every (B, S) array of ``fields`` (the motion dict too)."""
    return {
        k: ({g: a[rows] for g, a in v.items()} if isinstance(v, dict) else v[rows])
        for k, v in fields.items()
    }


def fig8_case(speed: float = 1e-3, name: str = "fig8") -> Case:
    """The Fig 8 test: the paper scene's planned path at ``speed`` (m/s), no meniscus, ISE."""
    from magcarrier.planning.trajectory import Trajectory

    scene, path = _planned("paper")
    return Case(name, Trajectory.from_path(path, speed=speed), "ise", scene=scene, speed=speed)


def wall_case(speed: float = 44e-6, floor_um: float = 1.0, name: str = "wall") -> Case:
    """The Fig 15 wall test: ``wall_goal``'s planned path at ``speed`` (m/s) with the
    meniscus, SSE (fixed-gain floor ``floor_um``, µm)."""
    from magcarrier.planning.trajectory import Trajectory

    scene, path = _planned("wall_goal")
    traj = Trajectory.from_path(path, speed=speed)
    return Case(name, traj, "sse", scene=scene, meniscus=True, floor=floor_um, speed=speed)


def paper_anpid_problem(
    *,
    min_motion: Mapping[str, float] | None = None,
    seeds: tuple[int, ...] = (0, 1, 2),
    wall_speed: float = 44e-6,
    fig8_speed: float = 1e-3,
    settle_time: float = 3.0,
    sse_floor_um: float = 1.0,
) -> MeritProblem:
    """The paper's A-NPID tuning (see the module docstring): ``γ_1..3, w_1..3`` free.

    Cases: ``"fig8"``, the paper scene's planned path at ``fig8_speed`` without the
    meniscus, ISE; ``"wall"``, the Fig 15 scene (``wall_goal``) at ``wall_speed`` with the
    meniscus, SSE (floor ``sse_floor_um``); paper model, 1 µm noise, 30 fps, one frame of
    latency — the two tests of :mod:`magcarrier.experiments.adaptation`. The initial gains
    and the reference are ``anpid_hand.json``'s (the reference with every γ = 0).

    Parameters
    ----------
    min_motion : mapping, optional
        Gain → % it must move (e.g. ``{"kp": 10.0}``).
    seeds : tuple of int
        Noise seeds of every candidate.
    wall_speed, fig8_speed : float
        Average speeds, m/s.
    settle_time : float
        s held after each reference ends.
    sse_floor_um : float
        Floor of the fixed gains' SSE, µm.

    Returns
    -------
    MeritProblem
    """
    from magcarrier.control.gains import GAINS_DIR, load_gains

    _, hand = load_gains(GAINS_DIR / "anpid_hand.json")
    fixed = {k: hand[k] for k in ("tf", "tm", "kp", "ki", "kd")}
    fixed["adaptation"] = "mit"
    reference = {**fixed, **{k: hand[k] for k in ("w1", "w2", "w3")}}
    reference.update(gamma1=0.0, gamma2=0.0, gamma3=0.0)
    return MeritProblem(
        [fig8_case(fig8_speed), wall_case(wall_speed, sse_floor_um)],
        fixed,
        reference,
        seeds=tuple(seeds),
        settle_time=settle_time,
        min_motion=dict(min_motion or {}),
    )


def bounds_hit(
    problem: MeritProblem, x: ArrayLike, *, within: float = 0.1, beyond: float = 2.0
) -> list[dict[str, Any]]:
    """The parameters of an optimum ``x`` within ``within`` decades of a search bound, and
    whether the objective is flat past it (the optimum is then a plateau, not pinned).

    Parameters
    ----------
    problem : MeritProblem
    x : array_like, shape (d,)
        log10 parameters (:attr:`TuneResult.x`).
    within : float
        Decades from a bound that count as at it.
    beyond : float
        How many decades past the bound the objective is evaluated.

    Returns
    -------
    list of dict
        Per parameter at a bound: ``name``, ``bound`` (``"low"``/``"high"``), ``log10``,
        ``cost`` (at ``x``), ``cost_beyond`` (the parameter moved ``beyond`` decades out).
    """
    x = np.asarray(x, dtype=float)
    hits, trials = [], []
    for i, name in enumerate(problem.names):
        lo, hi = problem.bounds_map[name]
        side = "low" if x[i] - lo <= within else "high" if hi - x[i] <= within else None
        if side is not None:
            y = x.copy()
            y[i] += -beyond if side == "low" else beyond
            hits.append({"name": name, "bound": side, "log10": float(x[i])})
            trials.append(y)
    if not hits:
        return []
    costs = problem.cost(np.column_stack([x, *trials]))
    for h, c in zip(hits, costs[1:], strict=True):
        h.update(cost=float(costs[0]), cost_beyond=float(c))
    return hits
