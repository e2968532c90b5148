"""The README is a front page that cannot drift: its results table is the one the committed
claims ledger gives, it has at most ten rows, and its exit codes are the command's."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from magcarrier.cli import EXIT_CODES
from magcarrier.reporting.readme import BEGIN, END, HEADLINES, MAX_ROWS, readme_table, select

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
LEDGER = ROOT / "figures" / "claims.json"


@pytest.mark.skipif(not LEDGER.is_file(), reason="no figures/claims.json: run make figures")
def test_results_table_is_the_ledgers():
    records = json.loads(LEDGER.read_text(encoding="utf-8"))["claims"]
    block = README[README.index(BEGIN) : README.index(END) + len(END)]
    assert block == readme_table(records), "README's results table is stale: run make figures"


def test_results_table_is_short_and_matches_by_label():
    assert len(HEADLINES) <= MAX_ROWS
    records = [
        {"key": h.key, "item": h.item, "statement": h.statement + " …", "paper": 1.0,
         "ours": 1.05, "unit": "", "status": "reproduced", "evidence": "model"}
        for h in HEADLINES
    ]  # fmt: skip
    table = readme_table(records)
    rows = [line for line in table.splitlines() if line.startswith("| ") and "---" not in line]
    assert len(rows) == len(HEADLINES) + 1  # + the header
    assert all(len(line) < 200 for line in rows), "one short line per cell"
    with pytest.raises(LookupError, match="headline"):
        select(records[1:])


def test_readme_lists_the_commands_and_the_exit_codes():
    for cmd in ("make figures", "make test", "make check", "make docs", "make lab"):
        assert cmd in README
    codes = [int(c) for c in re.findall(r"^\| (\d+) \|", README, re.M)]
    assert codes == list(EXIT_CODES)
    assert len(README.splitlines()) < 150


@pytest.mark.skipif(not (ROOT / "figures" / "REPORT.md").is_file(), reason="run make figures")
def test_report_prints_no_interval_of_zero_width():
    """An interval [a, a] measures nothing: the report never prints one as evidence."""
    report = (ROOT / "figures" / "REPORT.md").read_text(encoding="utf-8")
    zero = zero_width_intervals(report)
    assert not zero, f"zero-width intervals printed: {zero[:5]}"


NUMBER = r"[-+]?[0-9][0-9.]*(?:e[-+]?\d+)?"
ZERO_WIDTH = re.compile(
    rf"\[({NUMBER}), \1\]"  # [a, a]
    rf"|(?:interval|CI|over the \w+) ({NUMBER}) ?(?:–|to) ?\2(?![0-9.])"  # interval a–a, a to a
)


def zero_width_intervals(text: str) -> list[str]:
    """Every interval of ``text`` whose bounds print the same."""
    return [m.group(0) for m in ZERO_WIDTH.finditer(text)]


def test_the_zero_width_finder_finds_each_form():
    found = zero_width_intervals(
        "0.521 [0.521, 0.521]; (95 % interval 1.9–1.9 s); 95 % CI 3 to 3; "
        "95 % CI over the draws 0.434–0.434"
    )
    assert len(found) == 4
    assert not zero_width_intervals("[0.52, 0.53]; interval 1.9–1.95 s; CI 3 to 30; 1.9–1.9 mm")
