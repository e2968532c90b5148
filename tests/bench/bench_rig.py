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

The live view (:mod:`magcarrier.rig.run.live_view`) must not slow the loop. The same
real-time run is made in four conditions, 24 runs of 6 s each (``quick``: 4 of 3 s),
one run of each condition per turn, the turns going through all 24 orders of the four
(this project's machines are virtual CPUs whose speed drifts over minutes; the orders
balance a condition's place in its turn and which condition it follows):

- without the view;
- with it, polled like its page does (``/state?since=N`` at 5 Hz and the frame at
  10 Hz) by a client in another process, as a browser is;
- control, other process: the same client polling a static server
  (:mod:`tests.bench.static_server`) in a process of its own, with frame replies of
  about the view's JPEG size (its state reply is a short fixed JSON): the machine-wide
  cost of a page's polling (two more processes, 15 requests a second) with nothing
  added to the loop's process;
- control, in process: the same static server in a thread of the loop's process, with
  the thread switch interval the view sets: what sharing the loop's process and
  interpreter lock with an HTTP server costs, without the view's drawing, JPEG and
  history. Both controls answer whenever asked, while the view serves each request just
  after a SET (the loop's idle time).

The first two conditions' pooled CPU per frame, latency p99 and dropped frames are rows
against the same targets. An *effect* is the mean over the turns of one condition's
per-run statistic minus another's, with its 95 % Student-t interval: the view against
no view; the other-process control against no view (a page's machine-wide cost); the
in-process control against the other-process one (sharing the loop's process); the view
against the in-process control (the view's own work and timing). The primary
statistic is the share of frames over the 5 ms budget (a 6 s run's p99 rests on its two
worst frames; where most frames are over the budget it measures the bulk, not the tail);
the CPU time stolen is a check on the conditions, not an effect of ours alone (a vCPU
that wants to run more is counted more steal). These are 16 intervals without
adjustment: about one in 20 excludes 0 by chance alone.

Every run also carries the wake-up lateness of :class:`tests.bench.host.WakeProbe` (a
10 ms wait in another process): how late a thread that waits gets a CPU back on this
machine at that time, the run's own load included; one probe also runs with nothing of
ours running, between the main run and the view runs. A frame's path waits at least
three times (the loop for the frame, the board's process for the SET, the loop for the
board's reply): if those wake-ups fare like the probe's, the loop's p99 is not expected
below the probe's.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np

from tests.bench import static_server
from tests.bench.host import (
    HostWatch,
    WakeProbe,
    end_process,
    read_line,
    steal_text,
    wake_summary,
    wake_text,
)

_CLIENT = """
import http.client, json, sys, time, urllib.request
url, frames, states, have, k, size = sys.argv[1], 0, 0, 0, 0, 0
due = time.monotonic()
while True:  # the page's polling (its timers fire on a fixed schedule), until the server is gone
    try:
        with urllib.request.urlopen(url + "frame.jpg", timeout=5) as r:
            size += len(r.read())
            frames += 1
        if k % 2 == 0:
            with urllib.request.urlopen(f"{url}state?since={have}", timeout=5) as r:
                have = json.loads(r.read())["history_end"]
                states += 1
    except (OSError, http.client.HTTPException, ValueError, KeyError):
        break
    if k == 0:
        print("ready", flush=True)  # its interpreter is up and one round of polls is done
    k += 1
    due += 0.1
    time.sleep(max(0.0, due - time.monotonic()))
print(json.dumps({"frame": frames, "state": states, "frame_bytes": size}), flush=True)
"""

_STATIC_FRAME_BYTES = 18_000
"""Size of the control server's frame reply, bytes: about the view's JPEG of a 640×480
frame (the view runs' client reports the mean it received, in the notes)."""

_START_TIMEOUT_S = 30.0
"""Longest wait for a helper process (client, control server) to start, s."""


def _timed_run(duration: float, condition: str = "without") -> dict[str, Any]:
    """One real-time simulated run of ``duration`` s; its timing columns (ms) and counts.

    Parameters
    ----------
    duration : float
        Run length, s.
    condition : str
        One of :data:`_CONDITIONS`. With a page (every condition but ``"without"``) the
        run starts once the page's client has made its first round of requests.

    Raises
    ------
    ValueError
        For an unknown ``condition``.
    RuntimeError
        If a helper process (client, server) does not start.
    """
    if condition not in _CONDITIONS:
        raise ValueError(f"condition must be one of {_CONDITIONS}, got {condition!r}")
    from magcarrier.planning.scene import Scene, scene_path
    from magcarrier.rig.boards.simulated_rig import SimRig
    from magcarrier.rig.run.dataset import Recorder, load
    from magcarrier.rig.run.live_view import SWITCH_INTERVAL_S, LiveView, attach
    from magcarrier.rig.run.loop import LoopConfig
    from magcarrier.rig.run.session import plan_reference, rig_controller

    _, traj = plan_reference(Scene.load(scene_path("paper")), 58e-6)
    config = LoopConfig(
        max_duration_s=duration, settle_s=duration + 1, timeout_after_end_s=duration + 1
    )
    polled = {"state": 0, "frame": 0, "frame_bytes": 0}
    helpers: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp, SimRig(traj, realtime=True, fps=30.0) as rig:
        rec = Recorder(tmp, "bench", rig.meta())
        loop = rig.build_loop(traj, rig_controller("anpid"), recorder=rec, config=config)
        with contextlib.ExitStack() as stack:
            stack.callback(_shutdown, helpers, polled)
            url = None
            if condition == "with view":
                helpers["view"] = LiveView(0)
                attach(loop, helpers["view"])
                url = helpers["view"].url
            elif condition == "control, other process":
                helpers["server"] = subprocess.Popen(
                    [sys.executable, "-m", "tests.bench.static_server", str(_STATIC_FRAME_BYTES)],
                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                )  # fmt: skip
                line = read_line(helpers["server"], _START_TIMEOUT_S, "the control server")
                if not line.isdigit():
                    raise RuntimeError(f"the control server printed {line!r}, not a port")
                url = f"http://127.0.0.1:{line}/"
            elif condition == "control, in process":
                helpers["switch"] = sys.getswitchinterval()
                sys.setswitchinterval(min(helpers["switch"], SWITCH_INTERVAL_S))  # as the view
                helpers["local"] = static_server.start(_STATIC_FRAME_BYTES)
                url = f"http://127.0.0.1:{helpers['local'].server_address[1]}/"
            if url is not None:
                helpers["client"] = subprocess.Popen(
                    [sys.executable, "-c", _CLIENT, url], stdout=subprocess.PIPE, text=True
                )
                line = read_line(helpers["client"], _START_TIMEOUT_S, "the page's client")
                if line != "ready":  # its first round of polls failed: it printed its counts
                    raise RuntimeError(f"the page's client did not start polling: {line!r}")
            with HostWatch() as host, WakeProbe() as wake:
                res = loop.run()
        ds = load(res.path)
        kind = rig.kind
    lv = helpers.get("view")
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
        "wake_late": wake.late_s,
        "wake": wake.record,
    }


def _shutdown(helpers: dict[str, Any], polled: dict[str, int]) -> None:
    """End a run's helpers: the view or a control server first (and the switch interval
    restored), then the page's client (which stops once its server is gone), whose
    counts are added to ``polled``."""
    try:
        if "view" in helpers:
            helpers["view"].close()
        if "server" in helpers:  # it stops when its stdin ends
            end_process(helpers["server"], 10.0)
        if "local" in helpers:
            helpers["local"].shutdown()
            helpers["local"].server_close()
        if "switch" in helpers:
            sys.setswitchinterval(helpers["switch"])
    finally:
        if "client" in helpers:
            out = end_process(helpers["client"], 30.0)
            with contextlib.suppress(json.JSONDecodeError, IndexError):
                polled.update(json.loads(out.strip().splitlines()[-1]))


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
    out["polled"] = {k: sum(r["polled"][k] for r in runs) for k in runs[0]["polled"]}
    out["outcomes"] = [r["outcome"] for r in runs]
    for key in ("view_frames_served", "view_drops"):
        vals = [r[key] for r in runs]
        out[key] = None if None in vals else sum(vals)
    steal = [r["steal_pct"] for r in runs]
    out["steal_pct"] = None if None in steal else float(np.mean(steal))
    out["wake_late"] = np.concatenate([r["wake_late"] for r in runs])
    out["wake"] = wake_summary(out["wake_late"], runs[0]["wake"]["period_ms"] / 1e3)
    return out


_BUDGET_MS = 5.0
"""The loop latency target, ms (p99; 15 % of a 30 frames/s period)."""

_OVER = f"frames over {_BUDGET_MS:g} ms"

_STATS = ((_OVER, "%-points"), ("latency p99", "ms"), ("CPU per frame p50", "ms"),
          ("CPU time stolen", "%-points"))  # fmt: skip
"""The statistics compared between conditions, with the unit of a difference."""


def _per_run(r: dict[str, Any]) -> dict[str, float | None]:
    """One run's statistics of :data:`_STATS`: share of frames over the budget (%),
    latency p99 (ms), loop CPU per frame p50 (ms), CPU time stolen (%, None unknown)."""
    return {
        _OVER: 100.0 * float(np.mean(r["latency"] > _BUDGET_MS)),
        "latency p99": float(np.percentile(r["latency"], 99)),
        "CPU per frame p50": float(np.percentile(r["cpu"], 50)),
        "CPU time stolen": None if r.get("steal_pct") is None else float(r["steal_pct"]),
    }


def _effects(
    base: list[dict],
    other: list[dict],
    what: str,
    labels: tuple[str, str],
) -> list[dict[str, Any]]:
    """Mean [95 % t interval] over the turns of ``other`` − ``base`` (runs of the same
    turn paired), per statistic of :data:`_STATS`; ``what`` names the comparison,
    ``labels`` the two conditions. A statistic a run lacks leaves its pair out."""
    from magcarrier.sweep.summary import mean_ci

    def values(runs: list[dict], key: str) -> np.ndarray:
        return np.array([np.nan if v is None else v for v in (_per_run(r)[key] for r in runs)])

    out = []
    for key, unit in _STATS:
        a, b = values(base, key), values(other, key)
        d = b - a
        n = int(np.isfinite(d).sum())
        m, lo, hi = mean_ci(d)
        if n < 2:
            verdict = f"no interval ({n} {'pair' if n == 1 else 'pairs'} with a value)"
        elif lo > 0:
            verdict = "higher: the interval excludes 0"
        elif hi < 0:
            verdict = "lower: the interval excludes 0"
        else:
            verdict = "no difference resolved: the interval includes 0"
        out.append({
            "metric": f"{what} on {key}", "value": None if not np.isfinite(m) else float(m),
            "unit": unit, "target": "", "ok": None,
            "note": f"95 % interval [{lo:.3g}, {hi:.3g}] over {n} turns; {labels[0]} "
                    f"{mean_ci(a)[0]:.3g}, {labels[1]} {mean_ci(b)[0]:.3g} "
                    f"{unit.removesuffix('-points')} (means of the runs); {verdict}",
        })  # fmt: skip
    return out


_CONDITIONS = ("without", "with view", "control, other process", "control, in process")
"""The view runs' conditions (see the module's docstring): no view, the view polled by
the page's client, and the same client polling a static server in a process of its own
or in a thread of the loop's process."""


def _orders(turns: int) -> list[tuple[str, ...]]:
    """The order of :data:`_CONDITIONS` in each of ``turns`` turns: all their orders in
    turn (24 for four), so that over a multiple of that many turns each condition has
    each place, and within a turn follows each other condition, equally often.

    Raises
    ------
    ValueError
        If ``turns`` is not an integer >= 2 (an interval needs two).
    """
    if isinstance(turns, bool) or not isinstance(turns, int) or turns < 2:
        raise ValueError(f"turns must be an integer >= 2, got {turns!r}")
    perms = list(itertools.permutations(_CONDITIONS))
    return [perms[k % len(perms)] for k in range(turns)]


def _view_rows(run_s: float, turns: int) -> tuple[list[dict], dict]:
    """The conditions of :data:`_CONDITIONS`, one run of ``run_s`` s each per turn in the
    orders of :func:`_orders`; pooled rows for no view and the view, then the effect rows
    of the comparisons the module's docstring lists."""
    parts: dict[str, list] = {name: [] for name in _CONDITIONS}
    for order in _orders(turns):
        for name in order:
            parts[name].append(_timed_run(run_s, name))
    runs = {name: _pooled(rs) for name, rs in parts.items()}
    rows, details = [], {}
    for name, r in runs.items():
        label = "without view" if name == "without" else name
        u50, u99 = np.percentile(r["cpu"], [50, 99])
        p99 = float(np.percentile(r["latency"], 99))
        note = (
            f"{r['kind']} board, {r['frames']} of {r['expected']} frames in {turns} runs of "
            f"{run_s:.3g} s in turn with the other conditions; link round trip "
            f"(latency − compute) p99 {np.percentile(r['latency'] - r['compute'], 99):.2f} ms; "
            f"CPU time stolen by the hypervisor {steal_text(r['steal_pct'])}; "
            f"{wake_text(r['wake'])}"
        )
        if r["polled"]["frame"]:
            note += (
                f"; page polled {r['polled']['frame']} frames (mean "
                f"{r['polled']['frame_bytes'] / r['polled']['frame'] / 1e3:.1f} kB), "
                f"{r['polled']['state']} states"
            )
        if r["view_frames_served"] is not None:
            note += f"; view served {r['view_frames_served']}, dropped {r['view_drops']} of its own"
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
            "wake": r["wake"],
            "per_run": [_per_run(x) for x in parts[name]],
        }
        if name.startswith("control"):
            continue  # the control's rows are the effects below; its numbers in details
        budget = f"<= {_BUDGET_MS:g}"
        rows += [
            {"metric": f"loop CPU per frame p50, {label}", "value": float(u50), "unit": "ms",
             "target": "", "ok": None, "note": f"p99 {u99:.2f} ms, whole frame: median of "
             f"the runs' p50 {r['cpu_frame'][0]:.2f} ms, worst run's p99 "
             f"{r['cpu_frame'][1]:.2f} ms; outcomes {', '.join(r['outcomes'])}; {note}"},
            {"metric": f"loop latency p99, {label}", "value": p99, "unit": "ms",
             "target": budget, "ok": p99 <= _BUDGET_MS, "note": note},
            {"metric": f"dropped frames, {label}", "value": r["dropped"], "unit": "frames",
             "target": "0", "ok": r["dropped"] == 0, "note": note},
        ]  # fmt: skip
    comparisons = (
        ("without", "with view", "view − no view"),
        ("without", "control, other process", "control in another process − no view"),
        ("control, other process", "control, in process", "control in process − in another"),
        ("control, in process", "with view", "view − control in process"),
    )
    for base, other, what in comparisons:
        rows += _effects(parts[base], parts[other], what, (base, other))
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
            "target": f"<= {_BUDGET_MS:g}",
            "ok": bool(p99 <= _BUDGET_MS),
            "note": "includes the firmware's ACK: link round trip (latency − compute) p50 "
            f"{np.percentile(lat - comp, 50):.2f} / p99 {np.percentile(lat - comp, 99):.2f} ms; "
            f"CPU time stolen by the hypervisor during the run {steal_text(r['steal_pct'])}; "
            f"{wake_text(r['wake'])}",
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
            "target": f"<= {_BUDGET_MS:g}",
            "ok": bool(c99 <= _BUDGET_MS),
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
    with WakeProbe() as idle:
        time.sleep(3.0 if quick else 10.0)
    summary.insert(0, {
        "metric": "host wake-up lateness p99, machine idle", "value": idle.record["p99_ms"],
        "unit": "ms", "target": "", "ok": None,
        "note": f"between the main run and the view runs, nothing of ours running: "
                f"{wake_text(idle.record)}",
    })  # fmt: skip
    summary.insert(1, {
        "metric": "host wake-up lateness p99, during the main run", "value": r["wake"]["p99_ms"],
        "unit": "ms", "target": "", "ok": None, "note": wake_text(r["wake"]),
    })  # fmt: skip
    view_rows, view = _view_rows(3.0 if quick else 6.0, 4 if quick else 24)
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
        "wake_idle": idle.record,
        "wake": r["wake"],
        "view": view,
    }
