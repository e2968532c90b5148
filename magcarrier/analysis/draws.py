"""Controllers compared on the same plant draws: what each run leaves, which draws failed,
summaries and paired differences.

An interval over noise seeds on one plant says how repeatable that plant is, not whether one
controller beats another on the plants a user meets. A comparison over plant draws
(:func:`magcarrier.control.plant_draws.draw_plants`) therefore runs every controller (a
*cell*) on the same draws, draw ``j`` with noise seed ``j``, each run's plant set up by
:func:`draw_setup`, and keeps per draw what the run left (:func:`outcomes`, stacked over the
draws by :func:`stack`). Then:

* **failures** (:func:`failed_draws`): :func:`~magcarrier.analysis.statistics.failed_runs`
  of a cell against a reference cell on the same draw — the run did not end ok (stopped:
  left the reservoir, ran away, non-finite; on a goal test also not reached or collided),
  or an error metric is more than 10× the reference's;
* **a cell's summary** (:class:`CellSummary`, :func:`summarise`): the mean over the draws it
  did not fail with a bootstrap interval (:func:`mean_interval`), its failures with a
  Wilson interval, and how often it reached the goal and collided;
* **two cells compared** (:class:`Comparison`, :func:`compare`): the paired difference over
  the draws neither failed (:func:`~magcarrier.analysis.statistics.paired_difference`);
  **a ranking** of several (:class:`Ranking`): the lowest is the cell whose paired
  intervals against every other one exclude 0;
* **tuning objectives on draws** (:func:`objective_on_draws`): gain sets of a
  :class:`~magcarrier.control.tuning.MeritProblem` scored on each plant draw beside its
  fixed gains.

The tables of these (:func:`summary_columns`, :func:`comparison_columns`,
:func:`draw_columns`) are the CSV columns the studies publish.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.analysis.statistics import (
    CONFIDENCE,
    PairedDifference,
    failed_runs,
    failure_interval,
    paired_difference,
)
from magcarrier.control.gains import controller_from_gains
from magcarrier.control.metrics import M2_TO_MM2, M_TO_UM
from magcarrier.control.plant_draws import PlantDraw

__all__ = [
    "EDGE_UNITS",
    "OUTCOMES",
    "CellSummary",
    "Comparison",
    "GainTrace",
    "Ranking",
    "by_latency",
    "compare",
    "comparison_columns",
    "draw_columns",
    "draw_setup",
    "ended_ok",
    "failed_draws",
    "mean_interval",
    "mean_stats",
    "objective_on_draws",
    "outcomes",
    "rerun_difference",
    "simulate_configs",
    "stack",
    "summarise",
    "summary_columns",
]

OUTCOMES = ("ise_m2s", "sse_m", "max_dev_m", "reached", "collided", "status")
"""What :func:`outcomes` keeps of a run: ISE (x + y, m²·s), steady-state error (m), largest
deviation from the reference (m), reached the goal, touched an edge or obstacle, and how it
ended (``"ok"``, a stop outcome of the run monitor, or ``"non-finite"``)."""

EDGE_UNITS = {"ise_m2s": ("ise_mm2s", M2_TO_MM2), "sse_m": ("sse_um", M_TO_UM),
              "max_dev_m": ("max_dev_um", M_TO_UM)}  # fmt: skip
"""The metrics of :data:`OUTCOMES` in the units a report prints: key → (name, factor)."""

_SHARED = ("tf", "tm", "alpha", "gain_max")
"""A-NPID parameters one batch shares (the controller takes them as scalars)."""


def simulate_configs(
    configs: Sequence[Mapping[str, Any]],
    traj: Any,
    system: Any,
    seeds: Sequence[int],
    *,
    model: Any,
    settle_time: float,
    **setup: Any,
) -> Any:
    """A-NPID configurations × ``seeds`` in one batch, configuration-major (run
    ``q·len(seeds) + j``: configuration ``q``, seed ``j``).

    Parameters
    ----------
    configs : sequence of mapping
        Loop-unit gains; they may differ in every parameter but ``tf, tm, alpha,
        gain_max`` and the adaptation rule (the first configuration's are used), a
        parameter one lacks is 0.
    traj : Trajectory
        The reference.
    system : System
        The simulated (true) system, e.g. a plant draw's.
    seeds : sequence of int
        Noise seeds, the same for every configuration.
    model : System
        The system the controllers are designed on (its output scale): the nominal model,
        since a controller does not know the draw.
    settle_time : float
        Time held at the goal, s.
    **setup
        More keywords of :func:`~magcarrier.control.simulator.simulate` (``sampling``,
        ``disturbances``; :func:`draw_setup`).

    Returns
    -------
    SimResult
        ``len(configs) · len(seeds)`` runs.
    """
    from magcarrier.control.simulator import simulate

    n = len(seeds)
    keys = sorted(set().union(*configs))
    gains: dict[str, Any] = {}
    for k in keys:
        vals = [c.get(k, 0.0) for c in configs]
        if isinstance(vals[0], str) or k in _SHARED:
            gains[k] = vals[0]
        else:
            gains[k] = np.repeat(np.asarray(vals, dtype=float), n)
    ctrl = controller_from_gains("anpid", gains, model)
    with np.errstate(all="ignore"):
        return simulate(
            traj, ctrl, system, seed=list(seeds) * len(configs), settle_time=settle_time, **setup
        )


@dataclass(frozen=True)
class GainTrace:
    """The linear gains of one run over time, x axis (loop-unit gains × output scale).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Tick times, s.
    kp, ki, kd : ndarray, shape (n,)
    """

    t: NDArray
    kp: NDArray
    ki: NDArray
    kd: NDArray

    @classmethod
    def of(cls, res: Any, run: int) -> GainTrace:
        """Run ``run`` of a batch's logged gains.

        Parameters
        ----------
        res : SimResult
        run : int

        Returns
        -------
        GainTrace
        """
        g = [np.array(res.gains[k][:, run, 0], dtype=float) for k in ("kp", "ki", "kd")]
        return cls(np.array(res.t, dtype=float), *g)


def draw_setup(
    draw: PlantDraw, *, meniscus: bool, noise_std: float, brownian: bool = False
) -> dict[str, Any]:
    """The :func:`~magcarrier.control.simulator.simulate` keywords of a plant draw.

    Parameters
    ----------
    draw : PlantDraw
    meniscus : bool
        The wall meniscus on (at the draw's strength).
    noise_std : float
        Measurement noise, m.
    brownian : bool
        Brownian motion of the particle.

    Returns
    -------
    dict
        ``sampling`` (the draw's camera rate and latency) and ``disturbances``.
    """
    return {
        "sampling": draw.sampling(),
        "disturbances": draw.disturbances(
            meniscus=meniscus, noise_std=noise_std, brownian=brownian
        ),
    }


def outcomes(res: Any, scene: Any, *, edge: bool = False) -> dict[str, NDArray]:
    """Per run of a batch: :data:`OUTCOMES`.

    Parameters
    ----------
    res : SimResult
        A batch of ``B`` runs.
    scene : Scene
        Its scene (goal, edges, obstacles).
    edge : bool
        The metrics in :data:`EDGE_UNITS` (``ise_mm2s``, ``sse_um``, ``max_dev_um``).

    Returns
    -------
    dict of str to ndarray, shape (B,)
    """
    m = res.metrics(scene)
    outcome = np.asarray(res.info.get("outcome", np.full(res.batch, "ok")), dtype=object)
    status = np.where(outcome != "ok", outcome, np.where(res.info["diverged"], "non-finite", "ok"))
    si = {"ise_m2s": m.ise.sum(axis=1), "sse_m": m.sse, "max_dev_m": m.max_dev}
    scaled = {EDGE_UNITS[k][0]: v * EDGE_UNITS[k][1] for k, v in si.items()} if edge else si
    return {
        **scaled,
        "reached": np.asarray(m.reached, dtype=bool),
        "collided": np.asarray(m.collided, dtype=bool),
        "status": status.astype(str),
    }


def stack(
    per_draw: Sequence[Mapping[str, Mapping[str, Any]]], cells: Iterable[str], keys: Iterable[str]
) -> dict[str, dict[str, NDArray]]:
    """Per-draw values of each cell as arrays over the draws.

    Parameters
    ----------
    per_draw : sequence of mapping
        One per draw: cell → key → the run's value.
    cells, keys : iterable of str

    Returns
    -------
    dict
        Cell → key → ndarray, shape (n_draws,).
    """
    keys = tuple(keys)
    return {c: {k: np.array([d[c][k] for d in per_draw]) for k in keys} for c in cells}


def ended_ok(run: Mapping[str, NDArray], goal: bool = True) -> NDArray[np.bool_]:
    """Which draws' runs ended ok: not stopped, and on a goal test reached and no contact.

    Parameters
    ----------
    run : mapping
        ``status``, ``reached``, ``collided`` per draw.
    goal : bool
        A goal test.

    Returns
    -------
    ndarray of bool, shape (n_draws,)
    """
    ok = run["status"] == "ok"
    return ok & run["reached"] & ~run["collided"] if goal else ok


def failed_draws(
    run: Mapping[str, NDArray],
    reference: Mapping[str, NDArray],
    *,
    keys: Sequence[str],
    ok: ArrayLike | None = None,
    goal: bool = False,
) -> NDArray[np.bool_]:
    """The failure rule per draw: :func:`failed_runs` of ``run`` against ``reference``.

    Parameters
    ----------
    run, reference : mapping
        Per-draw arrays of the cell and of the reference cell (e.g. the PID).
    keys : sequence of str
        The error metrics compared (e.g. ISE and SSE).
    ok : array_like of bool, optional
        Which runs ended ok; default :func:`ended_ok` of ``run``.
    goal : bool
        For the default ``ok``: a goal test.

    Returns
    -------
    ndarray of bool, shape (n_draws,)
    """
    ok = ended_ok(run, goal) if ok is None else ok
    return failed_runs(
        ok,
        np.column_stack([run[k] for k in keys]),
        np.column_stack([reference[k] for k in keys]),
    )


def mean_interval(
    values: ArrayLike, confidence: float = CONFIDENCE, n_resamples: int = 9999
) -> PairedDifference:
    """Mean of ``values`` and its BCa bootstrap interval: the one-sample case of
    :func:`~magcarrier.analysis.statistics.paired_difference` (the values against 0).

    Parameters
    ----------
    values : array_like, shape (n,)
        Non-finite values are dropped.
    confidence : float
    n_resamples : int

    Returns
    -------
    PairedDifference
        ``degenerate`` when every value is the same.
    """
    v = np.asarray(values, dtype=float).ravel()
    return paired_difference(v, np.zeros_like(v), confidence=confidence, n_resamples=n_resamples)


@dataclass(frozen=True)
class CellSummary:
    """One cell's metric over the plant draws.

    Attributes
    ----------
    mean : PairedDifference
        Mean over the non-failed draws and its bootstrap interval (:func:`mean_interval`;
        ``n`` = the draws summarised, ``degenerate`` when every one gives the same value).
    n_draws : int
        Draws run.
    failed : int
        Draws on which the run failed.
    failed_lo, failed_hi : float
        Wilson interval of the failure fraction.
    reached, collided : int
        Draws on which the run reached the goal / touched an edge or obstacle.
    """

    mean: PairedDifference
    n_draws: int
    failed: int
    failed_lo: float
    failed_hi: float
    reached: int
    collided: int


def summarise(
    values: NDArray, failed: NDArray, run: Mapping[str, NDArray], n_resamples: int = 9999
) -> CellSummary:
    """A cell's :class:`CellSummary` of one metric.

    Parameters
    ----------
    values : ndarray, shape (n_draws,)
        The metric per draw.
    failed : ndarray of bool, shape (n_draws,)
        :func:`failed_draws`.
    run : mapping
        The cell's ``reached`` and ``collided`` per draw.
    n_resamples : int
        Bootstrap resamples of the mean's interval.

    Returns
    -------
    CellSummary
    """
    n, k = failed.size, int(failed.sum())
    lo, hi = failure_interval(k, n)
    return CellSummary(
        mean_interval(values[~failed], n_resamples=n_resamples),
        n, k, float(lo), float(hi), int(run["reached"].sum()), int(run["collided"].sum()),
    )  # fmt: skip


def mean_stats(
    runs: Mapping[str, Mapping[str, NDArray]],
    failed: Mapping[str, NDArray],
    scales: Mapping[str, float],
) -> dict[str, dict[str, float]]:
    """Per cell: the mean over the draws of each metric with its Student-t interval, and
    the failed draws with a Wilson interval.

    Parameters
    ----------
    runs : mapping
        Cell → metric → per-draw values.
    failed : mapping
        Cell → per-draw failures (:func:`failed_draws`).
    scales : mapping of str to float
        Metric → the factor it is reported in (e.g. 1e6 from m to µm).

    Returns
    -------
    dict
        Cell → ``<metric>``, ``<metric>_lo``, ``<metric>_hi`` (scaled; NaN bounds for
        fewer than 2 finite values), ``failed`` of ``n``, ``failed_lo``, ``failed_hi``
        (fractions).
    """
    from magcarrier.sweep.summary import mean_ci

    out: dict[str, dict[str, float]] = {}
    for c, d in runs.items():
        s: dict[str, float] = {}
        for k, scale in scales.items():
            s[k], s[k + "_lo"], s[k + "_hi"] = mean_ci(d[k] * scale)
        k_fail, n = int(failed[c].sum()), int(failed[c].size)
        lo, hi = failure_interval(k_fail, n)
        s.update(failed=float(k_fail), n=float(n), failed_lo=float(lo), failed_hi=float(hi))
        out[c] = s
    return out


@dataclass(frozen=True)
class Comparison:
    """Cell ``a`` against cell ``b`` on one metric, paired over the plant draws.

    Attributes
    ----------
    a, b : str
        The cells.
    metric : str
        The metric compared.
    diff : PairedDifference
        Mean per-draw difference ``a − b`` (or ``(a − b)/b``, a fraction) over the draws
        where neither failed, with its bootstrap interval.
    failed_a, failed_b : int
        Draws on which ``a`` / ``b`` failed.
    n_draws : int
        Draws run.
    """

    a: str
    b: str
    metric: str
    diff: PairedDifference
    failed_a: int
    failed_b: int
    n_draws: int


def compare(
    a: str,
    b: str,
    runs: Mapping[str, Mapping[str, NDArray]],
    failed: Mapping[str, NDArray],
    metric: str,
    *,
    relative: bool = False,
    n_resamples: int = 9999,
) -> Comparison:
    """Cell ``a`` against ``b`` on ``metric`` over the draws neither failed.

    Parameters
    ----------
    a, b : str
        Cells of ``runs`` and ``failed``.
    runs : mapping
        Cell → metric → per-draw values.
    failed : mapping
        Cell → per-draw failures (:func:`failed_draws`).
    metric : str
    relative : bool
        Compare ``(a − b)/b`` per draw.
    n_resamples : int
        Bootstrap resamples.

    Returns
    -------
    Comparison
    """
    keep = ~failed[a] & ~failed[b]
    d = paired_difference(
        runs[a][metric][keep], runs[b][metric][keep], relative=relative, n_resamples=n_resamples
    )
    fa, fb = int(failed[a].sum()), int(failed[b].sum())
    return Comparison(a, b, metric, d, fa, fb, int(keep.size))


@dataclass(frozen=True)
class Ranking:
    """The paired comparison of several cells in one test and metric.

    Parameters
    ----------
    label : str
        The test.
    metric : str
        The metric.
    diffs : dict
        ``(a, b) -> PairedDifference`` of ``a − b`` over the draws, one per pair of cells.
    """

    label: str
    metric: str
    diffs: dict[tuple[str, str], PairedDifference]

    @classmethod
    def of(
        cls,
        label: str,
        metric: str,
        runs: Mapping[str, Mapping[str, NDArray]],
        pairs: Iterable[tuple[str, str]],
        keep: NDArray[np.bool_],
    ) -> Ranking:
        """The ranking of ``pairs`` of ``runs`` on the draws ``keep``.

        Parameters
        ----------
        label, metric : str
        runs : mapping
            Cell → metric → per-draw values.
        pairs : iterable of (str, str)
        keep : ndarray of bool, shape (n_draws,)
            The draws compared.

        Returns
        -------
        Ranking
        """
        m = runs
        diffs = {
            (a, b): paired_difference(m[a][metric][keep], m[b][metric][keep]) for a, b in pairs
        }
        return cls(label, metric, diffs)

    def beats(self, a: str, b: str) -> bool:
        """Whether ``a`` is lower than ``b`` with a resolved paired interval.

        Parameters
        ----------
        a, b : str
            Two cells of a pair of :attr:`diffs`.

        Returns
        -------
        bool
        """
        if (a, b) in self.diffs:
            return self.diffs[a, b].sign < 0
        return self.diffs[b, a].sign > 0

    @property
    def best(self) -> str | None:
        """The cell lower than every other one (resolved), or None."""
        cells = list(dict.fromkeys(c for pair in self.diffs for c in pair))
        for c in cells:
            if all(self.beats(c, o) for o in cells if o != c):
                return c
        return None


def by_latency(draws: Sequence[PlantDraw], failed: NDArray) -> dict[int, tuple[int, int]]:
    """Failed draws per latency of the draws.

    Parameters
    ----------
    draws : sequence of PlantDraw
    failed : ndarray of bool, shape (n_draws,)

    Returns
    -------
    dict of int to (int, int)
        Latency (frames) → (failed draws, draws with that latency), ascending.
    """
    lat = np.array([d.latency_frames for d in draws])
    return {int(v): (int(failed[lat == v].sum()), int((lat == v).sum())) for v in np.unique(lat)}


def rerun_difference(
    stored: Mapping[str, Mapping[str, NDArray]],
    again: Mapping[str, Mapping[str, Any]],
    metrics: Iterable[str],
    index: int = 0,
) -> tuple[float, bool]:
    """How far a draw run again is from its stored values (a check of a saved record).

    Parameters
    ----------
    stored : mapping
        Cell → key → per-draw values (with ``status``).
    again : mapping
        Cell → key → the re-run's value.
    metrics : iterable of str
        The keys compared numerically.
    index : int
        The draw re-run.

    Returns
    -------
    float
        The largest relative difference of a metric (where either is finite).
    bool
        Every run ended as stored.
    """
    metrics = tuple(metrics)
    worst, same = 0.0, True
    for c, run in again.items():
        same &= str(run["status"]) == str(stored[c]["status"][index])
        for k in metrics:
            a, b = float(run[k]), float(stored[c][k][index])
            if np.isfinite(a) or np.isfinite(b):
                worst = max(worst, abs(a - b) / max(abs(b), 1e-300))
    return worst, bool(same)


def _columns(items: Sequence[Any], get: Mapping[str, Any]) -> dict[str, NDArray]:
    """One column per ``name → getter`` of ``get``, one row per item."""
    return {name: np.array([f(x) for x in items]) for name, f in get.items()}


def _interval(d: Any, mean: str = "mean") -> dict[str, Any]:
    """Getters of a mean and its interval, ``d(item) -> PairedDifference``; the bounds are
    blank (NaN) where every draw gives the same value."""
    nan = float("nan")
    return {
        mean: lambda x: d(x).mean,
        "ci95_lo": lambda x: nan if d(x).degenerate else d(x).lo,
        "ci95_hi": lambda x: nan if d(x).degenerate else d(x).hi,
    }


def summary_columns(summaries: Sequence[CellSummary]) -> dict[str, NDArray]:
    """Table columns of cell summaries, one row each.

    Parameters
    ----------
    summaries : sequence of CellSummary

    Returns
    -------
    dict
        ``mean, ci95_lo, ci95_hi`` (blank where every draw gives the same value),
        ``same_on_every_draw, n_draws, n_summarised, failed, failed_ci95_lo,
        failed_ci95_hi, reached, collided``.
    """
    return _columns(summaries, {
        **_interval(lambda x: x.mean),
        "same_on_every_draw": lambda x: x.mean.degenerate, "n_draws": lambda x: x.n_draws,
        "n_summarised": lambda x: x.mean.n, "failed": lambda x: x.failed,
        "failed_ci95_lo": lambda x: x.failed_lo, "failed_ci95_hi": lambda x: x.failed_hi,
        "reached": lambda x: x.reached, "collided": lambda x: x.collided,
    })  # fmt: skip


def comparison_columns(
    comparisons: Sequence[Comparison], mean: str = "mean_diff"
) -> dict[str, NDArray]:
    """Table columns of paired comparisons, one row each.

    Parameters
    ----------
    comparisons : sequence of Comparison
    mean : str
        Name of the mean difference's column.

    Returns
    -------
    dict
        ``a, b, metric``, ``mean``, ``ci95_lo, ci95_hi`` (blank where the difference is
        the same on every draw), ``n_pairs, same_on_every_draw, resolved, failed_a,
        failed_b``.
    """
    return _columns(comparisons, {
        "a": lambda x: x.a, "b": lambda x: x.b, "metric": lambda x: x.metric,
        **_interval(lambda x: x.diff, mean),
        "n_pairs": lambda x: x.diff.n, "same_on_every_draw": lambda x: x.diff.degenerate,
        "resolved": lambda x: x.diff.resolved, "failed_a": lambda x: x.failed_a,
        "failed_b": lambda x: x.failed_b,
    })  # fmt: skip


def draw_columns(draws: Sequence[PlantDraw]) -> dict[str, NDArray]:
    """Table columns of the plant draws, one row each (draw ``j`` has noise seed ``j``).

    Parameters
    ----------
    draws : sequence of PlantDraw

    Returns
    -------
    dict
        ``draw, noise_seed, force_error, drag_error, meniscus_factor, latency_frames``.
    """
    return _columns(draws, {
        "draw": lambda x: x.index, "noise_seed": lambda x: x.index,
        "force_error": lambda x: x.force_error, "drag_error": lambda x: x.drag_error,
        "meniscus_factor": lambda x: x.meniscus, "latency_frames": lambda x: x.latency_frames,
    })  # fmt: skip


def objective_on_draws(
    problem: Any, gains: Mapping[str, Any], names: Sequence[str], draws: Sequence[PlantDraw]
) -> tuple[dict[str, NDArray], dict[str, NDArray]]:
    """Gain sets of a tuning problem scored on each plant draw, beside its fixed gains.

    Parameters
    ----------
    problem : MeritProblem
        :class:`magcarrier.control.tuning.MeritProblem` (its cases, seeds, reference).
    gains : mapping
        ``B`` gain sets as one batch (values scalars or shape (B,)).
    names : sequence of str
        The sets' names, in batch order.
    draws : sequence of PlantDraw

    Returns
    -------
    objective : dict of str to ndarray, shape (n_draws,)
        Set (and ``"fixed"``, the problem's reference) → :meth:`MeritProblem.objective`
        on each draw, without motion constraints.
    not_ok : dict of str to ndarray of bool, shape (n_draws,)
        Set (and ``"fixed"``) → on each draw some run (case, seed) was not ok
        (:func:`~magcarrier.control.tuning.run_ok`).
    """
    objective: dict[str, list[float]] = {n: [] for n in [*names, "fixed"]}
    not_ok: dict[str, list[bool]] = {n: [] for n in [*names, "fixed"]}
    for d in draws:
        r = problem.runs(gains, plant=d)
        ref = {t: c.reference for t, c in r.items()}
        for n, j in zip(names, problem.objective(r, {}), strict=True):
            objective[n].append(float(j))
        objective["fixed"].append(float(problem.objective(ref, {})[0]))
        for j, n in enumerate(names):
            not_ok[n].append(not all(c.ok[j].all() for c in r.values()))
        not_ok["fixed"].append(not all(c.ok.all() for c in ref.values()))
    return (
        {n: np.asarray(v) for n, v in objective.items()},
        {n: np.asarray(v, dtype=bool) for n, v in not_ok.items()},
    )
