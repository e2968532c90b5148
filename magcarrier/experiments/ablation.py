"""Ablation of the A-NPID with statistics (issue 12): which part of the controller helps, where.

Cells (one controller each, all from the same initial ``k_p, k_i, k_d``):

* ``PID`` — fixed gains;
* ``NPID`` — fixed gains plus the Eq 24 terms ``τ_i = v_i cosh(w_i e)``;
* ``A-PID (<rule>)`` — adaptation (Eq 26) without the τ terms;
* ``A-NPID (<rule>)`` — both;

for ``rule`` = the paper's MIT rule and the normalised rule. Tests: Fig 8's A (hand gains,
1 mm/s), B (hand gains, 250 µm/s) and C (tuned gains, 1 mm/s) on the paper scene's path
without the meniscus, and Fig 15's wall test (``wall_goal``, meniscus on, hand gains,
:attr:`Params.wall_speed`). Every cell runs :attr:`Params.n_seeds` seeds (1 µm
measurement noise and Brownian motion, seeds ``0 … n-1``, the same for every cell); the
metrics are the ISE (x + y, mm²·s), the steady-state error (SSE, µm) and the maximum
deviation (µm), reported as mean ± 95 % confidence interval (Student t,
:func:`scipy.stats.t.interval`). A difference between two cells is *claimed only where
their intervals do not overlap*; the generated text says which pairs separate.

**Eq 24 scaling** (stated rule, computed per test from the PID cell): with ``e95`` the
95th percentile of ``|e|`` over the PID runs (both axes, all seeds), ``w_i = x/e95`` and
``v_i = s·k_i/cosh(x)`` (:attr:`Params.tau_arg` ``x``, :attr:`Params.tau_share` ``s``):
at ``|e| = e95`` the τ term adds the share ``s`` to its linear gain, at ``e = 0``
``s/cosh(x)`` (Eq 24's constant part). NPID is also run at the shares
:attr:`Params.tau_shares` to show whether any sensible setting matters.

**Adaptation rates**: the adaptation study's chosen γ (``data/gains/anpid_adapted_<rule>.json``,
written by ``python -m magcarrier.experiments.adaptation --write-gains data/gains``;
falling back to ``anpid_hand*.json``); the projection bound of the adapted gains is
raised to at least :attr:`Params.gain_headroom` times the largest initial gain (the tuned
k_p is above the normalised file's bound).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from magcarrier.control.disturbances import Disturbances, Meniscus
from magcarrier.control.metrics import M2_TO_MM2, M_TO_UM
from magcarrier.control.simulator import System, simulate
from magcarrier.control.tuning import controller_from_gains, load_gains
from magcarrier.reporting.report import Row
from magcarrier.resources import data_dir
from magcarrier.validation import require, require_int, require_positive

__all__ = [
    "CELLS",
    "EQUIVALENT_PID",
    "METRICS",
    "TESTS",
    "Params",
    "Result",
    "Stat",
    "adaptation_gains",
    "ci95",
    "figures",
    "run",
    "section",
    "separated",
    "tables",
]

RULES = ("mit", "normalized")
RULE_SHORT = {"mit": "MIT", "normalized": "normalised"}
CELLS = (
    "PID",
    "NPID",
    "A-PID (MIT)",
    "A-NPID (MIT)",
    "A-PID (normalised)",
    "A-NPID (normalised)",
)
"""The ablation cells, in report order."""

EQUIVALENT_PID = "PID, gains x (1 + τ share at the median |e|)"
"""A fixed-gain PID as strong as the NPID at its typical error: does the non-linearity
matter, or only the extra gain?"""

TESTS = ("A", "B", "C", "wall")
"""Fig 8 tests A, B, C and Fig 15's wall test."""

METRICS = {"ise_mm2s": "mm²·s", "sse_um": "µm", "max_dev_um": "µm"}
"""Metric → unit."""

_TEST_SETUP = {  # scene, speed (None: Params.wall_speed), initial gains, meniscus
    "A": ("paper", 1e-3, "hand", False),
    "B": ("paper", 250e-6, "hand", False),
    "C": ("paper", 1e-3, "tuned", False),
    "wall": ("wall_goal", None, "hand", True),
}
_MAIN_METRIC = {"A": "ise_mm2s", "B": "ise_mm2s", "C": "ise_mm2s", "wall": "sse_um"}


