"""Sphinx hooks of the magcarrier site: the pages made from the package and from ``make figures``.

Nothing on these pages is typed by hand, so none of it can drift from its source:

* ``generated/claims.md`` — the claims summary of the landing page, read from
  ``figures/claims.csv`` (written by ``make figures``) and formatted by the report's own
  :func:`magcarrier.reporting.report.claims_summary`, so the page and ``figures/REPORT.md``
  show the same table; the build stops with "run make figures first" when the file is missing;
* ``notebooks/`` — the executed notebooks (``build/notebooks/*.ipynb``, written by
  :mod:`magcarrier.reporting.pipeline`), copied in the order of ``notebooks/``, with an index
  page naming any notebook that has no executed copy yet;
* ``generated/run_columns.md``, ``generated/events_columns.md`` — the columns of a rig dataset, from
  :data:`magcarrier.rig.run.dataset.RUN_COLUMNS` and
  :data:`~magcarrier.rig.run.dataset.EVENT_COLUMNS`;
* ``generated/exit_codes.md`` — :data:`magcarrier.cli.EXIT_CODES`;
* docstrings: a cross-reference wrapped at a dot onto the next line is joined again
  (:func:`join_wrapped_roles`);
* the API reference's placement: :class:`ApiEntries` tells the autosummary module template
  (``_templates/autosummary/module.rst``) which public names a module documents itself and
  which it only lists, so each object is described once, in the module that defines it.

Files are rewritten only when their content changes, so an incremental build stays incremental.
"""

from __future__ import annotations

import ast
import csv
import importlib
import inspect
import json
import pkgutil
import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

from sphinx.application import Sphinx
from sphinx.errors import ExtensionError
from sphinx.util import logging

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
GENERATED = DOCS / "generated"
NOTEBOOK_PAGES = DOCS / "notebooks"
PACKAGE = "magcarrier"
NUMERIC_COLUMNS = ("paper", "ours", "ratio")
"""Columns of ``claims.csv`` that hold a number (or a string where the paper gives none)."""
LONG_VALUE = 120
"""Module constants whose ``repr`` is longer than this many characters show no value."""

logger = logging.getLogger(__name__)


def _write_if_changed(path: Path, text: str | bytes) -> None:
    """Write atomically, and only a change: a build reading the file never sees half of it."""
    from magcarrier.artifacts import write_bytes_atomic

    data = text.encode("utf-8") if isinstance(text, str) else text
    if path.is_file() and path.read_bytes() == data:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(path, data)


# -- the claims summary ------------------------------------------------------------------


def _cell(value: str) -> float | str | None:
    """A ``paper``/``ours``/``ratio`` cell as the report held it: empty is None, a number a float."""
    if value == "":
        return None
    try:
        return float(value)
    except ValueError:
        return value


def read_claims(path: Path) -> list[dict[str, Any]]:
    """The records of ``claims.csv``, numbers as floats (as :func:`ledger_rows` gave them).

    Parameters
    ----------
    path : Path
        ``figures/claims.csv``.

    Returns
    -------
    list of dict
        One record per claim, keys :data:`magcarrier.reporting.claims.LEDGER_COLUMNS`.

    Raises
    ------
    sphinx.errors.ExtensionError
        When the file is missing or its header is not the ledger's columns.
    """
    from magcarrier.reporting.claims import LEDGER_COLUMNS

    if not path.is_file():
        raise ExtensionError(
            f"{path} is missing: run make figures first (it writes the claims ledger)"
        )
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames != list(LEDGER_COLUMNS):
            raise ExtensionError(
                f"{path}: columns {reader.fieldnames}, expected {list(LEDGER_COLUMNS)} "
                "(run make figures again)"
            )
        rows = [
            {k: _cell(v) if k in NUMERIC_COLUMNS else v for k, v in row.items()} for row in reader
        ]
    typed = path.with_suffix(".json")
    if typed.is_file():
        # the JSON twin keeps each value's type (a signed "+0.6" stays the string the report
        # prints); the CSV's text decides what is shown, the JSON only its numbers' types
        records = json.loads(typed.read_text(encoding="utf-8")).get("claims", [])
        if len(records) == len(rows):
            for row, rec in zip(rows, records, strict=True):
                for k in NUMERIC_COLUMNS:
                    row[k] = rec.get(k)
    return rows


