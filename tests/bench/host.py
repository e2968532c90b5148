"""What the host did while a benchmark ran: CPU time stolen by the hypervisor, load.

This project's machines are virtual (2 vCPUs): other guests take CPU time from them
(*steal*, ``/proc/stat``'s 8th field) in bursts, and the same code's timings move by
tens of percent between runs and several times between machines. Each section of
``BENCH.md`` therefore carries the share of the machine's CPU time that was stolen and
the load average while it ran, so a number can be read against its conditions (and
against the reference library timed in the same run).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

_STAT = Path("/proc/stat")


def cpu_times() -> tuple[int, int] | None:
    """``(steal, total)`` jiffies of all CPUs since boot, or None where unavailable."""
    try:
        fields = _STAT.read_text().splitlines()[0].split()[1:]
    except (OSError, IndexError):
        return None
    v = [int(x) for x in fields[:8]]
    return (v[7] if len(v) > 7 else 0), sum(v)


class HostWatch:
    """Measure the host's conditions over a block (``with HostWatch() as w: ...``).

    Attributes
    ----------
    record : dict
        After the block: ``steal_pct`` (share of all CPUs' time stolen, %, or None),
        ``load_1min_start`` and ``load_1min_end``, and ``started`` (UTC, ISO 8601).
    """

    def __enter__(self) -> HostWatch:
        self._t0 = cpu_times()
        self.record = {
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "load_1min_start": os.getloadavg()[0],
        }
        return self

    def __exit__(self, *exc: object) -> None:
        t1 = cpu_times()
        steal = None
        if self._t0 is not None and t1 is not None and t1[1] > self._t0[1]:
            steal = 100.0 * (t1[0] - self._t0[0]) / (t1[1] - self._t0[1])
        self.record.update(steal_pct=steal, load_1min_end=os.getloadavg()[0])


def steal_text(steal_pct: float | None) -> str:
    """A steal share as ``BENCH.md`` prints it (``"n/a"`` where unknown)."""
    return "n/a" if steal_pct is None else f"{steal_pct:.1f} %"


def describe(record: dict | None) -> str:
    """One line for ``BENCH.md`` from a :class:`HostWatch` record."""
    if not record:
        return "host conditions not recorded"
    s = steal_text(record.get("steal_pct"))
    return (
        f"started {record.get('started', '?')}; CPU time stolen by the hypervisor {s}; "
        f"load average {record.get('load_1min_start', float('nan')):.2f} → "
        f"{record.get('load_1min_end', float('nan')):.2f}"
    )
