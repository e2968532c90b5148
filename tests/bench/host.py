"""What the host did while a benchmark ran: CPU time stolen by the hypervisor, load.

This project's machines are virtual (2 vCPUs): other guests take CPU time from them
(*steal*, ``/proc/stat``'s 8th field) in bursts, and the same code's timings move by
tens of percent between runs and several times between machines. Each section of
``BENCH.md`` therefore carries the share of the machine's CPU time that was stolen and
the load average while it ran, so a number can be read against its conditions (and
against the reference library timed in the same run).

Steal is an average; what a real-time loop feels is its tail. :class:`WakeProbe`
measures that tail directly, the way ``cyclictest`` does: another process waits a fixed
period again and again and records how late each wake-up comes (the time a runnable
thread waited for a CPU, in the guest's scheduler and the hypervisor's, plus the
timer's slack). A loop that blocks between the steps of a frame meets the same
lateness at each wake-up, if its wake-ups fare like the probe's.
"""

from __future__ import annotations

import contextlib
import json
import os
import selectors
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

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


_PROBE = """
import json, select, sys, time
period, late = float(sys.argv[1]), []
print("ready", flush=True)
while True:  # until stdin ends: the parent closed it, or died
    t0 = time.perf_counter()
    if select.select([sys.stdin], [], [], period)[0]:
        break
    late.append(time.perf_counter() - t0 - period)
print(json.dumps(late), flush=True)
"""


def read_line(proc: subprocess.Popen[str], timeout_s: float, what: str) -> str:
    """The next line a child process prints on its stdout (a text pipe), stripped.

    For a line the child prints first (``ready``, a port): read it once, before any
    ``communicate``, which reads the pipe itself and would miss what this buffered.

    Parameters
    ----------
    proc : subprocess.Popen
        Started with ``stdout=subprocess.PIPE, text=True``.
    timeout_s : float
        Longest wait, s.
    what : str
        The child's name for the error message.

    Returns
    -------
    str
        The line without its end.

    Raises
    ------
    RuntimeError
        If no line comes within ``timeout_s``, or the child ends without printing one
        (its exit code in the message).
    """
    assert proc.stdout is not None
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        ready = sel.select(timeout_s)
    line = proc.stdout.readline() if ready else ""
    if not line:
        if ready:  # its output ended: it is exiting
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=1.0)
        code = proc.poll()
        why = (
            f"it exited with code {code}"
            if code is not None
            else ("it closed its output" if ready else f"nothing in {timeout_s:g} s")
        )
        raise RuntimeError(f"{what} printed no line: {why}")
    return line.strip()


def end_process(proc: subprocess.Popen[str], timeout_s: float) -> str:
    """Close a child's stdin (where it has a pipe), wait for it to end, killed after
    ``timeout_s`` s, and return what it printed since (empty when it had to be killed).

    Parameters
    ----------
    proc : subprocess.Popen
        Started with ``stdout=subprocess.PIPE, text=True``.
    timeout_s : float
        Longest wait before the kill, s (0: kill at once).

    Returns
    -------
    str
        Its remaining standard output.
    """
    try:
        if timeout_s <= 0:
            raise subprocess.TimeoutExpired(proc.args, timeout_s)
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        return ""
    return out or ""


class WakeProbe:
    """Wake-up lateness of a waiting process while a block runs (``cyclictest``-style).

    A separate Python process (so it shares no interpreter lock with the block) waits
    ``period_s`` in a loop (``select`` on its stdin, which also tells it to stop) and
    records, for every wake-up, how much later than asked it came back. At the default
    10 ms it wakes 100 times a second, itself a load on the machine, if a small one.
    It stops when the block ends, or when the parent dies (its stdin then ends).

    Parameters
    ----------
    period_s : float, optional
        Wait asked for per wake-up, s, in (0, 1].

    Attributes
    ----------
    late_s : ndarray, shape (n,)
        After the block: each wake-up's lateness, s.
    record : dict
        After the block: :func:`wake_summary` of ``late_s``.

    Raises
    ------
    ValueError
        If ``period_s`` is outside (0, 1] s.
    RuntimeError
        On entering, if the probe process does not start within 30 s.
    """

    def __init__(self, period_s: float = 0.01) -> None:
        if not 0.0 < period_s <= 1.0:
            raise ValueError(f"period_s must be in (0, 1] s, got {period_s!r}")
        self.period_s = float(period_s)
        self.late_s = np.empty(0)
        self.record: dict = wake_summary(self.late_s, self.period_s)
        self._proc: subprocess.Popen | None = None

    def __enter__(self) -> WakeProbe:
        self._proc = subprocess.Popen(
            [sys.executable, "-c", _PROBE, repr(self.period_s)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            read_line(self._proc, 30.0, "the wake-up probe")  # "ready": up and waiting
        except RuntimeError:
            end_process(self._proc, 0.0)
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        if self._proc is None:
            return
        out = end_process(self._proc, 10 + 2 * self.period_s)  # closing stdin stops it
        with contextlib.suppress(json.JSONDecodeError):
            self.late_s = np.asarray(json.loads(out.splitlines()[-1] if out else "[]"), float)
        self._proc = None
        self.record = wake_summary(self.late_s, self.period_s)


def wake_summary(late_s: np.ndarray, period_s: float) -> dict:
    """Percentiles of wake-up latenesses, in ms.

    Parameters
    ----------
    late_s : ndarray, shape (n,)
        Each wake-up's lateness, s.
    period_s : float
        The wait asked for, s.

    Returns
    -------
    dict
        ``n``, ``period_ms``, and ``p50_ms``, ``p99_ms``, ``max_ms`` (None for n = 0).
    """
    late = np.asarray(late_s, dtype=float)
    rec: dict = {"n": int(late.size), "period_ms": 1e3 * period_s}
    if late.size:
        p50, p99 = np.percentile(late, [50, 99]) * 1e3
        rec.update(p50_ms=float(p50), p99_ms=float(p99), max_ms=float(late.max() * 1e3))
    else:
        rec.update(p50_ms=None, p99_ms=None, max_ms=None)
    return rec


def wake_text(record: dict | None) -> str:
    """A :func:`wake_summary` record as ``BENCH.md`` prints it (``record``: None or n = 0
    gives "wake-up lateness not measured")."""
    if not record or not record.get("n"):
        return "wake-up lateness not measured"
    return (
        f"a {record['period_ms']:g} ms wait in another process woke late by p50 "
        f"{record['p50_ms']:.2f} / p99 {record['p99_ms']:.2f} / max {record['max_ms']:.1f} ms "
        f"({record['n']} wake-ups)"
    )
