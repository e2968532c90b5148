"""Metrics of a recorded run: ISE per axis, steady-state error, deviation, timing.

Uses :mod:`magcarrier.control.metrics` (the simulator's definitions) on the dataset's
frames. Positions are the tracker's estimates (what a real rig knows); on the
simulated rig the same metrics of the true positions are given beside them
(keys ending in ``_truth``). The ISE is the rectangle rule on the frame ticks
(``metrics.ise``): dropped frames are rare and are simply missing from the sum.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from magcarrier.rig.dataset import RigDataset
from magcarrier.rig.loop import latency_summary

__all__ = ["dataset_scene", "run_metrics"]


def dataset_scene(ds: RigDataset) -> Any:
    """The scene recorded in the run's metadata (``None`` if absent or unreadable)."""
    from magcarrier.planning.scene import Scene

    d = ds.meta.get("scene")
    if not isinstance(d, dict):
        return None
    try:
        return Scene.from_dict(d)
    except (ValueError, KeyError, TypeError):
        return None


def run_metrics(
    ds: RigDataset, scene: Any = None, *, window: float = 1.0, start_s: float = 3.0
) -> dict[str, Any]:
    """Metrics of one run in edge units (mm²·s, µm, ms).

    Parameters
    ----------
    ds : RigDataset
        The run (:func:`magcarrier.rig.dataset.load`).
    scene : magcarrier.planning.scene.Scene, optional
        For the collision check; default the one in the metadata.
    window : float
        Steady-state window at the end of the run, s.
    start_s : float
        Length of the start transient, s: ``ise_start_share`` is the part of
        the ISE (both axes) accumulated before it, ``rms_error_um_after_start``
        the RMS tracking error after it.

    Returns
    -------
    dict
        ``ise_x_mm2s``, ``ise_y_mm2s``, ``sse_um``, ``max_dev_um``,
        ``duration_s``, ``collided`` (None without a scene), the same with
        ``_truth`` from the true positions when recorded, and the timing
        ``latency_p50_ms``, ``latency_p99_ms``, ``dropped_frames``, ``frames``.
    """
    from magcarrier.control.metrics import (
        M2_TO_MM2,
        M_TO_UM,
        collisions,
        ise,
        max_deviation,
        steady_state_error,
    )

    if ds.n_rows < 2:
        raise ValueError(f"dataset {ds.path.name} has {ds.n_rows} rows: too few for metrics")
    scene = scene if scene is not None else dataset_scene(ds)
    t = ds["t_s"]
    ref = ds.xy("ref")
    goal = ref[-1:]
    out: dict[str, Any] = {"frames": ds.n_rows, "duration_s": float(t[-1] - t[0])}
    series = {"": ds.xy("est")}
    if np.all(np.isfinite(ds["truth_x_m"])):
        series["_truth"] = ds.xy("truth")
    for suffix, pos in series.items():
        ok = np.all(np.isfinite(pos), axis=1)
        tt, rr, pp = t[ok], ref[ok][:, None], pos[ok][:, None]
        e = ise(tt, rr, pp)[0] * M2_TO_MM2
        out[f"ise_x_mm2s{suffix}"] = float(e[0])
        out[f"ise_y_mm2s{suffix}"] = float(e[1])
        out[f"sse_um{suffix}"] = float(
            steady_state_error(tt, pp, goal, np.array([tt[-1]]), window)[0] * M_TO_UM
        )
        out[f"max_dev_um{suffix}"] = float(max_deviation(tt, rr, pp)[0] * M_TO_UM)
        out[f"collided{suffix}"] = None if scene is None else bool(collisions(scene, pp)[0])
        e2 = np.sum((rr[:, 0] - pp[:, 0]) ** 2, axis=-1)
        late = tt - tt[0] >= start_s
        total = float(np.sum(e2))
        out[f"ise_start_share{suffix}"] = float(np.sum(e2[~late]) / total) if total > 0 else 0.0
        out[f"rms_error_um_after_start{suffix}"] = (
            float(np.sqrt(np.mean(e2[late])) * M_TO_UM) if np.any(late) else float("nan")
        )
    timing = latency_summary(ds["latency_s"], ds["period_s"])
    if timing["latency_p50_s"] is not None:
        out.update(
            latency_p50_ms=timing["latency_p50_s"] * 1e3,
            latency_p99_ms=timing["latency_p99_s"] * 1e3,
        )
    drops = ds["dropped_frames"][np.isfinite(ds["dropped_frames"])]
    out["dropped_frames"] = int(drops.max()) if drops.size else 0
    out["outcome"] = ds.outcome
    return out
