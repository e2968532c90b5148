"""The bench's host record: steal share from /proc/stat, and its line in BENCH.md."""

from __future__ import annotations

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
