"""The reproduction report: the paper's numbers beside ours.

Each notebook writes one *section* (``report.json`` in its output folder) with
:func:`write_section`; :func:`build_report` collates every section under
``figures/`` into ``figures/REPORT.md``, ordered by section key (``fig03`` …).
A row holds the paper's value, ours, their ratio and a note; values are given
in the unit the row names (the report is an edge, so mm, µm and mT are fine).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from magcarrier.artifacts import write_json_atomic
from magcarrier.reporting.claims import STATUSES, Claim, ledger_rows, write_ledger

__all__ = [
    "Row",
    "Section",
    "build_report",
    "claims_summary",
    "format_value",
    "load_sections",
    "write_section",
]

SECTION_FILE = "report.json"


@dataclass(frozen=True)
class Row:
    """One compared quantity.

    Parameters
    ----------
    item : str
        Paper figure, equation or table the number comes from (e.g. ``"Fig 8D"``).
    quantity : str
        What is compared (e.g. ``"ISE x, test 1"``).
    paper : float or str or None
        The paper's value, in ``unit``; a string where the paper gives no number.
    ours : float or str or None
        Our value, in ``unit``.
    unit : str
        Unit of both values (e.g. ``"mm²·s"``).
    note : str
        Why they differ, what was chosen, what is left open.
    claim : Claim, optional
        What the comparison rests on (:mod:`magcarrier.reporting.claims`: status,
        evidence, basis), computed by the study; None for a row that states a value
        without making a claim about the paper (a parameter, a set-up).
    """

    item: str
    quantity: str
    paper: float | str | None
    ours: float | str | None
    unit: str = ""
    note: str = ""
    claim: Claim | None = None

    @property
    def ratio(self) -> float | None:
        """``ours / paper`` when both are non-zero numbers, else ``None``."""
        if isinstance(self.paper, int | float) and isinstance(self.ours, int | float):
            if self.paper != 0 and math.isfinite(self.paper) and math.isfinite(self.ours):
                return float(self.ours) / float(self.paper)
        return None


@dataclass(frozen=True)
class Section:
    """A report section: the rows of one notebook, its figures and notes.

    Parameters
    ----------
    key : str
        Sort key in the report (e.g. ``"fig03"``).
    title : str
        Heading of the section.
    rows : tuple of Row
        The compared numbers.
    notes : str
        Markdown shown under the table.
    figures : tuple of str
        Figure file names inside the section's folder.
    """

    key: str
    title: str
    rows: tuple[Row, ...]
    notes: str = ""
    figures: tuple[str, ...] = ()


def write_section(
    out_dir: str | Path,
    key: str,
    title: str,
    rows: Iterable[Row],
    notes: str = "",
    figures: Sequence[str | Path] = (),
) -> Path:
    """Write one section as ``out_dir/report.json``.

    Parameters
    ----------
    out_dir : path
        The notebook's output folder (``figures/<notebook>``).
    key : str
        Sort key of the section in the report (e.g. ``"fig03"``).
    title : str
        Heading of the section.
    rows : iterable of Row
        The compared numbers.
    notes : str
        Markdown shown under the table.
    figures : sequence of path
        Figure files inside ``out_dir`` to embed (only the file name is kept).

    Returns
    -------
    Path
        The written file.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = [Path(f).name for f in figures]
    payload = {
        "key": key,
        "title": title,
        "notes": notes,
        "figures": figs,
        "rows": [asdict(r) for r in rows],
    }
    return write_json_atomic(out / SECTION_FILE, payload)


def _row(d: dict) -> Row:
    """A :class:`Row` from its JSON form (the claim, when present, as a nested object)."""
    claim = d.get("claim")
    return Row(**{**d, "claim": None if claim is None else Claim(**claim)})


def load_sections(figures_dir: str | Path) -> list[tuple[Path, Section]]:
    """Read every ``*/report.json`` under ``figures_dir``, sorted by key.

    Parameters
    ----------
    figures_dir : path
        The output root of the pipeline (``figures/``), one folder per notebook.

    Returns
    -------
    list of (Path, Section)
        Each section with its folder, sorted by ``(key, folder name)``.
    """
    found = []
    for path in sorted(Path(figures_dir).glob(f"*/{SECTION_FILE}")):
        d = json.loads(path.read_text())
        rows = tuple(_row(r) for r in d.get("rows", []))
        sec = Section(d["key"], d["title"], rows, d.get("notes", ""), tuple(d.get("figures", [])))
        found.append((path.parent, sec))
    found.sort(key=lambda t: (t[1].key, t[0].name))
    return found


