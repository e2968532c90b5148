"""Gain tuning by differential evolution on the batch simulator; gain files; sweeps.

The paper tuned its gains with the "COVID-19" (Coronavirus Optimization) metaheuristic;
we use :func:`scipy.optimize.differential_evolution` instead and do not implement the
former, so no comparison between the two optimisers is made.

Gains are stored in **loop units** (``k_p`` 1/s, ``k_i`` 1/s², ``k_d`` dimensionless,
``v_i`` likewise, ``γ_i`` per (m²·s) of ``e_m·σ``), i.e. per unit of commanded velocity;
:func:`controller_from_gains` multiplies by :attr:`magcarrier.control.simulator.System.output_scale`
(A or N per m/s) so one gain file serves the paper and the full model.

The objective of one candidate is ``ISE_x + ISE_y`` (mm²·s) plus penalties: 1 per
collision with the scene, ``saturation_weight``·(fraction of saturated ticks), 0.1 if
the goal is not reached, 10 for a diverging (non-finite) run. Each generation is simulated as one
batch (``vectorized=True``), or split into chunks handed to any map-like ``executor``
(``executor(func, iterable)`` like :func:`map`, e.g. a ``concurrent.futures`` pool's
``map`` or :func:`dask_map` of a ``dask.distributed`` client): same numbers either way.

``python -m magcarrier.control.tuning --out data/gains`` (``make tune``) re-tunes the PID and the
A-NPID of Fig 8C on the paper scene and writes ``pid_tuned.json`` and ``anpid_tuned.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import differential_evolution

from magcarrier.control.controllers import ANPID, NPID, PID, Controller
from magcarrier.control.disturbances import Disturbances, Sampling
from magcarrier.control.metrics import M2_TO_MM2
from magcarrier.control.simulator import System, simulate
from magcarrier.resources import data_dir
from magcarrier.validation import ParameterError, require, require_int, require_positive

__all__ = [
    "GAINS_DIR",
    "KINDS",
    "SPACES",
    "Problem",
    "TuneResult",
    "controller_from_gains",
    "dask_map",
    "load_gains",
    "main",
    "save_gains",
    "sweep",
    "tune",
]

GAINS_DIR = data_dir("gains")
"""Folder of the shipped gain files."""

KINDS = {"pid": PID, "npid": NPID, "anpid": ANPID}
"""Controller kind → class."""

_PID_SPACE = {"kp": (-0.5, 1.6), "ki": (-1.5, 1.8), "kd": (-3.0, -0.5)}
_W_SPACE = {"w1": (1.0, 4.5), "w2": (1.0, 4.5), "w3": (1.0, 4.5)}
_GAMMA_SPACE = {"gamma1": (3.0, 9.0), "gamma2": (3.0, 9.0), "gamma3": (1.0, 7.0)}

#: Parameter spaces in loop units: name → (log10 low, log10 high) (A-NPID: the gains, γ_i, w_i).
SPACES: dict[str, dict[str, tuple[float, float]]] = {
    "pid": dict(_PID_SPACE),
    "npid": {**_PID_SPACE, **_W_SPACE},
    "anpid": {**_PID_SPACE, **_GAMMA_SPACE, **_W_SPACE},
}

ANPID_GAIN_MAX = 60.0
"""Default projection bound of the adapted gains, loop units (k_p·dt < 1 at 30 fps)."""

_SCALED = {"kp", "ki", "kd", "v1", "v2", "v3", "gamma1", "gamma2", "gamma3"}
_SCALARS = {
    "tf",
    "tm",
    "km",
    "plant_gain",
    "derivative_on",
    "gain_min",
    "gain_max",
    "adaptation",
    "alpha",
}


def controller_from_gains(kind: str, gains: Mapping[str, Any], system: System) -> Controller:
    """Build a controller from loop-unit gains for ``system`` (scales, limits).

    Parameters
    ----------
    kind : {"pid", "npid", "anpid"}
    gains : mapping
        Loop-unit parameters (scalars or arrays of shape (B,) for a batch); names as in
        :class:`~magcarrier.control.controllers.ANPID`. ``v1..v3`` default to 0.01 (loop units)
        output limits to ``±system.output_limit`` and A-NPID's ``gain_max`` to
        :data:`ANPID_GAIN_MAX`. The gains, ``v_i``, ``γ_i`` and ``gain_max`` are
        multiplied by the output scale; the others (``tf``, ``tm``, ``adaptation``, and
        ``alpha``, the normalised MIT rule's regulariser in σ² units, which do not
        depend on the output) are passed unchanged.
    system : System
        Supplies :attr:`~magcarrier.control.simulator.System.output_scale`.

    Raises
    ------
    ParameterError
        On an unknown kind or parameter name.
    """
    if kind not in KINDS:
        raise ParameterError("controller", kind, f"one of {sorted(KINDS)}")
    cls = KINDS[kind]
    allowed = set(cls.__dataclass_fields__)
    scale = system.output_scale
    kw: dict[str, Any] = {"u_min": -system.output_limit, "u_max": system.output_limit}
    if kind != "pid":
        kw.update(v1=0.01 * scale, v2=0.01 * scale, v3=0.01 * scale)
    if kind == "anpid":
        kw.update(gain_min=0.0, gain_max=ANPID_GAIN_MAX * scale)
    for name, value in gains.items():
        if name not in allowed:
            raise ParameterError(f"gains.{name}", value, f"a parameter of {cls.__name__}")
        if name in _SCALED:
            kw[name] = np.asarray(value, dtype=float) * scale
            if kw[name].ndim == 0:
                kw[name] = float(kw[name])
        else:
            kw[name] = value
    if kind == "anpid" and "gain_max" in gains:
        kw["gain_max"] = float(gains["gain_max"]) * scale
    return cls(**kw)


def save_gains(path: str | Path, kind: str, gains: Mapping[str, Any], **meta: Any) -> Path:
    """Write a gain file (JSON): ``{"controller", "units", "gains", ...meta}``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "controller": kind,
        "units": "loop units (kp 1/s, ki 1/s^2, kd 1; w 1/m; gamma per m^2 s) x output_scale",
        "gains": {k: (v if isinstance(v, str | bool) else float(v)) for k, v in gains.items()},
        **meta,
    }
    path.write_text(json.dumps(payload, indent=2, default=float) + "\n")
    return path