@dataclass(frozen=True)
class Params:
    """Inputs of the ablation.

    Parameters
    ----------
    quick : bool
        Small sizes for tests (tests A and wall, 4 seeds, 1 s settling, 200 µm/s).
    n_seeds : int
        Seeds per cell (>= 2; the issue asks for >= 20).
    tests : tuple of str
        Subset of :data:`TESTS`.
    wall_speed : float
        Speed of the wall test, m/s (> 0).
    settle_time : float
        Time held at the goal, s (> 0).
    noise_std : float
        Measurement noise, m (>= 0); Brownian motion is always on.
    tau_arg : float
        ``x = w_i·e95`` (> 0).
    tau_share : float
        ``s``: share of the linear gain added by τ at ``e95`` (> 0).
    tau_shares : tuple of float
        Shares of the NPID side sweep (each > 0).
    gain_headroom : float
        Adapted-gain bound at least this times the largest initial gain (>= 1).
    """

    quick: bool = False
    n_seeds: int = 20
    tests: tuple[str, ...] = TESTS
    wall_speed: float = 44e-6
    settle_time: float = 3.0
    noise_std: float = 1e-6
    tau_arg: float = 2.0
    tau_share: float = 0.5
    tau_shares: tuple[float, ...] = field(default_factory=lambda: (0.1, 0.5, 1.0, 2.0))
    gain_headroom: float = 1.5

    def __post_init__(self) -> None:
        require_int("n_seeds", self.n_seeds, minimum=2, maximum=10_000)
        require(
            len(self.tests) >= 1 and all(t in TESTS for t in self.tests),
            "tests",
            self.tests,
            f"a non-empty subset of {TESTS}",
        )
        for name in ("wall_speed", "settle_time", "tau_arg", "tau_share"):
            require_positive(name, getattr(self, name))
        require_positive("noise_std", self.noise_std, allow_zero=True)
        require(
            len(self.tau_shares) >= 1 and all(s > 0 for s in self.tau_shares),
            "tau_shares",
            self.tau_shares,
            "a non-empty tuple of shares > 0",
        )
        require(self.gain_headroom >= 1, "gain_headroom", self.gain_headroom, ">= 1")

    @classmethod
    def quick_params(cls) -> Params:
        """Seconds: tests A and wall, 4 seeds, 1 s settling, 200 µm/s, two NPID shares."""
        return cls(
            quick=True,
            n_seeds=4,
            tests=("A", "wall"),
            wall_speed=200e-6,
            settle_time=1.0,
            tau_shares=(0.5, 1.0),
        )

    @classmethod
    def of(cls, quick: bool, n_seeds: int = 20) -> Params:
        """:meth:`quick_params` when ``quick``, else ``Params(n_seeds=n_seeds)``."""
        return cls.quick_params() if quick else cls(n_seeds=n_seeds)


@dataclass(frozen=True)
class Stat:
    """Mean and 95 % confidence interval (Student t) of one metric over the seeds."""

    mean: float
    lo: float
    hi: float
    n: int

    def text(self, digits: int = 3) -> str:
        """``"mean [lo, hi]"`` with ``digits`` significant digits."""
        return f"{self.mean:.{digits}g} [{self.lo:.{digits}g}, {self.hi:.{digits}g}]"


def ci95(values: Any) -> Stat:
    """Mean and 95 % t interval of ``values`` (1-D, >= 2 finite values; non-finite → NaN stat).

    Parameters
    ----------
    values : array_like, shape (n,)

    Returns
    -------
    Stat
    """
    v = np.asarray(values, dtype=float).ravel()
    require(v.size >= 2, "values", v.size, ">= 2 samples")
    if not np.all(np.isfinite(v)):
        return Stat(float("nan"), float("nan"), float("nan"), int(v.size))
    m = float(v.mean())
    sem = float(stats.sem(v))
    if sem == 0.0:
        return Stat(m, m, m, int(v.size))
    lo, hi = stats.t.interval(0.95, v.size - 1, loc=m, scale=sem)
    return Stat(m, float(lo), float(hi), int(v.size))


def separated(a: Stat, b: Stat) -> int:
    """-1 if ``a``'s interval lies wholly below ``b``'s, +1 above, 0 if they overlap (or NaN)."""
    if not all(np.isfinite(x) for x in (a.lo, a.hi, b.lo, b.hi)):
        return 0
    if a.hi < b.lo:
        return -1
    if a.lo > b.hi:
        return 1
    return 0


