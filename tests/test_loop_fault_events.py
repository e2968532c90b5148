"""The loop polls the firmware's status during the run and records every
watchdog trip, reset and link event with its time; coils off unexpectedly → not a
clean ``reached``."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np

from magcarrier.rig.run.dataset import load
from magcarrier.rig.run.loop import LoopConfig
from tests.test_rig_loop import FakeLink, _build


class StatusLink(FakeLink):
    """A fake link with a firmware status: the watchdog trips at ``trip_at`` SETs, the
    board resets at ``reset_at``; link events (a retry) come with the 5th SET.

    The loop polls STATUS in a thread of its own, and this fake's frames cost nothing,
    so whether a poll falls before the reset would be up to the thread scheduler. With
    ``reset_at``, the SETs before it take 2 ms each (so polls fall due), and the reset
    waits until a poll has seen the uptime before it; after the reset the uptime grows
    so slowly that every later poll (the last one after STOP included) sees it lower.
    """

    def __init__(self, trip_at=(), reset_at=None):
        super().__init__()
        self.trips, self.trip_at, self.reset_at, self.uptime = 0, set(trip_at), reset_at, 0.0
        self.queue = []
        self.polls = 0
        self.seen_before_reset = threading.Event()
        self.no_poll_before_reset = False  # set (not raised: the loop would catch it)

    def set_duties(self, duties):
        if self.reset_at is not None and self.sets < self.reset_at:
            time.sleep(2e-3)
            if self.sets + 1 == self.reset_at and not self.seen_before_reset.wait(10.0):
                self.no_poll_before_reset = True
        super().set_duties(duties)
        reset = self.reset_at is not None and self.sets >= self.reset_at
        self.uptime += 1e-5 if reset else 0.02
        if self.sets in self.trip_at:
            self.trips += 1
        if self.sets == self.reset_at:
            self.uptime, self.trips = 0.01, 0
        if self.sets == 5:
            self.queue.append(("retry", 1, "SET: attempt 2 of 3 after no reply within 0.05 s"))

    def status(self, *, retries=None):
        self.polls += 1
        self.retries_asked = retries
        before_reset = self.reset_at is not None and 1 <= self.sets < self.reset_at
        st = SimpleNamespace(
            uptime_s=self.uptime,
            watchdog_trips=self.trips,
            bad_frames=0,
            flags=0,
            reset_cause=1,
            watchdog_timeout_s=0.2,
        )
        if before_reset:  # only once this status holds the uptime before the reset
            self.seen_before_reset.set()
        return st

    def drain_events(self):
        out, self.queue = self.queue, []
        return out


CFG = LoopConfig(goal_tolerance=5e-6, settle_s=0.2, timeout_after_end_s=3.0, status_period_s=1e-3)


def test_a_clean_run_polls_and_stays_reached(tmp_path):
    link = StatusLink()
    res = _build(tmp_path, link=link, config=CFG)[0].run()
    assert res.outcome == "reached" and link.polls >= 3
    assert link.retries_asked == 0  # a poll never holds the loop for several timeouts
    ds = load(res.path)
    assert ds.event_counts() == {"retry": 1} and ds.meta["summary"]["status_polls"] >= 2
    assert ds.events[0]["frame_index"] == 4  # seen after the frame whose SET it was


def test_a_watchdog_trip_is_recorded_and_spoils_reached(tmp_path):
    link = StatusLink(trip_at=(10, 11))
    res = _build(tmp_path, link=link, config=CFG)[0].run()
    assert res.outcome == "reached_with_faults"
    ds = load(res.path)
    assert ds.outcome == "reached_with_faults" and ds.state == "complete"
    assert ds.event_counts()["watchdog_trip"] == 2
    trips = [e for e in ds.events if e["kind"] == "watchdog_trip"]
    t = ds["t_s"][ds["frame_index"] == trips[0]["frame_index"]]
    assert trips[0]["t_s"] == t[0] and np.isfinite(trips[0]["host_s"])
    assert ds.meta["firmware_status_end"]["watchdog_trips"] == 2


def test_a_firmware_reset_is_recorded(tmp_path):
    link = StatusLink(reset_at=12)
    res = _build(tmp_path, link=link, config=CFG)[0].run()
    assert not link.no_poll_before_reset, "no STATUS poll before the reset within 10 s"
    ds = load(res.path)
    assert ds.event_counts().get("firmware_reset") == 1 and res.outcome == "reached_with_faults"
    (e,) = [e for e in ds.events if e["kind"] == "firmware_reset"]
    assert "uptime went from" in e["detail"]


def test_a_link_without_status_is_not_polled(tmp_path):
    res = _build(tmp_path, config=CFG)[0].run()
    assert res.outcome == "reached" and res.summary["status_polls"] == 0
    assert load(res.path).events == []


class StallingLink(StatusLink):
    """The host is away 0.3 s (longer than the 0.2 s watchdog) after SET ``stall_at`` went
    out; the next SET then fails, as a write can after a long stall."""

    def __init__(self, stall_at: int) -> None:
        super().__init__()
        self.stall_at = stall_at

    def set_duties(self, duties):
        if self.sets == self.stall_at:
            raise OSError("write failed: Write timeout")
        super().set_duties(duties)
        if self.sets == self.stall_at:
            time.sleep(0.3)


def test_a_stall_that_ends_the_run_is_on_record(tmp_path):
    res = _build(tmp_path, link=StallingLink(stall_at=6), config=CFG)[0].run()
    assert res.outcome == "aborted" and "Write timeout" in res.error
    ds = load(res.path)
    (stall,) = [e for e in ds.events if e["kind"] == "host_stall"]
    gap = float(stall["detail"].split()[0])
    assert 0.3 <= gap < 5.0 and "longer than its watchdog's 0.200 s" in stall["detail"]
    # stamped with the frame whose SET failed: the one after the last recorded row
    assert stall["frame_index"] == ds["frame_index"][-1] + 1


def test_frames_closer_than_the_watchdog_are_no_stall(tmp_path):
    res = _build(tmp_path, link=StatusLink(), config=CFG)[0].run()
    assert res.outcome == "reached" and "host_stall" not in load(res.path).event_counts()
