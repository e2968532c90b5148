"""Many gain configurations simulated in shared batches.

A study that compares gain sets (PID against A-NPID, a sweep of ``γ`` or ``k_i``) runs
each on the same references and noise. :func:`run_configs` groups the configurations so
that the simulator runs as few batches as it can: configurations of one controller kind
that differ only in :data:`BATCHABLE` parameters share one batch (those parameters become
arrays of one value per run, with common random numbers), and identical configurations
run once.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from magcarrier.control.disturbances import Disturbances, Sampling
from magcarrier.control.gains import controller_from_gains
from magcarrier.control.simulator import SimResult, System, simulate

__all__ = ["BATCHABLE", "run_configs"]

BATCHABLE = frozenset(
    ("kp", "ki", "kd", "tm", "gamma1", "gamma2", "gamma3", "w1", "w2", "w3", "v1", "v2", "v3")
)
"""Controller parameters that may differ between the runs of one batch (the controllers
take them as arrays of one value per run); any other parameter splits the batch."""


def run_configs(
    configs: dict[tuple[str, str], dict[str, Any]],
    trajs: list[Any],
    system: System,
    sampling: Sampling | None,
    dist: Disturbances,
    seeds: list[int],
    settle_time: float,
) -> dict[tuple[str, str], SimResult]:
    """Simulate every ``(gain set, kind) → loop-unit gains`` on ``trajs`` (run ``j`` with
    noise seed ``seeds[j]``).

    Configurations of one controller kind whose non-batchable parameters agree run as
    one batch (gain arrays of shape (configs·speeds,), common random numbers), and
    identical configurations run once; each result is the configuration's own batch
    over ``trajs``.

    Parameters
    ----------
    configs : dict of (str, str) to dict
        ``(name, kind) → gains``: ``kind`` a controller kind of
        :func:`~magcarrier.control.gains.controller_from_gains` (``"pid"``, ``"anpid"`` …),
        ``gains`` its parameters in loop units.
    trajs : list of Trajectory
        The references, one run each.
    system : System
        The simulated system.
    sampling : Sampling or None
        Camera rate and latency (None: the simulator's default).
    dist : Disturbances
        The disturbances of every run.
    seeds : list of int
        Noise seed of each run of ``trajs`` (the same in every configuration).
    settle_time : float
        Time held at the goal after the reference ends, s.

    Returns
    -------
    dict of (str, str) to SimResult
        Per configuration, in the order of ``configs``, its batch of ``len(trajs)`` runs
        (identical configurations share one object).
    """
    groups: dict[tuple, list[tuple[str, str]]] = {}
    unique: dict[tuple, tuple[str, str]] = {}
    alias: dict[tuple[str, str], tuple[str, str]] = {}
    for name, g in configs.items():
        # keyed by repr: a gain may be a list or an array (unhashable); equal reprs, equal runs
        full = (name[1], tuple(sorted((k, repr(v)) for k, v in g.items())))
        if full in unique:
            alias[name] = unique[full]
            continue
        unique[full] = alias[name] = name
        fixed = tuple(sorted((k, repr(v)) for k, v in g.items() if k not in BATCHABLE))
        groups.setdefault((name[1], fixed, tuple(sorted(g))), []).append(name)
    n = len(trajs)
    out: dict[tuple[str, str], SimResult] = {}
    for (kind, _, keys), names in groups.items():
        gains = {
            k: (
                np.repeat([float(configs[nm][k]) for nm in names], n)
                if k in BATCHABLE and len(names) > 1
                else configs[names[0]][k]
            )
            for k in keys
        }
        ctrl = controller_from_gains(kind, gains, system)
        res = simulate(
            trajs * len(names),
            ctrl,
            system,
            sampling=sampling,
            disturbances=dist,
            seed=seeds * len(names),
            settle_time=settle_time,
        )
        for i, nm in enumerate(names):
            out[nm] = res.take(slice(i * n, (i + 1) * n)) if len(names) > 1 else res
    return {name: out[alias[name]] for name in configs}
