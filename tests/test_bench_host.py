"""The bench's host record: steal share from /proc/stat, and its line in BENCH.md."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tests.bench import host


def test_steal_share_is_the_stolen_jiffies_over_all(tmp_path, monkeypatch):
    stat = tmp_path / "stat"
    monkeypatch.setattr(host, "_STAT", stat)
    stat.write_text("cpu  100 0 50 800 10 0 5 35 0 0\ncpu0 1 2 3\n")
    assert host.cpu_times() == (35, 1000)
    with host.HostWatch() as w:
        # 300 more jiffies, 60 of them stolen: 20 %
        stat.write_text("cpu  250 0 80 860 10 0 5 95 0 0\n")
    assert w.record["steal_pct"] == 20.0
    line = host.describe(w.record)
    assert "stolen by the hypervisor 20.0 %" in line and "load average" in line


def test_no_proc_stat_gives_no_steal(tmp_path, monkeypatch):
    monkeypatch.setattr(host, "_STAT", tmp_path / "absent")
    assert host.cpu_times() is None
    with host.HostWatch() as w:
        pass
    assert w.record["steal_pct"] is None
    assert "n/a" in host.describe(w.record)
    assert host.describe(None) == "host conditions not recorded"


def test_the_wake_probe_records_every_wake_up_of_another_process():
    import time

    t0 = time.perf_counter()
    with host.WakeProbe(0.002) as w:
        time.sleep(0.3)
    elapsed = time.perf_counter() - t0
    rec = w.record
    # one sample per wait of at least 2 ms, within the block (start-up included)
    assert 10 <= rec["n"] <= elapsed / 0.002 + 2 and rec["n"] == w.late_s.size
    assert rec["period_ms"] == 2.0
    assert np.all(w.late_s > -1e-4)  # a wait never ends early (to the clock's resolution)
    assert 0 <= rec["p50_ms"] <= rec["p99_ms"] <= rec["max_ms"]
    assert f"({rec['n']} wake-ups)" in host.wake_text(rec)


def test_a_wake_probe_never_entered_has_no_samples_and_exits_quietly():
    w = host.WakeProbe()
    w.__exit__(None, None, None)
    assert w.record["n"] == 0 and host.wake_text(w.record) == "wake-up lateness not measured"


def test_a_wake_probe_ends_when_its_parent_closes_its_stdin():
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-c", host._PROBE, "0.01"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert host.read_line(proc, 30.0, "probe") == "ready"
    proc.stdin.close()  # what a dying parent does to it
    assert proc.wait(timeout=10) == 0
    proc.stdout.close()


def test_the_control_server_and_the_page_client_end_through_one_shutdown():
    import subprocess
    import sys
    import time

    from tests.bench import bench_rig as br

    server = subprocess.Popen(
        [sys.executable, "-m", "tests.bench.static_server", "1000"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    helpers = {"server": server}
    polled = {"state": 0, "frame": 0, "frame_bytes": 0}
    try:
        port = host.read_line(server, 30.0, "server")
        helpers["client"] = subprocess.Popen(
            [sys.executable, "-c", br._CLIENT, f"http://127.0.0.1:{port}/"],
            stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert host.read_line(helpers["client"], 30.0, "client") == "ready"
        time.sleep(0.35)  # a few more rounds at 10 Hz
    finally:
        br._shutdown(helpers, polled)  # the server first, then the client reports
    assert server.returncode == 0 and helpers["client"].returncode == 0
    assert polled["frame"] >= 2 and polled["frame_bytes"] == 1000 * polled["frame"]
    assert 1 <= polled["state"] <= polled["frame"]


def test_read_line_names_a_child_that_printed_nothing():
    import subprocess
    import sys

    dead = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"],
                            stdout=subprocess.PIPE, text=True)  # fmt: skip
    dead.wait()
    with pytest.raises(RuntimeError, match="the server printed no line: it exited with code 3"):
        host.read_line(dead, 5.0, "the server")
    mute = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"],
                            stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        with pytest.raises(RuntimeError, match=r"printed no line: nothing in 0.2 s"):
            host.read_line(mute, 0.2, "the client")
    finally:
        mute.kill()
        mute.communicate()


@pytest.mark.parametrize("period", [0.0, -1e-3, 1.5, float("nan")])
def test_a_wake_probe_period_outside_its_range_is_refused(period):
    with pytest.raises(ValueError, match=r"period_s must be in \(0, 1\] s"):
        host.WakeProbe(period)


def test_wake_summary_takes_its_percentiles_in_milliseconds():
    late = np.arange(1, 101) * 1e-4  # 0.1 .. 10 ms
    rec = host.wake_summary(late, 0.01)
    assert rec["n"] == 100 and rec["period_ms"] == 10.0
    assert rec["p50_ms"] == pytest.approx(np.percentile(late, 50) * 1e3)
    assert rec["p99_ms"] == pytest.approx(np.percentile(late, 99) * 1e3)
    assert rec["max_ms"] == pytest.approx(10.0)
    empty = host.wake_summary(np.empty(0), 0.01)
    assert empty["n"] == 0 and empty["p99_ms"] is None
    assert host.wake_text(empty) == "wake-up lateness not measured"
    assert host.wake_text(None) == "wake-up lateness not measured"


def _run(latency_ms, cpu_ms=1.0, steal=None):
    lat = np.asarray(latency_ms, dtype=float)
    return {"latency": lat, "cpu": np.full(lat.size, cpu_ms), "steal_pct": steal}


def test_an_effect_is_the_mean_difference_over_the_turns_with_its_interval():
    from magcarrier.sweep.summary import mean_ci
    from tests.bench.bench_rig import _effects

    rng = np.random.default_rng(3)
    base = [rng.uniform(1.0, 4.0, 200) for _ in range(20)]
    labels = ("a", "b")
    # the second condition adds exactly 1 ms to every frame of its turn: +1 ms, resolved
    rows = _effects([_run(b) for b in base], [_run(b + 1.0) for b in base], "b − a", labels)
    p99 = next(r for r in rows if r["metric"] == "b − a on latency p99")
    assert p99["value"] == pytest.approx(1.0) and "higher: the interval excludes 0" in p99["note"]
    # runs 4.5-5.5 ms: +1 ms moves every frame over 5 ms from about half of them
    mid = [rng.uniform(4.5, 5.5, 200) for _ in range(20)]
    rows = _effects([_run(m) for m in mid], [_run(m + 1.0) for m in mid], "b − a", labels)
    over = next(r for r in rows if "over 5 ms" in r["metric"])
    want = mean_ci(np.array([100.0 - 100.0 * np.mean(m > 5.0) for m in mid]))
    assert (
        over["value"] == pytest.approx(want[0])
        and f"[{want[1]:.3g}, {want[2]:.3g}]" in over["note"]
    )
    # the same runs on both sides, shuffled between turns: a difference of 0 is not excluded
    rows = _effects(
        [_run(b, steal=10.0 + k % 3) for k, b in enumerate(base)],
        [_run(b, steal=10.0 + (19 - k) % 3) for k, b in enumerate(base[::-1])],
        "b − a", labels,
    )  # fmt: skip
    for r in rows:
        assert "no difference resolved" in r["note"] and "over 20 turns" in r["note"]
    over = next(r for r in rows if "over 5 ms" in r["metric"])
    assert over["value"] == 0.0  # no frame of either side is over the budget
    one = _effects([_run(base[0], steal=1.0)], [_run(base[1], steal=2.0)], "b − a", labels)
    assert all("(1 pair with a value)" in r["note"] for r in one)
    # without /proc/stat the steal has no value: said so (None, not NaN, for the JSON)
    rows = _effects([_run(b) for b in base], [_run(b + 1.0) for b in base], "b − a", labels)
    steal = next(r for r in rows if "stolen" in r["metric"])
    assert steal["value"] is None and "(0 pairs with a value)" in steal["note"]


def test_the_turns_go_through_every_order_of_the_conditions():
    from tests.bench.bench_rig import _CONDITIONS, _orders

    n = len(_CONDITIONS)
    orders = _orders(24)
    assert len(orders) == 24 and all(sorted(o) == sorted(_CONDITIONS) for o in orders)
    for c in _CONDITIONS:  # each place equally often
        assert [sum(o[k] == c for o in orders) for k in range(n)] == [24 // n] * n
    follows = {}
    for o in orders:
        for x, y in itertools.pairwise(o):
            follows[x, y] = follows.get((x, y), 0) + 1
    assert len(follows) == n * (n - 1) and len(set(follows.values())) == 1  # each after each
    for bad in (1, 0, -3, 2.0, True, "4"):
        with pytest.raises(ValueError, match=r"turns must be an integer >= 2"):
            _orders(bad)


def test_an_unknown_condition_is_refused_before_anything_starts():
    from tests.bench.bench_rig import _timed_run

    with pytest.raises(ValueError, match=r"condition must be one of .*got 'with views'"):
        _timed_run(1.0, "with views")


def test_the_in_process_static_server_answers_the_page_and_stops():
    import urllib.request

    from tests.bench import static_server

    server = static_server.start(123)
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/"
        with urllib.request.urlopen(url + "frame.jpg", timeout=5) as r:
            assert len(r.read()) == 123
        with urllib.request.urlopen(url + "state?since=0", timeout=5) as r:
            assert r.read() == b'{"history_end": 0}'
    finally:
        server.shutdown()
        server.server_close()
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match=r"frame_bytes must be an integer >= 0"):
            static_server.start(bad)


def test_end_process_returns_the_output_or_kills_a_child_that_does_not_end():
    import subprocess
    import sys

    talk = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read(); print('bye')"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)  # fmt: skip
    assert host.end_process(talk, 30.0).strip() == "bye" and talk.returncode == 0
    stuck = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
                             stdout=subprocess.PIPE, text=True)  # fmt: skip
    assert host.end_process(stuck, 0.0) == "" and stuck.returncode != 0
