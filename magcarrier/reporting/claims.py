"""The claims ledger: what each compared number rests on, computed by the study that makes it.

A report row that compares our number with the paper's carries a :class:`Claim`:

* its **status** — ``"reproduced"`` (predicted from stated inputs, nothing fitted to the
  paper's result, and within the stated tolerance of it), ``"matched by fitting"`` (within
  the tolerance, but a parameter was fitted to the paper's result: the claim names it),
  ``"not reproduced"`` (outside the tolerance, fitted or not), or ``"beyond the paper"``
  (the paper gives no number to compare with);
* its **evidence** — ``"model"`` (our simulation of the plant), ``"simulated rig"`` (the
  real firmware in simavr with a simulated plant and camera) or ``"hardware dataset"`` (a
  run recorded on the real rig);
* its **basis** — the criterion, in one line: the tolerance and the ratio, and what was
  fitted.

The status is never typed: :func:`judge` computes it from the two numbers, the tolerance
the study states and what the study fitted; :func:`evidence_of` reads the evidence from a
rig dataset's ``meta.json``. :func:`write_ledger` collects every claim of every report
section into ``figures/claims.csv`` and ``figures/claims.json`` (columns in
:data:`LEDGER_COLUMNS`), and :func:`magcarrier.reporting.report.build_report` opens the
report with their summary.

Examples
--------
>>> judge(0.21, 0.22, rtol=0.10).status
'reproduced'
>>> judge(0.34, 0.71, rtol=0.10).status
'not reproduced'
>>> c = judge(0.99, 0.97, rtol=0.10, fitted="k_p, to the paper's closed-loop rate")
>>> c.status, c.basis
('matched by fitting', "fitted: k_p, to the paper's closed-loop rate; ours/paper = 0.98, within ±10 %")
>>> judge(None, 3.2).status
'beyond the paper'
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from magcarrier.artifacts import write_bytes_atomic, write_json_atomic
from magcarrier.validation import ParameterError

__all__ = [
    "EVIDENCE",
    "LEDGER_COLUMNS",
    "STATUSES",
    "Claim",
    "evidence_of",
    "judge",
    "ledger_rows",
    "write_ledger",
]

STATUSES = ("reproduced", "matched by fitting", "not reproduced", "beyond the paper")
"""What a claim's status can be (see the module docstring)."""

EVIDENCE = ("model", "simulated rig", "hardware dataset")
"""What a claim can rest on."""

LEDGER_COLUMNS: dict[str, str] = {
    "key": "sort key of the report section (e.g. fig08)",
    "section": "heading of the report section",
    "item": "paper figure, equation or table (e.g. Fig 8D)",
    "statement": "the quantity compared",
    "paper": "the paper's value, in unit (empty where the paper gives none)",
    "ours": "our value, in unit",
    "unit": "unit of paper and ours",
    "ratio": "ours / paper where both are non-zero numbers",
    "status": "reproduced | matched by fitting | not reproduced | beyond the paper",
    "evidence": "model | simulated rig | hardware dataset",
    "basis": "the criterion that gave the status: tolerance, ratio, what was fitted",
}
"""Columns of ``claims.csv`` and the keys of each record of ``claims.json``."""


@dataclass(frozen=True)
class Claim:
    """What one compared number rests on.

    Parameters
    ----------
    status : str
        One of :data:`STATUSES`.
    evidence : str
        One of :data:`EVIDENCE`.
    basis : str
        The criterion, one line (tolerance and ratio, what was fitted).

    Raises
    ------
    ParameterError
        On a status or evidence outside the vocabulary, or an empty basis.
    """

    status: str
    evidence: str
    basis: str

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ParameterError("status", self.status, f"one of {STATUSES}")
        if self.evidence not in EVIDENCE:
            raise ParameterError("evidence", self.evidence, f"one of {EVIDENCE}")
        if not self.basis.strip():
            raise ParameterError("basis", self.basis, "a non-empty criterion")


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v) if math.isfinite(v) else None


def _pct(x: float) -> str:
    return f"{x * 100:.3g} %"


