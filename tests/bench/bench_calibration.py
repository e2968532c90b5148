"""Plant calibration targets on lockstep simulated rigs with unseen true plants.

:mod:`magcarrier.experiments.rig_calibration`: 20 trials (``quick``: 2), each an unseen
true plant (coil factors 0.75-1.1 × the model's, latency 0-3 frames, a drift, meniscus
and Brownian motion on) calibrated by the default protocol through the ordinary loop
and fitted; then a closed-loop A-NPID run on each of the first 20 trials' plants
(``quick``: none), paired over these plant draws: run ``s`` is on trial ``s``'s unseen
plant with noise seed ``s``, in three arms on that plant and seed: without a calibration,
with trial ``s``'s own fitted calibration, and with trial ``s``'s true plant given to the
host (the oracle: what knowing the plant would change). No calibration is run for the
closed loop: each closed-loop task depends on its trial's task and reuses its fit.
Lockstep runs: the numbers do not depend on machine load (only the wall time does). The
tasks run on a dask ``LocalCluster`` of one worker per core; the per-trial and per-draw
results are saved as ``record`` (:func:`~magcarrier.experiments.rig_calibration_record.to_record`)
in ``results.json``, which notebook 11 reads (the full study exceeds a notebook's budget).

Targets: every coil within 5 % and inside its 2σ interval in ≥ 90 % of the trials, the
latency exact in every trial, the calibration run ≤ 90 s of rig time; the closed-loop
mean per-draw change of ISE and SSE with its 95 % Student-t interval over the plant draws
(improvement = interval below 0; an interval of zero width is said, not printed); the
oracle's change is a reference beside it, not a target.

The live view's benchmark (the loop with and without it) is in :mod:`tests.bench.bench_rig`.
"""

from __future__ import annotations

import os
import time


def run(quick: bool) -> dict:
    from magcarrier.experiments import rig_calibration as rc
    from magcarrier.reporting.sections.rig_calibration import ci_words

    params = rc.Params(n_trials=2 if quick else 20, n_seeds=0 if quick else 20)
    workers = os.cpu_count() or 1
    t0 = time.perf_counter()
    res = rc.run(params, n_workers=workers, on_task=_progress)  # on a dask LocalCluster
    study_wall_s = time.perf_counter() - t0
    s = rc.summary(res)
    note = f"{s['trials']} unseen plants, lockstep simulated rig"
    rows = [
        {
            "metric": "trials with the coil's factor within 5 % and inside 2σ (worst coil)",
            "value": s["coil_ok_fraction_min"] * 100,
            "unit": "%",
            "target": f">= {rc.COIL_TARGET_FRACTION * 100:g}",
            "ok": s["coil_ok_fraction_min"] >= rc.COIL_TARGET_FRACTION,
            "note": f"{note}; exact 2σ intervals, the coils independent, pass this with "
            "probability "
            f"{rc.worst_coil_pass_probability(s['trials']):.0%} at {s['trials']} trials",
        },
        {
            "metric": "trials with all four coils within 5 % and inside 2σ",
            "value": s["trials_ok_fraction"] * 100,
            "unit": "%",
            "target": "",
            "ok": None,
            "note": f"about {rc.ALL_FOUR_2SE_COVERAGE:.0%} for exact 2σ intervals ((2Φ(2) − 1)⁴)",
        },
        {
            "metric": "largest coil factor error",
            "value": s["max_abs_rel_error"] * 100,
            "unit": "%",
            "target": "<= 5",
            "ok": s["max_abs_rel_error"] <= 0.05,
            "note": note,
        },
        {
            "metric": "coil factors inside their 2σ interval",
            "value": s["within_2se_fraction"] * 100,
            "unit": "%",
            "target": "",
            "ok": None,
            "note": f"about {rc.TWO_SE_COVERAGE:.0%} if the standard errors are right",
        },
        {
            "metric": "latency exact",
            "value": s["latency_exact_fraction"] * 100,
            "unit": "%",
            "target": "100",
            "ok": s["latency_exact_fraction"] == 1.0,
            "note": f"true latency 0-{params.max_latency} frames",
        },
        {
            "metric": "calibration run, rig time",
            "value": s["rig_time_max_s"],
            "unit": "s",
            "target": "<= 90",
            "ok": s["rig_time_max_s"] <= 90.0,
            "note": f"protocol schedule {s['protocol_duration_s']:.1f} s",
        },
    ]
    for name, label, unit in (("ise", "ISE", "mm²·s"), ("sse", "SSE", "µm")):
        for arm, what in (("", "the calibration"), ("oracle_", "the true plant (oracle)")):
            key = f"{name}_{arm}change"
            if f"{key}_pct" not in s:
                continue
            lo, hi = s[f"{key}_ci95_pct"]
            degenerate = s[f"{key}_degenerate"]
            mean = s[f"{name}_{arm or 'calibrated_'}mean"]
            rows.append(
                {
                    "metric": f"closed-loop {label} change with {what}, mean per plant draw",
                    "value": s[f"{key}_pct"],
                    "unit": "%",
                    "target": "" if arm else "interval < 0 (improves)",
                    # no claim from an interval of zero width
                    "ok": None if arm else bool(hi < 0 and not degenerate),
                    "note": f"{ci_words(lo, hi, degenerate=degenerate)} over "
                    f"{s['closed_loop_draws']} plant draws (trial s's plant, noise seed s); "
                    f"means {s[f'{name}_uncalibrated_mean']:.3g} → {mean:.3g} {unit}"
                    + ("; a reference: what knowing the plant changes" if arm else ""),
                }
            )
    rows.append(
        {
            "metric": "calibration study, wall time",
            "value": study_wall_s,
            "unit": "s",
            "target": "",
            "ok": None,
            "note": f"{s['trials']} trials + {len(rc.ARMS) * params.n_seeds} closed-loop runs "
            f"on the first {params.n_seeds} trials' plants, on {workers} dask workers",
        }
    )
    from magcarrier.experiments.rig_calibration_record import to_record

    record = to_record(res, saved_by="make bench", wall_s=study_wall_s, workers=workers)
    return {"summary": rows, "details": s, "record": record}


def _progress(kind: str, index: int, value) -> None:
    """One line per finished task in the log (partial results of a long run)."""
    import json

    if kind == "trial":
        t, f, se = (value[k] for k in ("true", "fitted", "se"))
        line = {
            "rel_error_pct": [(b - a) / a * 100 for a, b in zip(t, f, strict=True)],
            "z": [(b - a) / e for a, b, e in zip(t, f, se, strict=True)],
            "latency": [value["true_latency"], value["fitted_latency"]],
            "rig_time_s": value["rig_time_s"],
            "verdict": value["verdict"],
        }
    else:
        line = dict(zip(("ise_mm2s", "sse_um", "outcome"), value, strict=True))
    print(f"[calibration] {kind} {index} {json.dumps(line, default=float)}", flush=True)