def claims_markdown(path: Path) -> str:
    """The landing page's claims section (without its heading): the report's summary, or a
    plain note when there is no claim.

    Parameters
    ----------
    path : Path
        ``figures/claims.csv``.

    Returns
    -------
    str
        MyST Markdown.
    """
    from magcarrier.reporting.report import claims_summary

    lines = claims_summary(read_claims(path))
    if lines:
        # the page gives the heading; the fragment is the report's summary below it
        assert lines[0] == "## Claims", lines[0]
        return "\n".join(lines[1:]).strip() + "\n"
    return (
        "No claims recorded yet: `figures/claims.csv` (written by `make figures`) holds no "
        "claim, because no report section attaches a status to its rows so far. Each study's "
        "page below shows its own paper-vs-ours table.\n"
    )


# -- the executed notebooks ----------------------------------------------------------------


def sync_notebooks(stored: Path, executed: Path, pages: Path) -> tuple[list[str], list[str]]:
    """Copy the executed notebooks into the site's source, in the order of ``stored``.

    Parameters
    ----------
    stored : Path
        ``notebooks/`` (the notebooks without outputs; ``_*.ipynb`` are not part of the site).
    executed : Path
        ``build/notebooks/``, where ``make figures`` leaves the executed copies.
    pages : Path
        ``docs/notebooks/``: receives the copies and their index page (a stale copy of a
        notebook no longer in ``stored`` is removed).

    Returns
    -------
    (list of str, list of str)
        The stems rendered and the stems that have no executed copy.
    """
    stems = sorted(p.stem for p in stored.glob("*.ipynb") if not p.name.startswith("_"))
    present = [s for s in stems if (executed / f"{s}.ipynb").is_file()]
    missing = [s for s in stems if s not in present]
    pages.mkdir(parents=True, exist_ok=True)
    for old in pages.glob("*.ipynb"):
        if old.stem not in present:
            old.unlink()
    for s in present:
        _write_if_changed(pages / f"{s}.ipynb", (executed / f"{s}.ipynb").read_bytes())
    lines = [
        "# Figures and studies",
        "",
        "One page per notebook of `notebooks/`, as `make figures` executed it "
        "(papermill, into `build/notebooks/`): the figures and the paper-vs-ours table of "
        "each study, shown where the notebook displays them. The same numbers are in "
        "`figures/REPORT.md`, with the CSV files behind every figure beside it.",
        "",
    ]
    if missing:
        lines += [
            "```{note}",
            "Not executed yet, so not shown: "
            + ", ".join(f"`{s}.ipynb`" for s in missing)
            + ". Run `make figures` (or `python -m magcarrier.cli.figures --kernel magcarrier "
            "--only STEM`) and build the site again.",
            "```",
            "",
        ]
    if present:
        lines += ["```{toctree}", ":maxdepth: 1", "", *present, "```", ""]
    _write_if_changed(pages / "index.md", "\n".join(lines))
    return present, missing


