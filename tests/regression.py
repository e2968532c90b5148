"""The regression table ``tests/data/regression.json``: key outputs at fixed inputs and seeds.

Each :class:`Case` recomputes a few numbers the paper's figures rest on through the public
API only (an experiment's ``run``/``Params``, or a library function), with small fixed
inputs so that the whole table takes seconds. :mod:`tests.test_regression` recomputes
every case and compares it with the stored table; it never writes the table. After a
change that moves a number on purpose, write the table anew and commit it with the
change::

    .venv/bin/python -m tests.regression            # compare, print what moved, write nothing
    .venv/bin/python -m tests.regression --write    # store the numbers of this tree

A number passes when ``|new - stored| <= max(rel * |stored|, abs)`` with the case's
``rel`` and ``abs``. The tolerances are tight (float64 rounding, not science): how far
rounding alone moves each case was measured by computing it two ways that round
differently, and the case's ``why`` says how.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

TABLE = Path(__file__).resolve().parent / "data" / "regression.json"
"""Where the table is stored."""

#: Relative tolerance of the float64 computations. The closed-loop cases were run on both
#: simulator engines (numpy, and the numba kernel whose multiply-adds may be fused, i.e. the
#: rounding a CPU with or without FMA gives): they agree to 3e-13 relative, so 1e-9 leaves
#: three orders of magnitude for rounding and still catches any change of substance.
REL = 1e-9


@dataclass(frozen=True)
class Case:
    """One entry of the table.

    Parameters
    ----------
    name : str
        Key in the table.
    produced_by : str
        The call that computes it, as a reader would type it.
    unit : str
        Unit of every value of the case.
    compute : callable
        ``() -> {value name: number}``.
    rel, abs : float
        Relative and absolute tolerance (a value passes within the larger of the two).
    why : str
        Why this tolerance.
    """

    name: str
    produced_by: str
    unit: str
    compute: Callable[[], dict[str, float]]
    rel: float = REL
    abs: float = 0.0
    why: str = (
        "deterministic float64 computation: only rounding may differ between machines, "
        "far below 1e-9 relative"
    )


def _fig8_ise() -> dict[str, float]:
    from magcarrier.experiments import tracking_sim

    res = tracking_sim.run(tracking_sim.Params(quick=True))
    return {
        f"{t.label}_{axis}": float(t.metrics.ise[0, k])
        for t in res.tests
        for k, axis in enumerate("xy")
    }


#: Fig 15 configuration of the table: one speed, one seed, the paper model.
FIG15_SPEED = 58e-6  # m/s, the fastest of the paper's experimental speeds
FIG15_GAIN_SETS = ("hand", "hand_normalized")


def _fig15_sse() -> dict[str, float]:
    from magcarrier.experiments import steady_state

    _, _, rows, _ = steady_state.fig15(
        speeds=(FIG15_SPEED,),
        gain_sets=FIG15_GAIN_SETS,
        scenarios=(steady_state.Fig15Scenario("paper model"),),  # meniscus on and off
        seed=0,
        n_seeds=1,
    )
    # the PID of both gain sets is one run (same linear part): keep it once
    want = [("hand", "pid"), *((g, "anpid") for g in FIG15_GAIN_SETS)]
    got = {(r.gains, r.controller, r.meniscus): r.sse_um[0] for r in rows}
    return {
        f"{g}_{kind}_meniscus_{'on' if men else 'off'}": float(got[g, kind, men])
        for men in (True, False)
        for g, kind in want
    }


def _eq9_coefficients() -> dict[str, float]:
    from magcarrier.physics.eq9_fit import fit_eq9

    c = fit_eq9().coeffs_paper_units
    return {f"c{3 - k}": float(v) for k, v in enumerate(c)}


def _apf_paper_scene() -> dict[str, float]:
    from magcarrier.planning.apf import plan
    from magcarrier.planning.scene import Scene
    from magcarrier.resources import data_dir

    res = plan(Scene.load(data_dir("scenes") / "paper.toml"))
    if res.status != "reached":
        raise RuntimeError(f"the APF planner did not reach the paper scene's goal: {res.status}")
    return {"length": float(res.length), "min_clearance": float(res.min_clearance)}


#: Detections of the brightfield frame stored, the first by column.
N_PARTICLES_STORED = 3


def _brightfield_detections() -> list:
    import cv2

    from magcarrier.resources import data_dir
    from magcarrier.vision.detect import detect_all

    frame = cv2.imread(str(data_dir("brightfield") / "bf_0000.png"), cv2.IMREAD_GRAYSCALE)
    if frame is None:
        raise FileNotFoundError("data/brightfield/bf_0000.png could not be read")
    return sorted(detect_all(frame), key=lambda d: (d.x, d.y))


def _brightfield_count() -> dict[str, float]:
    return {"n_found": float(len(_brightfield_detections()))}


def _brightfield_particles() -> dict[str, float]:
    out = {}
    for k, d in enumerate(_brightfield_detections()[:N_PARTICLES_STORED]):
        out |= {f"p{k}_x": float(d.x), f"p{k}_y": float(d.y), f"p{k}_radius": float(d.radius)}
    return out


CASES: tuple[Case, ...] = (
    Case(
        "fig8_ise",
        "magcarrier.experiments.tracking_sim.run(Params(quick=True)): tests A, B, C, "
        "metrics.ise[0] per axis (A-NPID on the paper plant, no noise, 1 s at the goal)",
        "m²·s",
        _fig8_ise,
        why="deterministic closed loop (no noise): the numpy and numba simulator engines, "
        "which round differently, agree to 1.5e-14 relative",
    ),
    Case(
        "fig15_sse",
        "magcarrier.experiments.steady_state.fig15(speeds=(58e-6,), "
        "gain_sets=('hand', 'hand_normalized'), scenarios=(Fig15Scenario('paper model'),), "
        "seed=0, n_seeds=1): Fig15Row.sse_um[0] of the hand PID and of both A-NPIDs, "
        "meniscus on and off (wall-goal scene, 1 µm noise, 3 s at the goal)",
        "µm",
        _fig15_sse,
        why="seeded noise (numpy Generator streams, the same on every machine): the numpy "
        "and numba engines agree to 2.2e-13 relative",
    ),
    Case(
        "eq9_coefficients",
        "magcarrier.physics.eq9_fit.fit_eq9().coeffs_paper_units (paper coil, μr = 100, "
        "0-30 mm, 301 samples): c3 x³ + c2 x² + c1 x + c0",
        "mT²/mm with x in mm",
        _eq9_coefficients,
        why="linear least squares (scipy) on a scaled abscissa: only LAPACK's rounding "
        "differs between builds",
    ),
    Case(
        "apf_paper_scene",
        "magcarrier.planning.apf.plan(Scene.load(data/scenes/paper.toml)) with APFParams(): "
        "PlanResult.length and .min_clearance",
        "m",
        _apf_paper_scene,
    ),
    Case(
        "brightfield_count",
        "len(magcarrier.vision.detect.detect_all(data/brightfield/bf_0000.png)) "
        "with DetectorParams() (a real trackpy-examples frame of five particles)",
        "particles",
        _brightfield_count,
        rel=0.0,
        why="a count: exact",
    ),
    Case(
        "brightfield_particles",
        "magcarrier.vision.detect.detect_all(data/brightfield/bf_0000.png) with "
        "DetectorParams(), sorted by (x, y): x, y, radius of the first "
        f"{N_PARTICLES_STORED}",
        "px",
        _brightfield_particles,
        why="OpenCV's filters (SIMD code chosen per CPU) and numpy's sub-pixel fits: with "
        "those SIMD paths switched off (cv2.setUseOptimized(False)) the result is bit-identical",
    ),
)


def compute(case: Case) -> dict[str, float]:
    """The values of ``case`` computed by this tree."""
    return case.compute()


def entry(case: Case, values: Mapping[str, float]) -> dict:
    """The table entry of ``case`` holding ``values``."""
    return {
        "produced_by": case.produced_by,
        "unit": case.unit,
        "tolerance": {"rel": case.rel, "abs": case.abs, "why": case.why},
        "values": dict(values),
    }


def compare(name: str, stored: Mapping, new: Mapping[str, float]) -> list[str]:
    """Every value of ``new`` outside the tolerance of the ``stored`` entry, one line each.

    Names missing on either side count as moved (a case that lost or gained an output).
    """
    tol = stored["tolerance"]
    rel, abs_ = float(tol["rel"]), float(tol["abs"])
    old_values = stored["values"]
    out = []
    for key in sorted(set(old_values) | set(new)):
        if key not in new or key not in old_values:
            side = "no longer computed" if key not in new else "not in the stored table"
            out.append(f"{name}.{key}: {side}")
            continue
        old, now = float(old_values[key]), float(new[key])
        allowed = max(rel * abs(old), abs_)
        if not math.isfinite(now) or abs(now - old) > allowed:
            out.append(
                f"{name}.{key}: stored {old!r}, now {now!r} {stored['unit']} "
                f"(|Δ| = {abs(now - old):.3g}, tolerance rel {rel:g}, abs {abs_:g} "
                f"→ {allowed:.3g})"
            )
    return out


def load(path: Path = TABLE) -> dict:
    """The stored table: ``{"about": str, "cases": {name: entry}}``."""
    return json.loads(path.read_text(encoding="utf-8"))


def write(path: Path = TABLE) -> dict:
    """Compute every case and store the table at ``path``."""
    table = {
        "about": (
            "Key outputs of magcarrier at fixed inputs and seeds, compared by "
            "tests/test_regression.py; written by `python -m tests.regression --write`. "
            "A value passes when |new - stored| <= max(rel*|stored|, abs)."
        ),
        "cases": {c.name: entry(c, compute(c)) for c in CASES},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(table, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    return table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.regression", description=__doc__)
    parser.add_argument("--write", action="store_true", help=f"store the table at {TABLE}")
    args = parser.parse_args(argv)
    if args.write:
        table = write()
        n = sum(len(e["values"]) for e in table["cases"].values())
        print(f"wrote {n} values of {len(CASES)} cases to {TABLE}")
        return 0
    stored = load()["cases"]
    moved = []
    for case in CASES:
        if case.name not in stored:
            moved.append(f"{case.name}: not in the stored table")
            continue
        moved += compare(case.name, stored[case.name], compute(case))
    print("\n".join(moved) if moved else f"all {len(CASES)} cases match {TABLE}")
    return 1 if moved else 0


if __name__ == "__main__":
    sys.exit(main())
