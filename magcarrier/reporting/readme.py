"""The README's results table, generated from the claims ledger.

The front page shows at most ten claims, one short line per cell, taken from
``figures/claims.json`` (:mod:`magcarrier.reporting.claims`): :data:`HEADLINES` names
which (by report section, paper item and the start of the statement) and gives each a short
label. ``make figures`` rewrites the block between :data:`BEGIN` and :data:`END` in
``README.md`` (:func:`update_readme`); ``tests/test_readme.py`` checks that the committed
README equals what the committed ledger gives, so the front page cannot drift from the
report.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from magcarrier.artifacts import write_bytes_atomic
from magcarrier.reporting.report import format_value

__all__ = ["BEGIN", "END", "HEADLINES", "Headline", "readme_table", "select", "update_readme"]

BEGIN = "<!-- results table: generated from figures/claims.json by make figures -->"
END = "<!-- end of the results table -->"
MAX_ROWS = 10
"""The front page shows at most this many claims."""


@dataclass(frozen=True)
class Headline:
    """One claim the front page shows.

    Parameters
    ----------
    label : str
        Its short label on the front page.
    key : str
        The report section's key (e.g. ``"fig08"``).
    item : str
        The paper's item (e.g. ``"Fig 8D"``).
    statement : str
        The start of the claim's statement in the ledger.
    """

    label: str
    key: str
    item: str
    statement: str


HEADLINES: tuple[Headline, ...] = (
    Headline("Eq 9: the paper's fit is ours × s; core factor that explains s", "fig04", "Eq 9", "core factor at which"),
    Headline("Eq 27: b at 15 mm (T²/m)", "fig04", "Eq 27", "b at 15 mm"),
    Headline("Core factor of the steel core (paper: bare μr)", "fig04b", "§2.1", "core factor B/B_air"),
    Headline("Fig 6: APF path through the channel", "fig06", "Fig 6C", "status"),
    Headline("Fig 8 test A: ISE x (mm²·s)", "fig08", "Fig 8D", "ISE x, test A"),
    Headline("Fig 8 test C: ISE x (mm²·s)", "fig08", "Fig 8F", "ISE x, test C"),
    Headline("Fig 15: PID SSE at the wall (µm)", "fig15", "Fig 15", "PID SSE"),
    Headline("Fig 15: A-NPID SSE at the wall (µm)", "fig15", "Fig 15", "A-NPID SSE, hand gains, paper's MIT rule"),
    Headline("Eq 32–34: gains the optimised A-NPID adapts", "fig15b", "Eq 32–34", "gains the three-gain A-NPID adapts"),
    Headline("Fig 13: paper-like loop's closed-loop rate (/s)", "fig13", "Fig 13D-F", "closed-loop rate 1/τ, paperlike-pid"),
)  # fmt: skip
"""The front page's claims, in order."""


def select(
    records: list[dict[str, Any]], headlines: tuple[Headline, ...] = HEADLINES
) -> list[tuple[Headline, dict]]:
    """The first ledger record matching each headline.

    Parameters
    ----------
    records : list of dict
        The ledger (``claims.json``'s ``"claims"``).
    headlines : tuple of Headline

    Returns
    -------
    list of (Headline, dict)

    Raises
    ------
    LookupError
        When a headline matches no record (a renamed statement: update :data:`HEADLINES`).
    ValueError
        When more than :data:`MAX_ROWS` headlines are given.
    """
    if len(headlines) > MAX_ROWS:
        raise ValueError(f"{len(headlines)} headlines: the front page shows at most {MAX_ROWS}")
    out = []
    for h in headlines:
        found = next(
            (
                r
                for r in records
                if r["key"] == h.key
                and r["item"] == h.item
                and str(r["statement"]).startswith(h.statement)
            ),
            None,
        )
        if found is None:
            raise LookupError(
                f"no claim for the headline {h.label!r} ({h.key}, {h.item}, {h.statement!r}…)"
            )
        out.append((h, found))
    return out


def readme_table(records: list[dict[str, Any]]) -> str:
    """The front page's results table (Markdown, between the markers).

    Parameters
    ----------
    records : list of dict
        The ledger.

    Returns
    -------
    str
    """
    lines = [
        BEGIN,
        "",
        "| claim | paper | ours | status | evidence |",
        "|---|---|---|---|---|",
    ]
    for h, r in select(records):
        lines.append(
            f"| {h.label} | {format_value(r['paper'])} | {format_value(r['ours'])} | "
            f"{r['status']} | {r['evidence']} |"
        )
    n = len(records)
    counts = {}
    for r in records:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    lines += [
        "",
        f"All {n} claims, with their basis: the top of [`figures/REPORT.md`](figures/REPORT.md) "
        "and [`figures/claims.csv`](figures/claims.csv) ("
        + ", ".join(f"{v} {k}" for k, v in counts.items())
        + ").",
        "",
        END,
    ]
    return "\n".join(lines)


def update_readme(readme: str | Path, claims_json: str | Path) -> Path:
    """Rewrite the results block of ``readme`` from the ledger ``claims_json``.

    Parameters
    ----------
    readme : path
        ``README.md`` with the :data:`BEGIN` / :data:`END` markers.
    claims_json : path
        ``figures/claims.json``.

    Returns
    -------
    Path
        The README.

    Raises
    ------
    ValueError
        When the README lacks the markers.
    """
    readme = Path(readme)
    text = readme.read_text(encoding="utf-8")
    i, j = text.find(BEGIN), text.find(END)
    if i < 0 or j < i:
        raise ValueError(f"{readme}: no results block ({BEGIN!r} … {END!r})")
    records = json.loads(Path(claims_json).read_text(encoding="utf-8"))["claims"]
    new = text[:i] + readme_table(records) + text[j + len(END) :]
    if new != text:
        write_bytes_atomic(readme, new.encode("utf-8"))
    return readme
