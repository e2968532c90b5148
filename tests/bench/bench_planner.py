"""Planner benchmark: paper-scene planning time; success and time over random scenes.

* Planning time on the paper scene (median of repeated runs; target <= 5 ms).
* 200 seeded random solvable scenes (:func:`magcarrier.planning.scene.random_scene`: a
  channel with 1–5 clots): success rate and p50/p95 planning time for plain APF
  (``escape="none"``) and with escapes (default, target >= 99 % reached); the same
  with a wide influence radius (Q* = 200 µm), where plain APF stalls more often.
* Path quality against a reference: the shortest collision-free path on a 10 µm
  grid (``scipy.sparse.csgraph.dijkstra``, 8-connected, cells with clearance below
  the particle radius removed) — ratio of our path length to it, and of times.
* Scale: a seeded field of 10,000 clots (5 µm, uniform over 9 × 9 mm of the reservoir):
  ``plan()`` with its defaults (target <= 2 s wall, its own wall-time budget, not cut by
  that budget; and <= 2 s CPU), then without a wall-time budget against the dense sums
  over every clot (the planner before the KD-tree index, ``apf.TREE_MIN_OBSTACLES``
  raised; full mode only, it takes tens of seconds): CPU-time ratio and whether the two
  paths are the same bits.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import replace

import numpy as np

from magcarrier.planning import apf
from magcarrier.planning.apf import APFParams, PlannerWarning, plan
from magcarrier.planning.scene import Obstacle, Scene, random_scene, scene_path


def clot_field(n: int = 10_000, seed: int = 1) -> Scene:
    """``n`` seeded clots of 5 µm radius uniform over ±4.5 mm; corner to corner (±4.9 mm)."""
    rng = np.random.default_rng(seed)
    obs = tuple(Obstacle(p, 5e-6) for p in rng.uniform(-4.5e-3, 4.5e-3, (n, 2)))
    return Scene(f"clots-{n}", (-4.9e-3, -4.9e-3), (4.9e-3, 4.9e-3), obstacles=obs)


def _scale(quick: bool) -> tuple[list[dict], dict]:
    """The 10,000-clot plan with the index (and, in full mode, the dense reference)."""
    scene = clot_field()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlannerWarning)
        c0 = time.process_time()
        res = plan(scene)
        cpu = time.process_time() - c0
        ref = ours = None
        if not quick:  # both without a wall-time budget, so that the load cannot cut either
            free = replace(APFParams(), max_wall_time_s=600.0)
            c0 = time.process_time()
            ours = plan(scene, free)
            ours_cpu = time.process_time() - c0
            keep = apf.TREE_MIN_OBSTACLES
            apf.TREE_MIN_OBSTACLES = 10**9  # every clot in every sum: the planner before
            try:
                c0 = time.process_time()
                ref = plan(scene, free)
                ref_cpu = time.process_time() - c0
            finally:
                apf.TREE_MIN_OBSTACLES = keep
    cut = "wall-time budget" in res.message
    note = (
        f"{len(scene.obstacles)} clots, default parameters; status {res.status} "
        f"({res.message}), {res.iterations} iterations, {len(res.escapes)} escapes "
        "(shared 2-core machine: wall time includes waiting)"
    )
    rows = [
        {
            "metric": "10,000-clot scene planning time",
            "value": res.wall_time_s,
            "unit": "s",
            "target": "<= 2, not cut by the budget",
            "ok": res.wall_time_s <= 2.0 and not cut,
            "note": note,
        },
        {
            "metric": "10,000-clot scene planning CPU time",
            "value": cpu,
            "unit": "s",
            "target": "<= 2",
            "ok": cpu <= 2.0,
            "note": "process CPU time of the plan above (less sensitive to other jobs)",
        },
    ]
    if ref is not None:
        same = ref.path.shape == ours.path.shape and bool(np.array_equal(ref.path, ours.path))
        rows.append(
            {
                "metric": "10,000-clot scene: KD-tree / dense sums CPU time",
                "value": ours_cpu / ref_cpu,
                "unit": "ratio",
                "target": "",
                "ok": None,
                "note": f"no wall-time budget: ours {ours_cpu:.2f} s CPU ({ours.wall_time_s:.2f} s "
                f"wall), {ours.iterations} iterations, status {ours.status}; dense sums over "
                f"every clot {ref_cpu:.2f} s CPU ({ref.wall_time_s:.2f} s wall), "
                f"{ref.iterations} iterations, status {ref.status}; paths "
                f"{'the same bits' if same else 'DIFFER'}",
            }
        )
    raw = {
        "wall_s": res.wall_time_s,
        "cpu_s": cpu,
        "status": res.status,
        "iterations": res.iterations,
        "unbudgeted_cpu_s": None if ours is None else ours_cpu,
        "dense_cpu_s": None if ref is None else ref_cpu,
        "dense_wall_s": None if ref is None else ref.wall_time_s,
    }
    return rows, raw


def _grid_shortest(scene: Scene, h: float = 10e-6) -> tuple[float, float]:
    """Length (m) of the grid shortest path start→goal and its computing time (s)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    t0 = time.perf_counter()
    g = np.arange(-1.5e-3, 1.5e-3 + h / 2, h)
    x, y = np.meshgrid(g, g, indexing="ij")
    pts = np.stack([x, y], axis=-1)
    free = (scene.clearance(pts) >= scene.particle_radius) & scene.inside_channel(pts)
    n = g.size
    idx = np.arange(n * n).reshape(n, n)
    rows, cols, w = [], [], []
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a = idx[: n - di, max(0, -dj) : n - max(0, dj)]
        b = idx[di:, max(0, dj) : n + min(0, dj)]
        ok = free.ravel()[a.ravel()] & free.ravel()[b.ravel()]
        rows.append(a.ravel()[ok])
        cols.append(b.ravel()[ok])
        w.append(np.full(ok.sum(), h * np.hypot(di, dj)))
    m = coo_matrix(
        (np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(n * n, n * n)
    )
    near = lambda p: idx[np.argmin(np.abs(g - p[0])), np.argmin(np.abs(g - p[1]))]  # noqa: E731
    d = dijkstra(m.tocsr(), directed=False, indices=near(scene.start))
    return float(d[near(scene.goal)]), time.perf_counter() - t0


def _random_set(n: int, params: APFParams) -> dict:
    reached, times = 0, []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlannerWarning)
        for seed in range(n):
            r = plan(random_scene(seed), params)
            reached += r.reached
            times.append(r.wall_time_s)
    t = np.array(times)
    return {
        "rate": reached / n,
        "p50_ms": float(np.percentile(t, 50) * 1e3),
        "p95_ms": float(np.percentile(t, 95) * 1e3),
    }


