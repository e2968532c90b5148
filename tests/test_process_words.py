"""The product speaks of the science: no work-item tags (an issue number, a bracketed
H-number, a reference to the issue at hand) in the package, its notebooks, documents,
data, rig files, tests or built figures."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WORDS = re.compile(r"\b[Ii]ssues?\s*#?\d+|\b[Tt]his issue\b|\(H\d+\)|\bwork[- ]items?\b")
"""A reference to how the work was organised, not to what it computes."""
PLACES = ("magcarrier", "notebooks", "docs", "data", "rig", "tests", "figures", "binder")
TEXT = {".py", ".md", ".ipynb", ".json", ".csv", ".toml", ".txt", ".cff", ".yml", ".yaml",
        ".c", ".h", ".ino", ".rst", ".cfg"}  # fmt: skip
SKIP = {"generated", "_build", "__pycache__", ".ipynb_checkpoints"}


def product_files() -> list[Path]:
    """The text files a reader of the project meets (this test's own file excepted)."""
    files = [ROOT / n for n in ("README.md", "CONTRIBUTING.md", "CITATION.cff", "Makefile")]
    for place in PLACES:
        for p in (ROOT / place).rglob("*"):
            if p.suffix in TEXT and p.is_file() and not SKIP & set(p.parts):
                files.append(p)
    return [p for p in files if p.is_file() and p != Path(__file__).resolve()]


def test_the_pattern_finds_work_item_tags():
    # the tags are put together here, so that this file holds none of them
    word, num = "issue", "14"
    tags = (f"{word.title()} {num}: planners", f"see {word} {num}", f"{word}s #{num}",
            f"(H{num})", f"this {word}'s")  # fmt: skip
    for text in tags:
        assert WORDS.search(text), text
    for text in ("a known issue of OpenCV", "the tissue", "H14 bond", "work done"):
        assert not WORDS.search(text), text


def test_no_work_item_tags_in_the_product():
    files = product_files()
    assert len(files) > 100
    found = []
    for p in files:
        for k, line in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines()):
            m = WORDS.search(line)
            if m:
                found.append(f"{p.relative_to(ROOT)}:{k + 1}: {m.group(0)!r}")
    assert found == [], "\n".join(found[:40])