@dataclass(frozen=True, eq=False)
class Result:
    """What the ablation computed.

    Attributes
    ----------
    params : Params
    values : dict of (test, cell, metric) to ndarray, shape (n_seeds,)
        Per-seed metrics (mm²·s, µm).
    stats : dict of (test, cell, metric) to Stat
    diverged : dict of (test, cell) to int
        Runs (of n_seeds) whose output became non-finite.
    tau : dict of str to dict
        Per test: ``e95_um``, ``median_um``, ``w`` (1/m, per gain), ``v_loop`` (loop units)
        and the τ share of each gain at e = 0, the median ``|e|`` and ``e95``.
    share_sweep : dict of (test, share) to Stat
        NPID's main metric at each of :attr:`Params.tau_shares`.
    gamma : dict of str to dict of str to float
        The γ (loop units) and source file of each rule.
    gains_runs : dict of (test, cell) to object
        One run (seed 0) of each adaptive cell, for the gains' trajectories.
    scale : float
        Output scale of the paper system (A per loop unit).
    b_label : str
        The paper model's ``b``.
    """

    params: Params
    values: dict[tuple[str, str, str], NDArray]
    stats: dict[tuple[str, str, str], Stat]
    diverged: dict[tuple[str, str], int]
    tau: dict[str, dict[str, Any]]
    share_sweep: dict[tuple[str, float], Stat]
    gamma: dict[str, dict[str, Any]]
    gains_runs: dict[tuple[str, str], Any]
    scale: float
    b_label: str


def adaptation_gains(rule: str) -> tuple[dict[str, Any], str]:
    """The adaptive part (γ_i, rule, α, bound) of ``rule`` and the file it came from.

    ``data/gains/anpid_adapted_<rule>.json`` when present (the adaptation study's chosen
    γ), else ``anpid_hand.json`` / ``anpid_hand_normalized.json``.
    """
    require(rule in RULES, "rule", rule, f"one of {RULES}")
    d = data_dir("gains")
    name = f"anpid_adapted_{rule}.json"
    if not (d / name).is_file():
        name = "anpid_hand.json" if rule == "mit" else "anpid_hand_normalized.json"
    _, g = load_gains(d / name)
    keep = ("gamma1", "gamma2", "gamma3", "alpha", "gain_max", "tm")
    out = {k: g[k] for k in keep if k in g}
    out["adaptation"] = rule
    for i in (1, 2, 3):
        out.setdefault(f"gamma{i}", 0.0)
    return out, name


def _initial(gain_set: str) -> dict[str, Any]:
    _, g = load_gains(data_dir("gains") / f"anpid_{gain_set}.json")
    return {k: g[k] for k in ("tf", "kp", "ki", "kd", "tm") if k in g}


def _trajectory(test: str, p: Params) -> tuple[Any, Any, bool, str]:
    from magcarrier.experiments._common import planned
    from magcarrier.planning.trajectory import Trajectory

    scene_name, speed, gain_set, men = _TEST_SETUP[test]
    scene, path = planned(scene_name)
    v = p.wall_speed if speed is None else speed
    return scene, Trajectory.from_path(path, speed=v), men, gain_set


def _metrics(res: Any, scene: Any) -> dict[str, NDArray]:
    m = res.metrics(scene)
    return {
        "ise_mm2s": m.ise.sum(axis=1) * M2_TO_MM2,
        "sse_um": m.sse * M_TO_UM,
        "max_dev_um": m.max_dev * M_TO_UM,
    }


def _batch(
    configs: list[dict[str, Any]], traj: Any, system: System, dist: Disturbances, p: Params
) -> Any:
    """Simulate A-NPID configurations (same non-batchable fields) x seeds in one batch."""
    n = p.n_seeds
    keys = sorted(set().union(*configs))
    gains: dict[str, Any] = {}
    for k in keys:
        vals = [c.get(k, 0.0) for c in configs]
        if isinstance(vals[0], str) or k in ("tf", "tm", "alpha", "gain_max"):
            gains[k] = vals[0]
        else:
            gains[k] = np.repeat(np.asarray(vals, dtype=float), n)
    ctrl = controller_from_gains("anpid", gains, system)
    with np.errstate(all="ignore"):
        return simulate(
            traj,
            ctrl,
            system,
            disturbances=dist,
            seed=list(range(n)) * len(configs),
            settle_time=p.settle_time,
        )