def judge(
    paper: Any,
    ours: Any,
    *,
    rtol: float | None = None,
    atol: float | None = None,
    fitted: str | None = None,
    evidence: str = "model",
) -> Claim:
    """The status of ours against the paper's value, from the tolerance the study states.

    Parameters
    ----------
    paper : float or str or None
        The paper's value (a string or None: the paper gives no number).
    ours : float or str or None
        Our value, in the same unit.
    rtol : float, optional
        Agreement when ``|ours − paper| ≤ rtol·|paper|`` (≥ 0).
    atol : float, optional
        Agreement when ``|ours − paper| ≤ atol`` (≥ 0, in the values' unit). With both,
        either suffices. One of them is required when ``paper`` is a number.
    fitted : str, optional
        What was fitted to the paper's result to get ``ours`` (e.g. ``"k_p, to Fig 13's
        closed-loop rate"``); None when nothing was.
    evidence : str
        One of :data:`EVIDENCE`.

    Returns
    -------
    Claim

    Raises
    ------
    ParameterError
        On a negative or non-finite tolerance, or no tolerance for a numeric comparison.
    """
    for name, tol in (("rtol", rtol), ("atol", atol)):
        if tol is not None and not (math.isfinite(tol) and tol >= 0):
            raise ParameterError(name, tol, ">= 0 and finite")
    p, o = _number(paper), _number(ours)
    if p is None:
        why = (
            "the paper gives no value" if paper is None else f"the paper gives {paper!r}, no number"
        )
        return Claim("beyond the paper", evidence, why)
    if rtol is None and atol is None:
        raise ParameterError("rtol", rtol, "a tolerance (rtol or atol) for a numeric comparison")
    prefix = f"fitted: {fitted}; " if fitted else ""
    if o is None:
        return Claim("not reproduced", evidence, f"{prefix}ours is {ours!r}, not a number")
    diff = abs(o - p)
    limits = [t * abs(p) for t in (rtol,) if t is not None] + [t for t in (atol,) if t is not None]
    within = diff <= max(limits)
    tol_txt = " or ".join(
        ([f"±{_pct(rtol)}"] if rtol is not None else [])
        + ([f"±{atol:g}"] if atol is not None else [])
    )
    ratio = f"ours/paper = {o / p:.3g}" if p != 0 else f"ours − paper = {o - p:.3g}"
    if within:
        status = "matched by fitting" if fitted else "reproduced"
        return Claim(status, evidence, f"{prefix}{ratio}, within {tol_txt}")
    return Claim("not reproduced", evidence, f"{prefix}{ratio}, outside {tol_txt}")


def evidence_of(meta: Mapping[str, Any]) -> str:
    """The evidence a rig dataset is: from its ``meta.json``.

    Parameters
    ----------
    meta : mapping
        A dataset's ``meta.json`` (:attr:`magcarrier.rig.RigDataset.meta`): ``"rig":
        "simulated"`` (with the board used) for the simulated rig, anything else for a run
        on the real rig.

    Returns
    -------
    str
        ``"simulated rig"`` or ``"hardware dataset"``.
    """
    return "simulated rig" if meta.get("rig") == "simulated" else "hardware dataset"


def ledger_rows(sections: Iterable[tuple[Any, Any]]) -> list[dict[str, Any]]:
    """One record per row that carries a claim, in report order.

    Parameters
    ----------
    sections : iterable of (folder, Section)
        As :func:`magcarrier.reporting.report.load_sections` returns them.

    Returns
    -------
    list of dict
        Keys :data:`LEDGER_COLUMNS`.
    """
    out = []
    for _, sec in sections:
        for r in sec.rows:
            if r.claim is None:
                continue
            out.append(
                {
                    "key": sec.key,
                    "section": sec.title,
                    "item": r.item,
                    "statement": r.quantity,
                    "paper": r.paper,
                    "ours": r.ours,
                    "unit": r.unit,
                    "ratio": r.ratio,
                    "status": r.claim.status,
                    "evidence": r.claim.evidence,
                    "basis": r.claim.basis,
                }
            )
    return out


def write_ledger(records: list[dict[str, Any]], out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``claims.csv`` and ``claims.json`` (atomically) into ``out_dir``.

    Parameters
    ----------
    records : list of dict
        :func:`ledger_rows`.
    out_dir : path
        The figures folder.

    Returns
    -------
    (Path, Path)
        The CSV and the JSON file.
    """
    out = Path(out_dir)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(LEDGER_COLUMNS), lineterminator="\n")
    w.writeheader()
    for rec in records:
        w.writerow({k: "" if rec[k] is None else rec[k] for k in LEDGER_COLUMNS})
    csv_path = write_bytes_atomic(out / "claims.csv", buf.getvalue().encode("utf-8"))
    json_path = write_json_atomic(
        out / "claims.json", {"columns": LEDGER_COLUMNS, "claims": records}
    )
    return csv_path, json_path