def load_gains(path: str | Path) -> tuple[str, dict[str, Any]]:
    """Read a gain file; return ``(kind, loop-unit gains)``.

    Raises
    ------
    ValueError
        If the file is not a valid gain file (the message names the file).
    """
    path = Path(path)
    try:
        d = json.loads(path.read_text())
        kind = d["controller"]
        gains = dict(d["gains"])
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: not a gain file ({err})") from None
    if kind not in KINDS:
        raise ValueError(f"{path}: controller = {kind!r} is not one of {sorted(KINDS)}")
    return kind, gains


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


@dataclass(frozen=True, eq=False)
class Problem:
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
        sp = self.bounds_map
        for name, (lo, hi) in sp.items():
            require(
                np.isfinite(lo) and np.isfinite(hi) and lo < hi,
                f"space.{name}",
                (lo, hi),
                "finite log10 bounds with low < high",
            )

    @property
    def bounds_map(self) -> dict[str, tuple[float, float]]:
        """The tuned parameters and their log10 bounds."""
        return dict(self.space if self.space is not None else SPACES[self.kind])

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
                j = M2_TO_MM2 * m.ise.sum(axis=1)
                j = j + m.collided + self.saturation_weight * m.saturation
                j = j + 0.1 * (~m.reached) + 10.0 * res.info["diverged"]
            total += np.where(np.isfinite(j), j, 10.0)
        return total / len(self.trajectories)

    def cost_chunk(self, xs: ArrayLike) -> NDArray[np.float64]:
        """Objective of candidates given row-wise, ``xs`` (S, d) → (S,) (for executors)."""
        return self.cost(np.asarray(xs, dtype=float).T)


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
    from magcarrier.planning.apf import plan
    from magcarrier.planning.scene import Scene, scene_path
    from magcarrier.planning.trajectory import Trajectory

    scene = Scene.load(scene_path("paper"))
    path = plan(scene).path
    traj = Trajectory.from_path(path, speed=speed)
    fixed: dict[str, Any] = {"tf": 0.03}
    if kind == "anpid":
        fixed.update(tm=0.2)
    return Problem(kind, [traj], System.build(model), fixed=fixed, scene=scene, settle_time=2.0)


def main(argv: list[str] | None = None) -> int:
    """``python -m magcarrier.control.tuning --out data/gains [--quick] [--maxiter N]``."""
    ap = argparse.ArgumentParser(prog="python -m magcarrier.control.tuning", description=__doc__)
    ap.add_argument("--out", type=Path, default=GAINS_DIR)
    ap.add_argument("--quick", action="store_true", help="few generations (smoke test)")
    ap.add_argument("--maxiter", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--kinds", nargs="*", default=["pid", "anpid"], choices=sorted(KINDS))
    args = ap.parse_args(argv)
    maxiter = args.maxiter or (3 if args.quick else 40)
    for kind in args.kinds:
        prob = fig8_problem(kind)
        res = tune(prob, maxiter=maxiter, popsize=6 if kind == "anpid" else 8, seed=args.seed)
        path = save_gains(
            args.out / f"{kind}_tuned.json",
            kind,
            res.gains,
            source="scipy.optimize.differential_evolution",
            scenario="paper scene, planned path, 1 mm/s, paper model, 30 fps, 1 frame latency",
            objective_mm2s=res.cost,
            nfev=res.nfev,
            seed=args.seed,
            maxiter=maxiter,
        )
        print(
            f"{kind}: cost {res.cost:.4g} mm²·s after {res.nfev} runs "
            f"({res.wall_time_s:.1f} s) -> {path}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