def run(params: Params | None = None) -> Result:
    """Run every cell on every test with ``n_seeds`` seeds.

    Parameters
    ----------
    params : Params, optional
        Default ``Params()``.

    Returns
    -------
    Result
    """
    from magcarrier.paper import b_label

    p = params or Params()
    n = p.n_seeds
    system = System.build("paper")
    scale = system.output_scale
    adapt = {r: adaptation_gains(r) for r in RULES}
    values: dict[tuple[str, str, str], NDArray] = {}
    diverged: dict[tuple[str, str], int] = {}
    tau: dict[str, dict[str, Any]] = {}
    share_sweep: dict[tuple[str, float], Stat] = {}
    gains_runs: dict[tuple[str, str], Any] = {}
    for test in p.tests:
        scene, traj, men, gain_set = _trajectory(test, p)
        dist = Disturbances(
            meniscus=Meniscus() if men else None, noise_std=p.noise_std, brownian=True
        )
        base = _initial(gain_set)
        bound = p.gain_headroom * max(base["kp"], base["ki"], base["kd"])

        def record(res: Any, cells: list[str], test: str = test, scene: Any = scene) -> None:
            met = _metrics(res, scene)
            for q, cell in enumerate(cells):
                sl = slice(q * n, (q + 1) * n)
                for k, v in met.items():
                    values[test, cell, k] = v[sl]
                diverged[test, cell] = int(res.info["diverged"][sl].sum())

        pid = {**base, "gain_max": bound * 10, "v1": 0.0, "v2": 0.0, "v3": 0.0}
        res = _batch([pid], traj, system, dist, p)
        record(res, ["PID"])
        e = np.abs(res.ref - res.pos)  # (n_t, B, 2), every run inside its window
        e = e[res.t <= res.t_end.min()].ravel()
        e95, med = float(np.percentile(e, 95)), float(np.median(e))
        w = p.tau_arg / e95
        lin = {"1": base["kp"], "2": base["ki"], "3": base["kd"]}

        def taus(share: float, lin: dict = lin, w: float = w) -> dict[str, float]:
            return {
                **{f"w{i}": w for i in lin},
                **{f"v{i}": share * lin[i] / np.cosh(p.tau_arg) for i in lin},
            }

        t_main = taus(p.tau_share)
        tau[test] = {
            "e95_um": e95 * 1e6,
            "median_um": med * 1e6,
            "w_per_m": w,
            "v_loop": {f"v{i}": t_main[f"v{i}"] for i in lin},
            "share_at_0": p.tau_share / np.cosh(p.tau_arg),
            "share_at_median": p.tau_share * np.cosh(w * med) / np.cosh(p.tau_arg),
            "share_at_e95": p.tau_share,
        }
        npids = [{**pid, **taus(s)} for s in p.tau_shares]
        for rule in RULES:
            ad, _ = adapt[rule]
            ad = {**ad, "gain_max": max(float(ad.get("gain_max", 60.0)), bound)}
            ad = {k: v for k, v in ad.items() if k != "tm"} | {
                "tm": base.get("tm", ad.get("tm", 0.5))
            }
            cfgs = [
                {**base, **ad, "v1": 0.0, "v2": 0.0, "v3": 0.0},
                {**base, **ad, **t_main},
            ]
            cells = [f"A-PID ({RULE_SHORT[rule]})", f"A-NPID ({RULE_SHORT[rule]})"]
            if rule == "mit":  # the NPID share sweep and the equivalent PID ride along (γ = 0)
                fixed = {"adaptation": "mit", **{f"gamma{i}": 0.0 for i in (1, 2, 3)},
                         "gain_max": cfgs[0]["gain_max"], "tm": cfgs[0]["tm"]}  # fmt: skip
                cfgs += [{**c, **fixed} for c in npids]
                cells += [f"NPID@{s:g}" for s in p.tau_shares]
                k_eq = 1.0 + tau[test]["share_at_median"]
                cfgs.append({**pid, **fixed, **{g: base[g] * k_eq for g in ("kp", "ki", "kd")}})
                cells.append(EQUIVALENT_PID)
            res = _batch(cfgs, traj, system, dist, p)
            record(res, cells)
            for q, cell in enumerate(cells[:2]):
                gains_runs[test, cell] = res.run(q * n)
        for s in p.tau_shares:
            share_sweep[test, s] = ci95(values[test, f"NPID@{s:g}", _MAIN_METRIC[test]])
        main = f"NPID@{p.tau_share:g}"
        if main in {c for (t, c, _) in values if t == test}:
            for k in METRICS:
                values[test, "NPID", k] = values[test, main, k]
            diverged[test, "NPID"] = diverged[test, main]
        else:  # the main share is not in the sweep: run it
            res = _batch([{**npids[0], **t_main}], traj, system, dist, p)
            record(res, ["NPID"])
    st = {k: ci95(v) for k, v in values.items()}
    gamma = {
        r: {**{k: v for k, v in adapt[r][0].items() if k.startswith("gamma")}, "file": adapt[r][1]}
        for r in RULES
    }
    return Result(p, values, st, diverged, tau, share_sweep, gamma, gains_runs, scale, b_label())


