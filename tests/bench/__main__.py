"""Run every benchmark module and write ``results.json`` and ``BENCH.md``.

``python -m tests.bench --out figures/bench [--only field planner] [--quick]``.
With ``--only``, the named benchmarks replace their entries in an existing
``results.json`` and the others are kept, so one benchmark can be re-run alone.
Each ``bench_<name>.py`` exposes ``run(quick: bool) -> dict``; the dict should
hold a ``"summary"`` list of ``{"metric", "value", "unit", "target", "ok", "note"}``
rows (and may hold anything else JSON-able, kept in results.json).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import pkgutil
import platform
import time
import traceback
from pathlib import Path

import tests.bench as pkg
from magcarrier.artifacts import write_json_atomic
from tests.bench.host import HostWatch, describe


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.bench")
    ap.add_argument("--out", type=Path, default=Path("figures/bench"))
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    names = sorted(
        m.name for m in pkgutil.iter_modules(pkg.__path__) if m.name.startswith("bench_")
    )
    if args.only:
        names = [n for n in names if n.removeprefix("bench_") in args.only or n in args.only]
    results: dict = {
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
        },
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "benchmarks": {},
    }
    previous = args.out / "results.json"
    if args.only and previous.is_file():
        try:
            kept = json.loads(previous.read_text(encoding="utf-8")).get("benchmarks", {})
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            kept = {}
        results["benchmarks"].update({k: v for k, v in kept.items() if isinstance(v, dict)})
    failed = []
    for name in names:
        print(f"[bench] {name}", flush=True)
        t0 = time.perf_counter()
        with HostWatch() as host:
            try:
                res = importlib.import_module(f"tests.bench.{name}").run(quick=args.quick)
            except Exception:  # a failing benchmark is reported, the rest still run
                traceback.print_exc()
                failed.append(name)
                res = {"error": traceback.format_exc()}
        res["wall_s"] = time.perf_counter() - t0
        res["host"] = host.record
        results["benchmarks"][name.removeprefix("bench_")] = res
    write_json_atomic(args.out / "results.json", results)  # NaN written as null
    lines = [
        "# magcarrier benchmarks",
        "",
        f"Run {results['started']} on {results['machine']}.",
        "",
    ]
    for key, res in sorted(results["benchmarks"].items()):
        lines += [f"## {key}", "", f"Host: {describe(res.get('host'))}.", ""]
        if "error" in res:
            lines += ["**failed**:", "", "```", res["error"], "```", ""]
            continue
        lines += ["| metric | value | unit | target | met | note |", "|---|---|---|---|---|---|"]
        for r in res.get("summary", []):
            v = r.get("value")
            vs = _value_text(v)
            ok = {True: "yes", False: "**no**", None: "—"}[r.get("ok")]
            lines.append(
                f"| {r['metric']} | {vs} | {r.get('unit', '')} | {r.get('target', '')} | {ok} | {r.get('note', '')} |"
            )
        lines.append("")
    (args.out / "BENCH.md").write_text("\n".join(lines), encoding="utf-8")
    print(f"[bench] wrote {args.out / 'results.json'} and {args.out / 'BENCH.md'}")
    return 1 if failed else 0


def _value_text(v: object) -> str:
    """A row's value in BENCH.md: 4 significant digits; ``n/a`` for a missing or non-finite
    one (NaN in this run, ``null`` in a kept ``results.json``)."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:.4g}" if isinstance(v, int | float) else str(v)


if __name__ == "__main__":
    raise SystemExit(main())
