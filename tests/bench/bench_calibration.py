"""Plant calibration targets (issue 14) on lockstep simulated rigs with unseen true plants.

:mod:`magcarrier.experiments.rig_calibration`: 20 trials (``quick``: 2), each an unseen
true plant (coil factors 0.75-1.1 × the model's, latency 0-3 frames, a drift, meniscus
and Brownian motion on) calibrated by the default protocol through the ordinary loop
and fitted; then 20 seeds per arm (``quick``: 0) of a closed-loop A-NPID run on a
mismatched plant without and with the calibration. Lockstep runs: the numbers do not
depend on machine load (only the wall time does).

Targets: every coil within 5 % and inside its 2σ interval in ≥ 90 % of the trials, the
latency exact in every trial, the calibration run ≤ 90 s of rig time; the closed-loop
change of ISE and SSE with its 95 % interval over the paired seeds (improvement = < 0).

The live view (:mod:`magcarrier.rig.live_view`) must not slow the loop: the same
real-time simulated run (30 frames/s, 60 s; ``quick``: 15 s) with and without the view,
the view polled like a browser does (state at 5 Hz, frame at 10 Hz, from another
thread); the loop latency p99 and the dropped frames of both, against the rig's targets
(p99 <= 5 ms, no drops, :mod:`tests.bench.bench_rig`).
"""

from __future__ import annotations

import threading
import time
import urllib.request


def run(quick: bool) -> dict:
    from magcarrier.experiments import rig_calibration as rc

    params = rc.Params(n_trials=2 if quick else 20, n_seeds=0 if quick else 20)
    res = rc.run(params)
    s = rc.summary(res)
    note = f"{s['trials']} unseen plants, lockstep simulated rig"
    rows = [
        {
            "metric": "trials with the coil's factor within 5 % and inside 2σ (worst coil)",
            "value": s["coil_ok_fraction_min"] * 100,
            "unit": "%",
            "target": ">= 90",
            "ok": s["coil_ok_fraction_min"] >= 0.9,
            "note": note,
        },
        {
            "metric": "trials with all four coils within 5 % and inside 2σ",
            "value": s["trials_ok_fraction"] * 100,
            "unit": "%",
            "target": "",
            "ok": None,
            "note": "about 83 % for exact 2σ intervals (0.954⁴)",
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
            "note": "about 95 % if the standard errors are right",
        },
        {
            "metric": "latency exact",
            "value": s["latency_exact_fraction"] * 100,
            "unit": "%",
            "target": "100",
            "ok": s["latency_exact_fraction"] == 1.0,
            "note": "true latency 0-3 frames",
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
        if f"{name}_change_pct" not in s:
            continue
        lo, hi = s[f"{name}_change_ci95_pct"]
        rows.append(
            {
                "metric": f"closed-loop {label} change with the calibration",
                "value": s[f"{name}_change_pct"],
                "unit": "%",
                "target": "< 0 (improves)",
                "ok": hi < 0,
                "note": f"95 % CI [{lo:+.1f}, {hi:+.1f}] %, {s['closed_loop_seeds']} seeds; "
                f"{s[f'{name}_uncalibrated_mean']:.3g} → {s[f'{name}_calibrated_mean']:.3g} {unit}",
            }
        )
    rows += _view_rows(15.0 if quick else 60.0)
    return {"summary": rows, "details": s}


def _timed_run(duration: float, view: bool) -> dict:
    import tempfile

    import numpy as np

    from magcarrier.planning.scene import Scene, scene_path
    from magcarrier.rig.dataset import Recorder, load
    from magcarrier.rig.live_view import LiveView, attach
    from magcarrier.rig.loop import LoopConfig
    from magcarrier.rig.session import plan_reference, rig_controller
    from magcarrier.rig.simulated_rig import SimRig

    _, traj = plan_reference(Scene.load(scene_path("paper")), 58e-6)
    config = LoopConfig(max_duration_s=duration, settle_s=duration + 1)
    with tempfile.TemporaryDirectory() as tmp, SimRig(traj, realtime=True, fps=30.0) as rig:
        loop = rig.build_loop(traj, rig_controller("anpid"), recorder=Recorder(tmp, "v", rig.meta()),
                              config=config)  # fmt: skip
        polled = {"state": 0, "frame": 0}
        if view:
            lv = LiveView(0)
            attach(loop, lv)
            done = threading.Event()

            def client() -> None:  # a browser's polling, in another thread
                k = 0
                while not done.is_set():
                    with urllib.request.urlopen(lv.url + "frame.jpg", timeout=5) as r:
                        r.read()
                        polled["frame"] += 1
                    if k % 2 == 0:
                        with urllib.request.urlopen(lv.url + "state", timeout=5) as r:
                            r.read()
                            polled["state"] += 1
                    k += 1
                    time.sleep(0.1)

            th = threading.Thread(target=client, daemon=True)
            th.start()
        try:
            res = loop.run()
        finally:
            if view:
                done.set()
                th.join(10)
                lv.close()
        ds = load(res.path)
    return {
        "p99_ms": float(np.percentile(ds["latency_s"] * 1e3, 99)),
        "p50_ms": float(np.percentile(ds["latency_s"] * 1e3, 50)),
        "dropped": int(ds["dropped_frames"][-1]),
        "frames": ds.n_rows,
        "polled": polled,
        "kind": rig.kind,
    }


def _view_rows(duration: float) -> list[dict]:
    runs = {
        name: _timed_run(duration, name == "with view") for name in ("without view", "with view")
    }
    rows = []
    for name, r in runs.items():
        note = f"{r['kind']} board, {r['frames']} frames in {duration:g} s"
        if name == "with view":
            note += f"; view polled {r['polled']['frame']} frames, {r['polled']['state']} states"
        rows.append({"metric": f"loop latency p99, {name}", "value": r["p99_ms"], "unit": "ms",
                     "target": "<= 5", "ok": r["p99_ms"] <= 5.0, "note": note})  # fmt: skip
        rows.append({"metric": f"dropped frames, {name}", "value": r["dropped"], "unit": "",
                     "target": "0", "ok": r["dropped"] == 0, "note": note})  # fmt: skip
    return rows