def tables(res: Result) -> dict[str, dict[str, NDArray]]:
    """CSV tables: per-cell statistics and the τ scaling.

    Returns
    -------
    dict
        ``ablation_stats`` (test, cell, metric, mean, ci_lo, ci_hi, n, diverged) and
        ``ablation_tau`` (per test: e95 µm, median |e| µm, w 1/m, v in loop units, shares).
    """
    keys = [k for k in res.stats if not k[1].startswith("NPID@")]
    out = {
        "ablation_stats": {
            "test": np.array([k[0] for k in keys]),
            "cell": np.array([k[1] for k in keys]),
            "metric": np.array([k[2] for k in keys]),
            "mean": np.array([res.stats[k].mean for k in keys]),
            "ci95_lo": np.array([res.stats[k].lo for k in keys]),
            "ci95_hi": np.array([res.stats[k].hi for k in keys]),
            "n_seeds": np.array([res.stats[k].n for k in keys]),
            "diverged_runs": np.array([res.diverged[k[0], k[1]] for k in keys]),
        }
    }
    tests = list(res.tau)
    out["ablation_tau"] = {
        "test": np.array(tests),
        "e95_um": np.array([res.tau[t]["e95_um"] for t in tests]),
        "median_abs_error_um": np.array([res.tau[t]["median_um"] for t in tests]),
        "w_per_m": np.array([res.tau[t]["w_per_m"] for t in tests]),
        **{f"{v}_loop_units": np.array([res.tau[t]["v_loop"][v] for t in tests]) for v in ("v1", "v2", "v3")},
        "share_at_0": np.array([res.tau[t]["share_at_0"] for t in tests]),
        "share_at_median": np.array([res.tau[t]["share_at_median"] for t in tests]),
        "share_at_e95": np.array([res.tau[t]["share_at_e95"] for t in tests]),
    }  # fmt: skip
    sw = list(res.share_sweep)
    out["ablation_npid_shares"] = {
        "test": np.array([k[0] for k in sw]),
        "share_at_e95": np.array([k[1] for k in sw]),
        "mean": np.array([res.share_sweep[k].mean for k in sw]),
        "ci95_lo": np.array([res.share_sweep[k].lo for k in sw]),
        "ci95_hi": np.array([res.share_sweep[k].hi for k in sw]),
    }
    return out


def figures(res: Result) -> dict[str, Any]:
    """Cell means with 95 % intervals per test, and the adaptive cells' gains (seed 0)."""
    from magcarrier.plotting import ablation as pl

    tests = list(res.tau)
    cells = [c for c in CELLS if (tests[0], c, "sse_um") in res.stats]
    return {
        "ablation_ci": pl.plot_ablation_ci(
            {(t, c): res.stats[t, c, _MAIN_METRIC[t]] for t in tests for c in cells},
            tests,
            cells,
            {t: f"{'SSE (µm)' if _MAIN_METRIC[t] == 'sse_um' else 'ISE (mm²·s)'}" for t in tests},
        ),
        "ablation_gains": pl.plot_ablation_gains(res.gains_runs),
    }


def _compare(res: Result, test: str, a: str, b: str, metric: str) -> str:
    sa, sb = res.stats[test, a, metric], res.stats[test, b, metric]
    s = separated(sa, sb)
    verdict = {-1: "lower (intervals separate)", 1: "higher (intervals separate)", 0: "no difference resolved (intervals overlap)"}[s]  # fmt: skip
    return f"{a} {sa.text()} vs {b} {sb.text()} {METRICS[metric]}: {verdict}"


