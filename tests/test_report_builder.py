"""The report builder: row ratios, sections collated in key order, tables written beside them."""

import json

import numpy as np
import pytest

from magcarrier.artifacts import save_table
from magcarrier.reporting.report import Row, build_report, load_sections, write_section


def test_ratio():
    assert Row("Fig 8", "ISE", 0.2, 0.1).ratio == pytest.approx(0.5)
    assert Row("Fig 8", "ISE", 0.0, 0.1).ratio is None
    assert Row("Fig 8", "ISE", "n/a", 0.1).ratio is None


def test_sections_are_collated_in_key_order(tmp_path):
    write_section(
        tmp_path / "b", "fig08", "Fig 8", [Row("Fig 8D", "ISE x", 0.21, np.float64(0.2), "mm²·s")]
    )
    write_section(
        tmp_path / "a", "fig03", "Fig 3", [Row("Fig 3A", "B(15 mm)", None, 1.0, "mT")], notes="n"
    )
    assert [s.key for _, s in load_sections(tmp_path)] == ["fig03", "fig08"]
    text = build_report(tmp_path).read_text()
    assert text.index("Fig 3") < text.index("Fig 8")
    assert "| Fig 8D | ISE x | 0.21 | 0.2 | mm²·s | 0.952 |" in text
    assert json.loads((tmp_path / "b" / "report.json").read_text())["rows"][0]["ours"] == 0.2


def test_empty_report(tmp_path):
    assert "run `make figures`" in build_report(tmp_path).read_text()


def test_save_table(tmp_path):
    p = save_table(tmp_path, "t", {"z_mm": [1.0, 2.0], "n": [1, 2]})
    assert p.read_text().splitlines() == ["z_mm,n", "1,1", "2,2"]
    with pytest.raises(ValueError, match="shapes"):
        save_table(tmp_path, "t", {"a": [1, 2], "b": [1]})


def test_write_json_atomic_is_strict_json_and_leaves_no_temporary(tmp_path):
    from dataclasses import dataclass

    from magcarrier.artifacts import write_json_atomic

    @dataclass
    class P:
        a: float

    p = write_json_atomic(
        tmp_path / "x.json",
        {"nan": float("nan"), "arr": np.array([1.0, np.inf]), "s": np.float32(2.5), "d": P(1.0)},
    )
    text = p.read_text()
    assert text.endswith("\n") and "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"nan": None, "arr": [1.0, None], "s": 2.5, "d": {"a": 1.0}}
    assert [q.name for q in tmp_path.iterdir()] == ["x.json"]