def format_value(v: float | str | None) -> str:
    """A value as the report prints it: 4 significant digits, 3 in scientific notation.

    Parameters
    ----------
    v : float or str or None
        A row's paper or our value (a string passes unchanged, None prints as "—").

    Returns
    -------
    str

    Examples
    --------
    >>> format_value(0.2134), format_value(1.5e-4), format_value(None)
    ('0.2134', '0.00015', '—')
    """
    if v is None:
        return "—"
    if isinstance(v, str):
        return v
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 1e5 or a < 1e-3:
        return f"{v:.3g}"
    return f"{v:.4g}"


def _cell(v: object) -> str:
    """A Markdown table cell: a ``|`` in the text (``|B|``) is escaped, not a column break."""
    return str(v).replace("|", "\\|")


def claims_summary(records: list[dict]) -> list[str]:
    """The report's opening: counts by status and evidence, then one line per claim.

    Parameters
    ----------
    records : list of dict
        :func:`magcarrier.reporting.claims.ledger_rows`.

    Returns
    -------
    list of str
        Markdown lines (none when there is no claim).
    """
    if not records:
        return []
    counts = {s: sum(r["status"] == s for r in records) for s in STATUSES}
    evidence = sorted({r["evidence"] for r in records})
    lines = [
        "## Claims",
        "",
        f"{len(records)} claims (`claims.csv`, `claims.json`): "
        + ", ".join(f"{n} {s}" for s, n in counts.items())
        + "; evidence: "
        + ", ".join(f"{sum(r['evidence'] == e for r in records)} {e}" for e in evidence)
        + ".",
        "",
        "| item | claim | paper | ours | unit | status | evidence | basis |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in records:
        lines.append(
            f"| {_cell(r['item'])} | {_cell(r['statement'])} | {_cell(format_value(r['paper']))} | "
            f"{_cell(format_value(r['ours']))} | {_cell(r['unit'])} | {r['status']} | "
            f"{r['evidence']} | {_cell(r['basis'])} |"
        )
    return [*lines, ""]


def build_report(
    figures_dir: str | Path, out: str | Path | None = None, preamble: str = ""
) -> Path:
    """Collate every section under ``figures_dir`` into a Markdown report.

    Parameters
    ----------
    figures_dir : path
        Folder holding one sub-folder per notebook.
    out : path, optional
        Output file; default ``figures_dir/REPORT.md``.
    preamble : str
        Markdown placed before the sections.

    Returns
    -------
    Path
        The written report.
    """
    figures_dir = Path(figures_dir)
    out = Path(out) if out is not None else figures_dir / "REPORT.md"
    lines = ["# magcarrier reproduction report", ""]
    if preamble:
        lines += [preamble.strip(), ""]
    sections = load_sections(figures_dir)
    records = ledger_rows(sections)
    write_ledger(records, figures_dir)
    lines += claims_summary(records)
    for folder, sec in sections:
        rel = folder.relative_to(figures_dir)
        lines += [f"## {sec.title}", ""]
        if sec.rows:
            lines += [
                "| item | quantity | paper | ours | unit | ours/paper | status | note |",
                "|---|---|---|---|---|---|---|---|",
            ]
            for r in sec.rows:
                ratio = r.ratio
                status = "—" if r.claim is None else f"{r.claim.status} ({r.claim.evidence})"
                lines.append(
                    f"| {_cell(r.item)} | {_cell(r.quantity)} | {_cell(format_value(r.paper))} | "
                    f"{_cell(format_value(r.ours))} | {_cell(r.unit)} | "
                    f"{'—' if ratio is None else f'{ratio:.3g}'} | {status} | {_cell(r.note)} |"
                )
            lines.append("")
        if sec.notes:
            lines += [sec.notes.strip(), ""]
        for fig in sec.figures:
            lines += [f"![{sec.key} {fig}]({rel.as_posix()}/{fig})", ""]
    if not sections:
        lines += ["No sections found: run `make figures`.", ""]
    out.write_text("\n".join(lines))
    return out
