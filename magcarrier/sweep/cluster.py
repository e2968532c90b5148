"""The dask.distributed client of the project's parallel runs (sweeps, the calibration study).

One place decides what ``scheduler`` means: ``None`` starts a
``dask.distributed.LocalCluster`` of ``n_workers`` single-threaded processes (default:
the machine's cores) and closes it afterwards; an address (``tcp://host:8786``)
connects to that running scheduler. ``"serial"`` (run in the caller's process, no
dask) is handled by the callers, which then never call :func:`dask_client`.

A local cluster has at most :func:`max_workers` workers (:data:`MAX_WORKERS_PER_CPU` per
CPU): each is a process with its own interpreter, numba cache and semaphores, and far
more of them than cores only queue for the CPUs (a thousand of them did not start at all
and left their semaphores behind). :func:`check_workers` refuses more before any starts.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from magcarrier.validation import ParameterError

__all__ = ["MAX_WORKERS_PER_CPU", "SERIAL", "check_workers", "dask_client", "max_workers"]

SERIAL = "serial"
"""The ``scheduler`` value that means: in this process, no dask."""

MAX_WORKERS_PER_CPU = 4
"""Most local-cluster workers per CPU of the machine (see the module docstring)."""


def max_workers() -> int:
    """Most workers of a local cluster on this machine: :data:`MAX_WORKERS_PER_CPU` × CPUs."""
    return MAX_WORKERS_PER_CPU * (os.cpu_count() or 1)


def check_workers(name: str, n: Any) -> int:
    """Return ``n`` as int; raise unless an integer in ``[1, max_workers()]``.

    Parameters
    ----------
    name : str
        The parameter as the caller spells it (``"--workers"``, ``"n_workers"``).
    n : int
        Requested local-cluster workers.

    Raises
    ------
    ParameterError
        Stating the bound and the CPU count it comes from.

    Examples
    --------
    >>> check_workers("--workers", 1)
    1
    """
    if isinstance(n, bool) or not isinstance(n, int):
        raise ParameterError(name, n, "an integer")
    top = max_workers()
    if not 1 <= n <= top:
        raise ParameterError(
            name,
            n,
            f"in [1, {top}] ({MAX_WORKERS_PER_CPU} per CPU, {os.cpu_count() or 1} CPUs here)",
        )
    return n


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
        n = check_workers("n_workers", n_workers) if n_workers is not None else os.cpu_count() or 1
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
