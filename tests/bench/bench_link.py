"""Command round-trip latency of the serial link on the simulated board, vs the wire floor.

The floor is the time the bytes of one command and its reply spend on the wire at the
protocol's baud rate (10 bits per byte). Target: p99 < 5 ms, so a 30 frames/s loop spends under
15 % of its 33 ms budget on the link.
"""

from __future__ import annotations

import os
import time

import numpy as np

from magcarrier.rig.boards.simboard import SimBoard
from magcarrier.rig.link.protocol import SPEC, encode

TARGET_P99_S = 5e-3


def _wire_s(command: bytes, reply: bytes) -> float:
    return (len(command) + len(reply)) * 10 / SPEC.protocol["baud"]


def run(quick: bool) -> dict:
    """Measure PING, SET and STATUS round trips; return the summary rows."""
    n = 200 if quick else 2000
    rows, raw = [], {}
    with SimBoard() as board, board.open_link(timeout=0.2) as link:
        link.config(watchdog_timeout_s=1.0)
        cases = {
            "PING": (lambda: link.request("PING"), encode("PING", 1), encode("ACK", 1, command=1)),
            "SET": (
                lambda: link.set_duties([0.1, 0.2, 0.3, 0.4]),
                encode("SET", 1, duty=(1, 2, 3, 4)),
                encode("ACK", 1, command=2),
            ),
            "STATUS": (
                lambda: link.request("STATUS"),
                encode("STATUS", 1),
                encode(
                    "STATUS_REPLY",
                    1,
                    **{
                        f.name: (1,) * f.count if f.count > 1 else 1
                        for f in SPEC.messages["STATUS_REPLY"].fields
                    },
                ),
            ),
        }
        for name, (call, cmd, reply) in cases.items():
            for _ in range(20):  # warm up
                call()
            lat = np.empty(n)
            for i in range(n):
                t0 = time.perf_counter()
                call()
                lat[i] = time.perf_counter() - t0
            p50, p99 = np.percentile(lat, [50, 99])
            floor = _wire_s(cmd, reply)
            raw[name] = {"p50_s": p50, "p99_s": p99, "max_s": lat.max(), "floor_s": floor}
            rows += [
                {
                    "metric": f"{name} round trip p50",
                    "value": p50 * 1e3,
                    "unit": "ms",
                    "target": "",
                    "ok": None,
                    "note": f"{p50 / floor:.1f}x the wire floor {floor * 1e3:.2f} ms",
                },
                {
                    "metric": f"{name} round trip p99",
                    "value": p99 * 1e3,
                    "unit": "ms",
                    "target": f"< {TARGET_P99_S * 1e3:g}",
                    "ok": bool(p99 < TARGET_P99_S),
                    "note": f"max {lat.max() * 1e3:.2f} ms; {n} commands",
                },
            ]
        link.stop()
        stats = link.stats
        rows.append(
            {
                "metric": "retries / timeouts",
                "value": stats.retries + stats.timeouts,
                "unit": "",
                "target": "0",
                "ok": stats.retries + stats.timeouts == 0,
                "note": (
                    f"{stats.commands} commands; simulation slip {board.slip() * 1e3:.1f} ms; "
                    f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs"
                ),
            }
        )
    rows.append(
        {
            "metric": "link share of a 30 frames/s loop (SET p99)",
            "value": 100 * raw["SET"]["p99_s"] * 30,
            "unit": "%",
            "target": "< 15",
            "ok": bool(raw["SET"]["p99_s"] * 30 < 0.15),
            "note": f"baud {SPEC.protocol['baud']}, simavr paced to real time",
        }
    )
    return {"summary": rows, "latency": raw, "baud": SPEC.protocol["baud"]}