def run(quick: bool) -> dict:
    """Run the planner benchmark; return the summary rows and raw numbers."""
    paper = Scene.load(scene_path("paper"))
    params = APFParams()
    plan(paper, params)  # warm-up
    # the plans in blocks 0.5 s apart, so that a burst of the host's noise (other guests
    # on the VM's CPUs, tenths of a second long) covers a part of the sample, not all of
    # it; the row's value is the median of all plans, the note gives the blocks' medians
    blocks, per_block = (2, 5) if quick else (5, 20)
    reps = blocks * per_block
    times, cpu = [], []
    for b in range(blocks):
        if b:
            time.sleep(0.5)
        for _ in range(per_block):
            c0 = time.process_time()
            times.append(plan(paper, params).wall_time_s)
            cpu.append(time.process_time() - c0)
    block_med = np.median(np.reshape(times, (blocks, per_block)), axis=1) * 1e3
    res = plan(paper, params)
    t_paper = float(np.median(times))
    n = 30 if quick else 200
    sets = {}
    for label, base in (("default", params), ("wide Q*", replace(params, q_star=200e-6, eta=1e-9))):
        sets[label] = {
            "plain": _random_set(n, replace(base, escape="none")),
            "escapes": _random_set(n, base),
        }
    ref_len, ref_time = _grid_shortest(paper)
    scale_rows, scale_raw = _scale(quick)
    summary = [
        {
            "metric": "paper scene planning time (median)",
            "value": t_paper * 1e3,
            "unit": "ms",
            "target": "<= 5",
            "ok": t_paper <= 5e-3,
            "note": f"{reps} runs in {blocks} blocks 0.5 s apart (block medians "
            f"{block_med.min():.2f}-{block_med.max():.2f} ms), {res.iterations} iterations, "
            f"status {res.status}; fastest {min(times) * 1e3:.2f} ms (shared 2-core machine: "
            "wall time includes waiting)",
        },
        {
            "metric": "paper scene planning CPU time (median)",
            "value": float(np.median(cpu)) * 1e3,
            "unit": "ms",
            "target": "<= 5",
            "ok": float(np.median(cpu)) <= 5e-3,
            "note": "process CPU time per plan (less sensitive to other jobs on the machine)",
        },
        {
            "metric": "paper scene path length / grid shortest path",
            "value": res.length / ref_len,
            "unit": "",
            "target": "",
            "ok": None,
            "note": "reference: scipy dijkstra on a 10 µm 8-connected grid (its paths are up to 8 % "
            f"longer than the true shortest path, so < 1 is possible), {ref_len * 1e3:.3f} mm "
            f"in {ref_time * 1e3:.0f} ms (time ratio ours/ref {t_paper / ref_time:.3g})",
        },
    ]
    for label, d in sets.items():
        for kind in ("plain", "escapes"):
            s = d[kind]
            ok = s["rate"] >= 0.99 if kind == "escapes" else None
            summary.append(
                {
                    "metric": f"random scenes ({label}), {kind} APF: reached",
                    "value": 100 * s["rate"],
                    "unit": "%",
                    "target": ">= 99" if kind == "escapes" else "reported",
                    "ok": ok,
                    "note": f"{n} seeded scenes; p50 {s['p50_ms']:.2f} ms, p95 {s['p95_ms']:.2f} ms",
                }
            )
    summary += scale_rows
    return {
        "summary": summary,
        "scale_10k": scale_raw,
        "paper_times_s": times,
        "paper_cpu_s": cpu,
        "random": sets,
        "grid_reference": {"length_m": ref_len, "time_s": ref_time},
    }