_PAIRS = (
    ("NPID", "PID", "the τ terms alone"),
    ("NPID", EQUIVALENT_PID, "the τ terms against a PID with the gain they add at the median |e|"),
    ("A-PID (MIT)", "PID", "the paper's MIT adaptation alone"),
    ("A-NPID (MIT)", "PID", "the paper's A-NPID against its PID"),
    ("A-NPID (MIT)", "A-PID (MIT)", "the τ terms on top of the MIT adaptation"),
    ("A-PID (normalised)", "PID", "the normalised adaptation alone"),
    ("A-NPID (normalised)", "PID", "the normalised A-NPID against the PID"),
)


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows (mean [95 % CI] per test and cell, main metric) and generated notes.

    Parameters
    ----------
    res : Result

    Returns
    -------
    rows : list of Row
    notes : str
        Which differences the intervals support, the τ scaling and shares, the NPID share
        sweep; every number formatted from ``res``.
    """
    rows: list[Row] = []
    paper_claim = {"wall": "A-NPID ≈ 4 vs PID ≈ 150 µm", "A": "—", "B": "—", "C": "—"}
    for test in res.tau:
        met = _MAIN_METRIC[test]
        for cell in CELLS:
            st = res.stats[test, cell, met]
            rows.append(
                Row(
                    "§3.2" if test == "wall" else f"Fig 8{test}",
                    f"{cell}, {'wall test' if test == 'wall' else 'test ' + test}: {met.split('_')[0].upper()} mean [95 % CI]",
                    paper_claim[test] if cell in ("PID", "A-NPID (MIT)") else "—",
                    st.text(),
                    METRICS[met],
                    f"{st.n} seeds; {res.diverged[test, cell]} diverged",
                )
            )
    return rows, _notes(res)


def _notes(res: Result) -> str:
    p = res.params
    g = res.gamma
    out = [
        f"**Set-up.** Paper model ({res.b_label}), 30 fps, one frame latency, {p.noise_std * 1e6:g} µm "
        f"noise and Brownian motion, {p.n_seeds} seeds per cell (the same seeds for every cell); wall test at "
        f"{p.wall_speed * 1e6:.0f} µm/s. Mean [95 % t interval]; a difference is claimed only where the intervals "
        f"do not overlap. Adaptation: paper's MIT rule γ = {g['mit']['gamma1']:.3g} / {g['mit']['gamma2']:.3g} / "
        f"{g['mit']['gamma3']:.3g}, normalised γ = {g['normalized']['gamma1']:.3g} / {g['normalized']['gamma2']:.3g} / "
        f"{g['normalized']['gamma3']:.3g} (k_p / k_i / k_d; from `{g['mit']['file']}`, `{g['normalized']['file']}`).",
        "",
        f"**Eq 24 scaling.** w_i = {p.tau_arg:g}/e95 and v_i = {p.tau_share:g}·k_i/cosh({p.tau_arg:g}), e95 = the 95th "
        "percentile of |e| of the PID runs: "
        + "; ".join(
            f"test {t}: e95 = {d['e95_um']:.3g} µm (median |e| {d['median_um']:.3g} µm), w = {d['w_per_m']:.3g} /m; "
            f"τ adds {d['share_at_0']:.0%} of each gain at e = 0, {d['share_at_median']:.0%} at the median |e|, "
            f"{d['share_at_e95']:.0%} at e95"
            for t, d in res.tau.items()
        ) + ".",
        "",
    ]  # fmt: skip
    for test in res.tau:
        met = _MAIN_METRIC[test]
        name = "wall test" if test == "wall" else f"Fig 8 test {test}"
        lines = [f"- {what}: {_compare(res, test, a, b, met)}" for a, b, what in _PAIRS]
        sweep = ", ".join(f"share {s:g}: {res.share_sweep[test, s].text()}" for s in p.tau_shares)
        sp = [
            separated(res.share_sweep[test, s], res.stats[test, "PID", met]) for s in p.tau_shares
        ]
        nothing = all(v == 0 for v in sp)
        lower = [f"{s:g}" for s, v in zip(p.tau_shares, sp, strict=True) if v < 0]
        higher = [f"{s:g}" for s, v in zip(p.tau_shares, sp, strict=True) if v > 0]
        verdict = (
            "the τ terms make no resolved difference at any share tried."
            if nothing
            else "; ".join(
                part
                for part in (
                    f"lower than the PID at share(s) {', '.join(lower)}" if lower else "",
                    f"higher than the PID at share(s) {', '.join(higher)}" if higher else "",
                )
                if part
            )
            + "."
        )
        lines.append(
            f"- NPID at other τ shares ({METRICS[met]}): {sweep}; PID "
            f"{res.stats[test, 'PID', met].text()}: {verdict}"
        )
        out.append(f"**{name}** ({met.split('_')[0].upper()}):\n" + "\n".join(lines))
        out.append("")
    return "\n".join(out).strip()
