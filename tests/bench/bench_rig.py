"""Loop latency of the rig host on the simulated rig (real firmware in simavr when available).

The simulated camera runs in real time (30 frames/s, a producer thread like a
live camera's grabber) and the unchanged host loop tracks the paper scene at
58 µm/s, then holds the goal, for 2 minutes (``quick``: 15 s). Latency is from
the frame's arrival on the host to ``set_duties`` returning (SET written *and*
acknowledged by the firmware, an upper bound of "SET written"); ``compute`` is
arrival to the SET handed to the link; ``cpu`` is the loop thread's CPU time for the frame (what the
loop costs, whatever else runs on the machine). Targets: latency p99 <= 5 ms
(15 % of a 30 fps frame), no dropped frames.
"""

from __future__ import annotations

import tempfile

import numpy as np


def run(quick: bool) -> dict:
    from magcarrier.planning.scene import Scene
    from magcarrier.rig.dataset import Recorder, load
    from magcarrier.rig.loop import LoopConfig
    from magcarrier.rig.session import plan_reference, rig_controller
    from magcarrier.rig.simulated_rig import SimRig

    duration = 15.0 if quick else 120.0
    scene = Scene.load("data/scenes/paper.toml")
    _, traj = plan_reference(scene, 58e-6)
    config = LoopConfig(
        max_duration_s=duration, settle_s=duration + 1, timeout_after_end_s=duration + 1
    )
    with tempfile.TemporaryDirectory() as tmp, SimRig(traj, realtime=True, fps=30.0) as rig:
        rec = Recorder(tmp, "bench", rig.meta())
        res = rig.build_loop(traj, rig_controller("anpid"), recorder=rec, config=config).run()
        ds = load(res.path)
        kind = rig.kind
    lat = ds["latency_s"] * 1e3
    comp = ds["compute_s"] * 1e3
    cpu = ds["cpu_s"] * 1e3
    per = ds["period_s"][1:] * 1e3
    p50, p99 = np.percentile(lat, [50, 99])
    c50, c99 = np.percentile(comp, [50, 99])
    u50, u99 = np.percentile(cpu, [50, 99])
    dropped = int(ds["dropped_frames"][-1])
    expected = round(duration * 30.0) + 1
    note = f"{kind} board, {ds.n_rows} frames in {duration:g} s, outcome {res.outcome}"
    return {
        "summary": [
            {
                "metric": "loop latency p50 (arrival → SET acked)",
                "value": float(p50),
                "unit": "ms",
                "target": "",
                "ok": None,
                "note": note,
            },
            {
                "metric": "loop latency p99 (arrival → SET acked)",
                "value": float(p99),
                "unit": "ms",
                "target": "<= 5",
                "ok": bool(p99 <= 5.0),
                "note": "includes the firmware's ACK",
            },
            {
                "metric": "compute p50 (arrival → SET handed to the link)",
                "value": float(c50),
                "unit": "ms",
                "target": "",
                "ok": None,
                "note": "detect + track + control",
            },
            {
                "metric": "compute p99 (arrival → SET handed to the link)",
                "value": float(c99),
                "unit": "ms",
                "target": "<= 5",
                "ok": bool(c99 <= 5.0),
                "note": "",
            },
            {
                "metric": "loop CPU time per frame p50 / p99 (thread_time)",
                "value": float(u99),
                "unit": "ms",
                "target": "",
                "ok": None,
                "note": f"p50 {u50:.2f} ms; the work itself, without waiting for a core "
                "(the latency minus this is scheduling and the serial round trip)",
            },
            {
                "metric": "frame period jitter (std)",
                "value": float(np.std(per)),
                "unit": "ms",
                "target": "",
                "ok": None,
                "note": f"mean period {np.mean(per):.2f} ms",
            },
            {
                "metric": "dropped frames",
                "value": dropped,
                "unit": "frames",
                "target": "0",
                "ok": dropped == 0,
                "note": f"{ds.n_rows} of {expected} frames processed",
            },
        ],
        "cpu_ms": {"p50": float(u50), "p99": float(u99)},
        "board": kind,
        "outcome": res.outcome,
        "latency_ms": {
            "p50": float(p50),
            "p90": float(np.percentile(lat, 90)),
            "p99": float(p99),
            "max": float(lat.max()),
        },
        "frames": ds.n_rows,
    }
