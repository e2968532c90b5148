"""Sharing the machine's cores between processes that each keep thread pools.

numpy's OpenBLAS and numba's parallel kernels each start one thread per core. Several
processes at once (notebooks run two at a time, pytest-xdist workers) then run more busy
threads than there are cores, and the pools' waiting threads spin: on two cores with two
test processes, 310 tests of the simulation, calibration and vision suites took 113-118
CPU-s with the default pools and 95-98 CPU-s with one thread each. :func:`share_cores` gives each
of ``processes`` processes its share of the cores, through the variables the libraries read
when they load (so it is set before a process starts, in the environment it inherits).
dask.distributed does the same for the worker processes of a sweep (its configuration's
``distributed.nanny.pre-spawn-environ`` sets ``OPENBLAS_NUM_THREADS=1``).
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

from magcarrier.validation import require_int

__all__ = ["THREAD_POOL_VARIABLES", "share_cores", "threads_each", "usable_cores"]

THREAD_POOL_VARIABLES = ("OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")
"""Environment variables that size the thread pools of OpenBLAS (numpy, scipy) and of
numba's parallel kernels, read once when each library loads."""


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity where the OS has one), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # no affinity on this OS
        return max(1, os.cpu_count() or 1)


def threads_each(processes: int) -> int:
    """Threads per pool when ``processes`` processes share :func:`usable_cores` cores.

    Parameters
    ----------
    processes : int
        Processes running at once, ≥ 1.

    Returns
    -------
    int
        ``usable_cores() // processes``, at least 1.

    Raises
    ------
    ParameterError
        ``processes`` is not an integer ≥ 1.
    """
    n = require_int("processes", processes, minimum=1)
    return max(1, usable_cores() // n)


def share_cores(processes: int, environ: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """Size the thread pools of processes started from ``environ`` to their share of cores.

    Each of :data:`THREAD_POOL_VARIABLES` not already in ``environ`` is set to
    :func:`threads_each` ``(processes)``; a value the caller set is kept.

    Parameters
    ----------
    processes : int
        Processes that will run at once, ≥ 1.
    environ : mutable mapping, optional
        The environment to change (default ``os.environ``, which processes started later
        inherit).

    Returns
    -------
    dict
        The variables this call set, and their values.

    Raises
    ------
    ParameterError
        ``processes`` is not an integer ≥ 1.
    """
    env = os.environ if environ is None else environ
    value = str(threads_each(processes))
    added = {name: value for name in THREAD_POOL_VARIABLES if name not in env}
    env.update(added)
    return added
