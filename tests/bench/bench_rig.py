"""Loop latency and CPU time of the rig host on the simulated rig (real firmware in simavr
when available), without and with the live view.

The simulated camera runs in real time (30 frames/s, a producer thread like a
live camera's grabber) and the unchanged host loop tracks the paper scene at
58 µm/s, then holds the goal, for 2 minutes (``quick``: 15 s). Latency is from
the frame's arrival on the host to ``set_duties`` returning (SET written *and*
acknowledged by the firmware, an upper bound of "SET written"); ``compute`` is
arrival to the SET handed to the link; ``cpu`` is the loop thread's CPU time for the
frame up to the SET (``thread_time``: what the loop costs, whatever else runs on the
machine; the primary number on a shared machine). Targets: latency p99 <= 5 ms
(15 % of a 30 fps frame), no dropped frames.

The live view (:mod:`magcarrier.rig.live_view`) must not slow the loop: the same
real-time run without and with the view, 60 s of each (``quick``: 10 s) in three runs per
condition, alternated so that both see the host's drift (this project's machines are
virtual CPUs whose speed moves over minutes; each row says how much CPU time the
hypervisor stole meanwhile, :mod:`tests.bench.host`), the view polled like its page
does (``/state?since=N`` at 5 Hz and the frame at 10 Hz) by a client in another
process, as a browser is; CPU per frame, latency p99 and dropped frames of both, against
the same targets.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from typing import Any

import numpy as np

from tests.bench.host import HostWatch, steal_text

_CLIENT = """
import json, sys, time, urllib.request
url, frames, states, have, k = sys.argv[1], 0, 0, 0, 0
due = time.monotonic()
while True:  # the page's polling (its timers fire on a fixed schedule), until the server is gone
    try:
        with urllib.request.urlopen(url + "frame.jpg", timeout=5) as r:
            r.read()
            frames += 1
        if k % 2 == 0:
            with urllib.request.urlopen(f"{url}state?since={have}", timeout=5) as r:
                have = json.loads(r.read())["history_end"]
                states += 1
    except OSError:
        break
    k += 1
    due += 0.1
    time.sleep(max(0.0, due - time.monotonic()))
print(json.dumps({"frame": frames, "state": states}))
"""


def _timed_run(duration: float, view: bool = False) -> dict[str, Any]:
    """One real-time simulated run of ``duration`` s; its timing columns (ms) and counts."""
    from magcarrier.planning.scene import Scene, scene_path
    from magcarrier.rig.dataset import Recorder, load
    from magcarrier.rig.live_view import LiveView, attach
    from magcarrier.rig.loop import LoopConfig
    from magcarrier.rig.session import plan_reference, rig_controller
    from magcarrier.rig.simulated_rig import SimRig

    _, traj = plan_reference(Scene.load(scene_path("paper")), 58e-6)
    config = LoopConfig(
        max_duration_s=duration, settle_s=duration + 1, timeout_after_end_s=duration + 1
    )
    polled = {"state": 0, "frame": 0}
    lv = None
    with tempfile.TemporaryDirectory() as tmp, SimRig(traj, realtime=True, fps=30.0) as rig:
        rec = Recorder(tmp, "bench", rig.meta())
        loop = rig.build_loop(traj, rig_controller("anpid"), recorder=rec, config=config)
        client = None
        if view:
            lv = LiveView(0)
            attach(loop, lv)
            client = subprocess.Popen(
                [sys.executable, "-c", _CLIENT, lv.url], stdout=subprocess.PIPE, text=True
            )
        try:
            with HostWatch() as host:
                res = loop.run()
        finally:
            if lv is not None:
                lv.close()  # the client then stops and reports its counts
            if client is not None:
                out, _ = client.communicate(timeout=30)
                polled.update(json.loads(out or "{}"))
        ds = load(res.path)
        kind = rig.kind
    return {
        "latency": ds["latency_s"] * 1e3,
        "compute": ds["compute_s"] * 1e3,
        "cpu": ds["cpu_s"] * 1e3,
        "period": ds["period_s"][1:] * 1e3,
        "dropped": int(ds["dropped_frames"][-1]),
        "frames": ds.n_rows,
        "expected": round(duration * 30.0) + 1,
        "outcome": res.outcome,
        "cpu_frame": (res.summary["cpu_frame_p50_s"] * 1e3, res.summary["cpu_frame_p99_s"] * 1e3),
        "kind": kind,
        "polled": polled,
        "view_frames_served": None if lv is None else lv.frames_served,
        "view_drops": None if lv is None else lv.view_drops,
        "steal_pct": host.record["steal_pct"],
    }


def _pooled(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Runs of one condition as one: per-frame arrays joined, counts summed."""
    out = dict(runs[0])
    for key in ("latency", "compute", "cpu"):
        out[key] = np.concatenate([r[key] for r in runs])
    for key in ("dropped", "frames", "expected"):
        out[key] = sum(r[key] for r in runs)
    out["cpu_frame"] = (
        float(np.median([r["cpu_frame"][0] for r in runs])),
        float(max(r["cpu_frame"][1] for r in runs)),
    )
    out["polled"] = {k: sum(r["polled"][k] for r in runs) for k in ("state", "frame")}
    out["outcomes"] = [r["outcome"] for r in runs]
    for key in ("view_frames_served", "view_drops"):
        vals = [r[key] for r in runs]
        out[key] = None if None in vals else sum(vals)
    steal = [r["steal_pct"] for r in runs]
    out["steal_pct"] = None if None in steal else float(np.mean(steal))
    return out


