"""The benchmark runner (``python -m tests.bench``): results.json is strict JSON (NaN as
null, numpy scalars and arrays as numbers), ``--only`` keeps the other entries, and BENCH.md
shows a missing value as n/a."""

from __future__ import annotations

import json
import sys
import types

import numpy as np

import tests.bench as pkg
from tests.bench import __main__ as runner


def _fake(name: str, value: object, monkeypatch) -> None:
    mod = types.ModuleType(f"tests.bench.{name}")
    mod.run = lambda quick: {
        "summary": [{"metric": "m", "value": value, "unit": "s", "target": "", "ok": None,
                     "note": "µs and σ"}],
        "arr": np.array([1.5, np.nan]),
        "flag": np.bool_(True),
        "f32": np.float32(0.25),
    }  # fmt: skip
    monkeypatch.setitem(sys.modules, f"tests.bench.{name}", mod)


def test_results_are_strict_json_and_only_keeps_the_rest(tmp_path, monkeypatch):
    _fake("bench_fake_a", float("nan"), monkeypatch)
    _fake("bench_fake_b", np.float64(2.0), monkeypatch)
    real = runner.pkgutil.iter_modules
    fakes = [types.SimpleNamespace(name="bench_fake_a"), types.SimpleNamespace(name="bench_fake_b")]
    monkeypatch.setattr(
        runner.pkgutil, "iter_modules", lambda path: fakes if path == pkg.__path__ else real(path)
    )
    assert runner.main(["--out", str(tmp_path)]) == 0
    text = (tmp_path / "results.json").read_text(encoding="utf-8")
    data = json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))
    a = data["benchmarks"]["fake_a"]
    assert a["summary"][0]["value"] is None and a["arr"] == [1.5, None]
    assert a["flag"] is True and a["f32"] == 0.25 and a["summary"][0]["note"] == "µs and σ"
    bench_md = (tmp_path / "BENCH.md").read_text(encoding="utf-8")
    assert "| m | n/a | s |" in bench_md and "| m | 2 | s |" in bench_md
    # --only re-runs one entry and keeps the other, whose null value is still n/a
    _fake("bench_fake_b", 3.0, monkeypatch)
    assert runner.main(["--out", str(tmp_path), "--only", "fake_b"]) == 0
    data = json.loads((tmp_path / "results.json").read_text(encoding="utf-8"))
    assert data["benchmarks"]["fake_b"]["summary"][0]["value"] == 3.0
    assert data["benchmarks"]["fake_a"]["summary"][0]["value"] is None
    bench_md = (tmp_path / "BENCH.md").read_text(encoding="utf-8")
    assert "| m | n/a | s |" in bench_md and "| m | 3 | s |" in bench_md
