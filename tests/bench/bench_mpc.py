"""MPC timing: the controller alone and inside the rig loop, beside PID and A-NPID.

* **Controller step**: one rig frame's controller call (batch shape (2,): x and y) on
  the paper scene's reference at 58 µm/s with 1 µm noise, 900 frames; thread CPU time
  per frame p50/p99 for PID, A-NPID and MPC (OSQP time limit 3 ms, its rig setting),
  and the MPC's fallback count. Target: MPC p99 <= 5 ms (a 30 fps frame's budget).
* **Rig loop**: the unchanged host loop on the simulated rig in real time (30 fps,
  rendered frames, detector, tracker, firmware link) for 20 s (quick: 6 s) per
  controller; compute p99 (frame arrival → SET handed to the link) and the loop
  thread's CPU p99. Target: compute p99 <= 5 ms with the MPC.
"""

from __future__ import annotations

import tempfile
import time

import numpy as np


def _controllers():
    from magcarrier.rig.run.session import rig_controller

    return {k: rig_controller(k) for k in ("pid", "anpid", "mpc")}


def _step_times(ctrl, frames: int) -> tuple[np.ndarray, int]:
    from magcarrier.planning.scene import Scene, scene_path
    from magcarrier.rig.run.session import plan_reference

    _, traj = plan_reference(Scene.load(scene_path("paper")), 58e-6)
    dt = 1.0 / 30.0
    t = np.arange(frames) * dt
    ref = traj.at(t)[0]
    rng = np.random.default_rng(0)
    y = ref + rng.normal(0.0, 1e-6, ref.shape)
    st = ctrl.init_state((2,))
    out = np.empty(frames)
    for k in range(frames):
        c0 = time.thread_time()
        st, _ = ctrl.step(st, ref[k], y[max(k - 1, 0)], dt)
        out[k] = time.thread_time() - c0
    return out * 1e3, int(np.sum(getattr(st, "fallbacks", 0)))


def _loop(ctrl, duration: float) -> dict:
    from magcarrier.planning.scene import Scene, scene_path
    from magcarrier.rig.boards.simulated_rig import SimRig
    from magcarrier.rig.run.dataset import Recorder, load
    from magcarrier.rig.run.loop import LoopConfig
    from magcarrier.rig.run.session import plan_reference

    _, traj = plan_reference(Scene.load(scene_path("paper")), 58e-6)
    config = LoopConfig(
        max_duration_s=duration, settle_s=duration + 1, timeout_after_end_s=duration + 1
    )
    with tempfile.TemporaryDirectory() as tmp, SimRig(traj, realtime=True, fps=30.0) as rig:
        rec = Recorder(tmp, "bench", rig.meta())
        res = rig.build_loop(traj, ctrl, recorder=rec, config=config).run()
        ds = load(res.path)
        return {
            "compute_ms": np.asarray(ds["compute_s"], float) * 1e3,
            "cpu_ms": np.asarray(ds["cpu_s"], float) * 1e3,
            "outcome": res.outcome,
            "frames": ds.n_rows,
        }


def run(quick: bool) -> dict:
    frames = 300 if quick else 900
    duration = 6.0 if quick else 20.0
    ctrls = _controllers()
    rows, raw = [], {}
    for name, ctrl in ctrls.items():
        ms, fb = _step_times(ctrl, frames)
        p50, p99 = np.percentile(ms, [50, 99])
        raw[f"step_{name}"] = {"p50_ms": float(p50), "p99_ms": float(p99), "fallbacks": fb}
        rows.append(
            {
                "metric": f"{name} controller step CPU p99 (x and y, one frame)",
                "value": float(p99),
                "unit": "ms",
                "target": "<= 5" if name == "mpc" else "",
                "ok": bool(p99 <= 5.0) if name == "mpc" else None,
                "note": f"p50 {p50:.3f} ms over {frames} frames"
                + (f"; {fb} fallbacks (solver time limit 3 ms)" if name == "mpc" else ""),
            }
        )
    pid = raw["step_pid"]["p99_ms"]
    rows.append(
        {
            "metric": "MPC / PID controller step CPU p99",
            "value": raw["step_mpc"]["p99_ms"] / pid if pid > 0 else float("nan"),
            "unit": "ratio",
            "target": "",
            "ok": None,
            "note": f"A-NPID / PID: {raw['step_anpid']['p99_ms'] / pid:.2f}" if pid > 0 else "",
        }
    )
    for name, ctrl in ctrls.items():
        lp = _loop(ctrl, duration)
        c50, c99 = np.percentile(lp["compute_ms"], [50, 99])
        u99 = float(np.percentile(lp["cpu_ms"], 99))
        raw[f"loop_{name}"] = {
            "compute_p50_ms": float(c50),
            "compute_p99_ms": float(c99),
            "cpu_p99_ms": u99,
            "outcome": lp["outcome"],
            "frames": lp["frames"],
        }
        rows.append(
            {
                "metric": f"rig loop compute p99 with {name} (arrival → SET handed to the link)",
                "value": float(c99),
                "unit": "ms",
                "target": "<= 5",
                "ok": bool(c99 <= 5.0),
                "note": f"p50 {c50:.2f} ms, loop CPU p99 {u99:.2f} ms, {lp['frames']} frames "
                f"in {duration:g} s, outcome {lp['outcome']}",
            }
        )
    return {"summary": rows, **raw}
