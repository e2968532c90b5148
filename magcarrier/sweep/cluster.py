"""The dask.distributed client of the project's parallel runs (sweeps, the calibration study).

One place decides what ``scheduler`` means: ``None`` starts a
``dask.distributed.LocalCluster`` of ``n_workers`` single-threaded processes (default:
the machine's cores) and closes it afterwards; an address (``tcp://host:8786``)
connects to that running scheduler. ``"serial"`` (run in the caller's process, no
dask) is handled by the callers, which then never call :func:`dask_client`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["SERIAL", "dask_client"]

SERIAL = "serial"
"""The ``scheduler`` value that means: in this process, no dask."""


@contextmanager
def dask_client(scheduler: str | None = None, n_workers: int | None = None) -> Iterator[Any]:
    """A ``dask.distributed.Client`` for ``scheduler`` (module docstring), closed on exit.

    Parameters
    ----------
    scheduler : str, optional
        ``None``: a local cluster of ``n_workers`` processes; else a scheduler address.
    n_workers : int, optional
        Workers of the local cluster (default: ``os.cpu_count()``).

    Yields
    ------
    dask.distributed.Client
    """
    from dask.distributed import Client, LocalCluster

    cluster = None
    if scheduler is None:
        n = n_workers or os.cpu_count() or 1
        cluster = LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