def _view_rows(duration: float, pairs: int = 3) -> tuple[list[dict], dict]:
    """Without and with the view, ``pairs`` runs of each of ``duration / pairs`` s,
    alternated (the host's speed drifts over minutes: both conditions see the same drift)."""
    parts: dict[str, list] = {"without": [], "with view": []}
    for _ in range(pairs):
        for name in parts:
            parts[name].append(_timed_run(duration / pairs, name == "with view"))
    runs = {name: _pooled(rs) for name, rs in parts.items()}
    rows, details = [], {}
    for name, r in runs.items():
        label = "without view" if name == "without" else name
        u50, u99 = np.percentile(r["cpu"], [50, 99])
        p99 = float(np.percentile(r["latency"], 99))
        note = (
            f"{r['kind']} board, {r['frames']} of {r['expected']} frames in {pairs} runs of "
            f"{duration / pairs:.3g} s alternated with the other condition; link round trip "
            f"(latency − compute) p99 {np.percentile(r['latency'] - r['compute'], 99):.2f} ms; "
            f"CPU time stolen by the hypervisor {steal_text(r['steal_pct'])}"
        )
        if r["polled"]["frame"]:
            note += (
                f"; page polled {r['polled']['frame']} frames, {r['polled']['state']} states; "
                f"view served {r['view_frames_served']}, dropped {r['view_drops']} of its own"
            )
        rows += [
            {"metric": f"loop CPU per frame p50, {label}", "value": float(u50), "unit": "ms",
             "target": "", "ok": None, "note": f"p99 {u99:.2f} ms, whole frame: median of "
             f"the runs' p50 {r['cpu_frame'][0]:.2f} ms, worst run's p99 "
             f"{r['cpu_frame'][1]:.2f} ms; outcomes {', '.join(r['outcomes'])}; {note}"},
            {"metric": f"loop latency p99, {label}", "value": p99, "unit": "ms",
             "target": "<= 5", "ok": p99 <= 5.0, "note": note},
            {"metric": f"dropped frames, {label}", "value": r["dropped"], "unit": "frames",
             "target": "0", "ok": r["dropped"] == 0, "note": note},
        ]  # fmt: skip
        details[label] = {
            "cpu_ms": {"p50": float(u50), "p99": float(u99)},
            "cpu_frame_ms": {"p50": r["cpu_frame"][0], "p99": r["cpu_frame"][1]},
            "latency_p99_ms": p99,
            "dropped": r["dropped"],
            "frames": r["frames"],
            "polled": r["polled"],
            "view_frames_served": r["view_frames_served"],
            "view_drops": r["view_drops"],
            "steal_pct": r["steal_pct"],
        }
    return rows, details


def run(quick: bool) -> dict:
    duration = 15.0 if quick else 120.0
    r = _timed_run(duration)
    lat, comp, cpu, per = r["latency"], r["compute"], r["cpu"], r["period"]
    p50, p99 = np.percentile(lat, [50, 99])
    c50, c99 = np.percentile(comp, [50, 99])
    u50, u99 = np.percentile(cpu, [50, 99])
    dropped = r["dropped"]
    note = f"{r['kind']} board, {r['frames']} frames in {duration:g} s, outcome {r['outcome']}"
    summary = [
        {
            "metric": "loop CPU time per frame p50 (thread_time)",
            "value": float(u50),
            "unit": "ms",
            "target": "",
            "ok": None,
            "note": f"p99 {u99:.2f} ms; the work itself up to the SET, without waiting for a "
            "core (the latency minus this is scheduling and the serial round trip)",
        },
        {
            "metric": "loop CPU time per frame p50, the whole frame (thread_time)",
            "value": r["cpu_frame"][0],
            "unit": "ms",
            "target": "",
            "ok": None,
            "note": f"p99 {r['cpu_frame'][1]:.2f} ms; up to the SET, then the SET, the "
            "tracker's force model, the row, the events and the status callback",
        },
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
            "note": "includes the firmware's ACK: link round trip (latency − compute) p50 "
            f"{np.percentile(lat - comp, 50):.2f} / p99 {np.percentile(lat - comp, 99):.2f} ms; "
            f"CPU time stolen by the hypervisor during the run {steal_text(r['steal_pct'])}",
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
            "note": f"{r['frames']} of {r['expected']} frames processed",
        },
    ]
    view_rows, view = _view_rows(10.0 if quick else 60.0)
    return {
        "summary": summary + view_rows,
        "cpu_ms": {"p50": float(u50), "p99": float(u99)},
        "cpu_frame_ms": {"p50": r["cpu_frame"][0], "p99": r["cpu_frame"][1]},
        "board": r["kind"],
        "outcome": r["outcome"],
        "latency_ms": {
            "p50": float(p50),
            "p90": float(np.percentile(lat, 90)),
            "p99": float(p99),
            "max": float(lat.max()),
        },
        "frames": r["frames"],
        "view": view,
    }