# -- tables from the package -----------------------------------------------------------------


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> list[str]:
    return [
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *("| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows),
        "",
    ]


def dataset_columns_markdown(table: str) -> str:
    """The columns of ``data.csv`` (``"run"``) or ``events.csv`` (``"events"``), from the
    recorder's definitions (:data:`~magcarrier.rig.run.dataset.RUN_COLUMNS`,
    :data:`~magcarrier.rig.run.dataset.EVENT_COLUMNS`)."""
    from magcarrier.rig.run.dataset import EVENT_COLUMNS, RUN_COLUMNS

    columns = {"run": RUN_COLUMNS, "events": EVENT_COLUMNS}[table]
    return "\n".join(
        _table(
            ("column", "unit", "what it holds"),
            [(f"`{c.name}`", c.unit, c.description) for c in columns],
        )
    )


def exit_codes_markdown() -> str:
    """The exit codes every sub-command ends with, from :data:`magcarrier.cli.EXIT_CODES`."""
    from magcarrier.cli import EXIT_CODES

    return "\n".join(
        _table(("code", "meaning"), [(str(k), v) for k, v in sorted(EXIT_CODES.items())])
    )


# -- where each public name is documented ------------------------------------------------------


def _private(modname: str) -> bool:
    return any(part.startswith("_") for part in modname.split("."))


@cache
def public_modules() -> tuple[str, ...]:
    """Every public module of the package (no part of its name starts with ``_``)."""
    pkg = importlib.import_module(PACKAGE)
    found = [PACKAGE]
    for info in pkgutil.walk_packages(pkg.__path__, PACKAGE + "."):
        if not _private(info.name):
            found.append(info.name)
    return tuple(found)


def public_packages() -> tuple[str, ...]:
    """The public modules that are packages: the API reference has a page for each."""
    return tuple(m for m in public_modules() if hasattr(importlib.import_module(m), "__path__"))


def _exports(modname: str) -> list[str]:
    return list(getattr(importlib.import_module(modname), "__all__", ()))


@cache
def homes() -> dict[tuple[str, str], str]:
    """``(module, name) → module that documents it`` for every name of every ``__all__``.

    A class or function is documented in the module that defines it (``__module__``), where
    that module is public and exports it; anything else (a constant, a type alias, or an
    object defined in a private module) in the deepest public module that exports the same
    object: a package only re-exports what its modules define.
    """
    listed: dict[int, list[tuple[str, str]]] = {}
    objects: dict[tuple[str, str], Any] = {}
    for mod in public_modules():
        m = importlib.import_module(mod)
        for name in _exports(mod):
            obj = getattr(m, name)
            objects[mod, name] = obj
            listed.setdefault(id(obj), []).append((mod, name))
    out = {}
    for (mod, name), obj in objects.items():
        same = [mn for mn in listed[id(obj)] if mn[1] == name]
        defining = getattr(obj, "__module__", None) if _documents_itself(obj) else None
        if defining is not None and (defining, name) in same:
            out[mod, name] = defining
        else:
            out[mod, name] = max(same, key=lambda mn: (mn[0].count("."), mn[0]))[0]
    return out


def _documents_itself(obj: Any) -> bool:
    return inspect.isclass(obj) or inspect.isfunction(obj) or inspect.isbuiltin(obj)


def _kind(obj: Any) -> str:
    if inspect.isclass(obj):
        return "exception" if issubclass(obj, BaseException) else "class"
    if callable(obj) and not isinstance(obj, type) and hasattr(obj, "__wrapped__"):
        return "function"  # functools.cache/lru_cache wrappers
    if inspect.isfunction(obj) or inspect.isbuiltin(obj):
        return "function"
    return "data"


def _relative(target: str, modname: str) -> str:
    """``target`` as autosummary wants it on the page of ``modname`` (relative below it)."""
    return target[len(modname) + 1 :] if target.startswith(modname + ".") else target


@dataclass(frozen=True)
class ApiEntries:
    """What the API reference shows of a module: its package's page, or its section on its
    package's page (called by the autosummary module template).

    A class, not a function: Sphinx pickles the configuration that holds it and compares it
    with the last build's (two instances are equal, so the comparison does not see a change
    and force a full rebuild).
    """

    def __call__(self, modname: str) -> dict[str, Any]:
        """The entries of the page of ``modname``.

        Parameters
        ----------
        modname : str
            A public module of the package.

        Returns
        -------
        dict
            ``listed``: every name of its ``__all__`` as the dotted path of the module that
            documents it (relative to ``modname`` where below it), for the summary table;
            ``data``, ``functions``, ``classes``, ``exceptions``: the names documented on
            this page (``data`` as ``(name, show the value)``); ``packages``, ``modules``:
            its public subpackages and (plain) modules, relative to it.
        """
        m = importlib.import_module(modname)
        where = homes()
        out: dict[str, Any] = {
            "listed": [],
            "data": [],
            "functions": [],
            "classes": [],
            "exceptions": [],
            "packages": [],
            "modules": [],
        }
        for name in _exports(modname):
            home = where[modname, name]
            out["listed"].append(_relative(f"{home}.{name}", modname))
            if home != modname:
                continue
            obj = getattr(m, name)
            kind = _kind(obj)
            if kind == "data":
                out["data"].append((name, len(repr(obj)) <= LONG_VALUE))
            else:
                out["classes" if kind == "class" else kind + "s"].append(name)
        if hasattr(m, "__path__"):
            for info in sorted(pkgutil.iter_modules(m.__path__), key=lambda i: i.name):
                if not info.name.startswith("_"):
                    out["packages" if info.ispkg else "modules"].append(info.name)
        return out


api_entries = ApiEntries()


def annotation_only_imports() -> dict[str, str]:
    """Names the package imports for annotations only (``if TYPE_CHECKING:``), to their path.

    With ``from __future__ import annotations`` autodoc evaluates a signature's annotations
    in the module's namespace; one of these names makes the evaluation fail, and every name
    of that signature (``Result``, say) is then left as a bare word that several modules
    define. Given as ``autodoc_type_aliases``, they evaluate, and the links go to the right
    objects. Only type names (capitalised) are taken, and none imported from two places:
    the mapping holds for every module, and a function name such as ``plan`` has several
    meanings in the package.
    """
    found: dict[str, set[str]] = {}
    for path in sorted((ROOT / PACKAGE).rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        if "TYPE_CHECKING" not in text:  # no such block: not worth parsing (most modules)
            continue
        for node in ast.walk(ast.parse(text)):
            if not (isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)):
                continue
            for stmt in node.body:
                if isinstance(stmt, ast.ImportFrom) and stmt.module and not stmt.level:
                    for alias in stmt.names:
                        found.setdefault(alias.asname or alias.name, set()).add(
                            f"{stmt.module}.{alias.name}"
                        )
    return {
        name: next(iter(paths))
        for name, paths in found.items()
        if len(paths) == 1 and name[:1].isupper()
    }


# -- hooks ------------------------------------------------------------------------------------


def _generate(app: Sphinx) -> None:
    figures = Path(app.config.magcarrier_figures)
    executed = Path(app.config.magcarrier_executed_notebooks)
    fragments = {
        "claims.md": claims_markdown(figures / "claims.csv"),
        "run_columns.md": dataset_columns_markdown("run"),
        "events_columns.md": dataset_columns_markdown("events"),
        "exit_codes.md": exit_codes_markdown(),
    }
    for name, text in fragments.items():
        _write_if_changed(GENERATED / name, text)
    for stale in set(GENERATED.iterdir()) - {GENERATED / n for n in fragments}:
        stale.unlink()
    # autosummary writes a stub per package but never removes one: a package renamed or
    # removed since the last build (or a module, which has no page of its own) would leave
    # a stub that fails to import or is in no table of contents
    current = set(public_packages())
    for stub in (DOCS / "api" / "generated").glob("*.rst"):
        if stub.stem not in current:
            stub.unlink()
    present, missing = sync_notebooks(ROOT / "notebooks", executed, NOTEBOOK_PAGES)
    logger.info(
        "[magcarrier] %d executed notebooks rendered from %s%s",
        len(present),
        executed,
        f"; not executed yet: {', '.join(missing)}" if missing else "",
    )


_WRAPPED_ROLE = re.compile(r"(:[a-z]+:`~?[\w.]+\.)\n[ \t]*([\w.]+`)")
"""A cross-reference whose dotted target is wrapped at a dot onto the next line."""


def join_wrapped_roles(
    app: Sphinx, what: str, name: str, obj: Any, options: Any, lines: list[str]
) -> None:
    """Rejoin ``:func:`a.b.`` / ``c``` into ``:func:`a.b.c```, as its author meant it.

    Wrapping a long dotted path at a dot reads well in ``help()``, but to reStructuredText
    the target then holds a space (the link goes nowhere), and autosummary, which cuts a
    summary at the first ". ", cuts inside the role and reports broken markup.
    """
    text = "\n".join(lines)
    joined = _WRAPPED_ROLE.sub(r"\1\2", text)
    if joined != text:
        lines[:] = joined.split("\n")


def _type_aliases(app: Sphinx, config: Any) -> None:
    config.autodoc_type_aliases = {**annotation_only_imports(), **config.autodoc_type_aliases}


def setup(app: Sphinx) -> dict[str, Any]:
    app.connect("config-inited", _type_aliases)
    app.connect("autodoc-process-docstring", join_wrapped_roles, priority=400)
    app.add_config_value("magcarrier_figures", str(ROOT / "figures"), "env", str)
    app.add_config_value(
        "magcarrier_executed_notebooks", str(ROOT / "build" / "notebooks"), "env", str
    )
    # before autosummary's own builder-inited hook (priority 500) reads the sources
    app.connect("builder-inited", _generate, priority=400)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
