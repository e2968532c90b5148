"""What a recorded run says about itself, and its digest.

Read from a run's ``meta.json`` and table (:class:`~magcarrier.rig.run.dataset.RigDataset`):

* :func:`dataset_scene`, :func:`dataset_state`, :func:`run_group` — the recorded scene, the
  dataset's state, the run's name without its speed;
* :func:`paced_in_real_time` — whether the camera ran on its own clock or in lockstep;
* :func:`gain_provenance`, :func:`gains_provenance`, :func:`fitted_to_paper` — where the
  run's gains came from, how they were chosen, and what of them was fitted to the paper;
* :func:`run_metrics` — the per-run digest that ``magcarrier rig replay`` prints (edge
  units: mm²·s, µm, ms).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from magcarrier.control.gains import GAINS_DIR
from magcarrier.control.metrics import (
    M2_TO_MM2,
    M_TO_UM,
    collisions,
    ise,
    max_deviation,
    steady_state_error,
)
from magcarrier.resources import source_root
from magcarrier.rig.run.dataset import RigDataset
from magcarrier.rig.run.loop import latency_summary

__all__ = [
    "dataset_scene",
    "dataset_state",
    "fitted_to_paper",
    "gain_provenance",
    "gains_provenance",
    "paced_in_real_time",
    "run_group",
    "run_metrics",
]

_SPEED_SUFFIX = re.compile(r"-\d+(?:\.\d+)?um(?:-\d+)?$")

_FITTED_TO_PAPER = re.compile(r"\b(?:match|fit)\w*\b[^.;]*\bthe paper's\b", re.IGNORECASE)
"""A gain provenance that says the gains were chosen to match (or fitted to) a result of
the paper ("chosen to match the paper's Fig 13 closed-loop rate")."""

_GAIN_UNITS = {"A": ("A/m", "A/(m·s)", "A·s/m"), "N": ("N/m", "N/(m·s)", "N·s/m")}
"""Units of ``kp``, ``ki``, ``kd`` by the controller's output unit."""


def gain_provenance(path: str | Path) -> str | None:
    """The ``source`` a gain file records (how its gains were chosen), or None.

    Parameters
    ----------
    path : path
        A gain file (JSON); a relative one (as a run's ``meta.json`` records it,
        ``data/gains/<name>``) from the source checkout, else by its name in
        :data:`GAINS_DIR`.

    Returns
    -------
    str or None
        None when the file cannot be read or records no ``source``.
    """
    p = Path(path)
    root = source_root()
    cands = [p] if p.is_absolute() else [*([root / p] if root else []), GAINS_DIR / p.name]
    for cand in cands:
        try:
            d = json.loads(cand.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        src = d.get("source") if isinstance(d, dict) else None
        return str(src) if src else None
    return None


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


def dataset_state(ds: RigDataset) -> str:
    """``complete``, ``interrupted``, ``killed``, ``truncated`` or ``corrupt``.

    The loader's own ``state`` when it has one; otherwise from the metadata: a partial
    last line → truncated, a recorder that never closed → killed, an outcome other than
    reached / completed → interrupted.
    """
    state = getattr(ds, "state", None)
    if isinstance(state, str) and state:
        return state
    if ds.truncated:
        return "truncated"
    if not ds.complete:
        return "killed"
    if ds.outcome not in ("reached", "completed", "timeout"):
        return "interrupted"
    return "complete"


def paced_in_real_time(ds: RigDataset) -> bool:
    """Whether the run's camera handed frames out on its own clock, not when the loop asked.

    Parameters
    ----------
    ds : RigDataset
        A loaded run; its ``meta.json`` ``camera`` record is read.

    Returns
    -------
    bool
        ``camera.realtime`` where recorded (a simulated camera, and a replayed one since
        it records it); otherwise False for a replayed camera (its default is not paced)
        and True for anything else, no camera record included (a live camera records no
        ``realtime`` and is always paced). False means lockstep: each frame was made when
        the loop asked for it and the run went as fast as the machine allowed, so its
        latency column is the time to process a frame on a busy machine (the SET's round
        trip and the waits for a CPU included), not a real-time latency.
    """
    cam = ds.meta.get("camera") or {}
    if not isinstance(cam, dict):
        return True
    if "realtime" in cam:
        return bool(cam["realtime"])
    return cam.get("kind") != "replay"


def gains_provenance(meta: dict[str, Any]) -> tuple[str | None, str | None]:
    """Where a run's gains came from and how they were chosen, from its ``meta.json``.

    Returns
    -------
    (str or None, str or None)
        ``controller.gains_from`` (a gain file or a package default) and the provenance:
        ``controller.gains_choice`` when recorded, else the gain file's own ``source``
        (:func:`gain_provenance`).
    """
    ctrl = meta.get("controller") or {}
    src = ctrl.get("gains_from") if isinstance(ctrl, dict) else None
    how = ctrl.get("gains_choice") if isinstance(ctrl, dict) else None
    if not how and isinstance(src, str) and src.endswith(".json"):
        how = gain_provenance(src)
    return (str(src) if src else None), (str(how) if how else None)


def fitted_to_paper(meta: dict[str, Any]) -> str | None:
    """What was fitted to the paper to make a run, read from its gains' provenance.

    Parameters
    ----------
    meta : dict
        The run's ``meta.json``.

    Returns
    -------
    str or None
        The non-zero gains with their file and provenance (e.g. ``"kp = 2000 A/m
        (data/gains/rig_paperlike.json: chosen to match the paper's Fig 13 closed-loop
        rate …)"``) when the provenance (:func:`gains_provenance`) says the gains were
        chosen to match, or fitted to, a result of the paper; None otherwise.
    """
    src, how = gains_provenance(meta)
    if not how or not _FITTED_TO_PAPER.search(how):
        return None
    ctrl = meta.get("controller") or {}
    params = ctrl.get("params") or {}
    units = _GAIN_UNITS.get(str(ctrl.get("output_unit", "A")), ("", "", ""))
    names = [
        f"{g} = {params[g]:g} {u}".rstrip()
        for g, u in zip(("kp", "ki", "kd"), units, strict=True)
        if isinstance(params.get(g), int | float) and params[g]
    ]
    return f"{', '.join(names) or 'the gains'} ({src}: {how})"


def run_group(ds: RigDataset) -> str:
    """Run name without its speed suffix (``paper-anpid-58um`` → ``paper-anpid``)."""
    name = str(ds.meta.get("name") or ds.path.name)
    return _SPEED_SUFFIX.sub("", name)


def run_metrics(
    ds: RigDataset, scene: Any = None, *, window: float = 1.0, start_s: float = 3.0
) -> dict[str, Any]:
    """Metrics of one run in edge units (mm²·s, µm, ms).

    Parameters
    ----------
    ds : RigDataset
        The run (:func:`magcarrier.rig.run.dataset.load`).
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
        ``latency_p50_ms``, ``latency_p99_ms``, ``dropped_frames``, ``frames``, and
        ``paced_in_real_time`` (:func:`paced_in_real_time`: False for a lockstep run,
        whose latency is a processing time).
    """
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
    out["paced_in_real_time"] = paced_in_real_time(ds)
    out["outcome"] = ds.outcome
    return out
