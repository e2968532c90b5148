"""Docstring conventions of the public API (after python-control's ``test_docstrings``).

Every function and class named in a curated ``__all__`` (``magcarrier`` and its layer
packages) has a numpydoc docstring whose ``Parameters`` section names each of its
arguments (``self`` and ``*args`` aside; a class is checked against its constructor, and
may list them under ``Attributes``, see :func:`documented`).
The docstrings are parsed with :mod:`numpydoc.docscrape`, the parser numpydoc's own
Sphinx extension uses, so a section it cannot read counts as missing.
"""

from __future__ import annotations

import importlib
import inspect

import pytest

docscrape = pytest.importorskip("numpydoc.docscrape")

#: The packages whose ``__all__`` is the curated public API.
PACKAGES = (
    "magcarrier",
    "magcarrier.physics",
    "magcarrier.planning",
    "magcarrier.control",
    "magcarrier.vision",
    "magcarrier.rig",
    "magcarrier.reporting",
    "magcarrier.plotting",
    "magcarrier.cli",
)


def public_objects() -> dict[str, object]:
    """``"package.name"`` → object, for every function and class in the curated ``__all__``s."""
    out: dict[str, object] = {}
    for pkg in PACKAGES:
        module = importlib.import_module(pkg)
        for name in module.__all__:
            obj = getattr(module, name)
            if inspect.isclass(obj) or inspect.isfunction(obj):
                out[f"{pkg}.{name}"] = obj
    return out


OBJECTS = public_objects()

#: Known gaps (none today); strict, so a fixed one fails
#: here until it is removed from this list.
KNOWN_GAPS: frozenset[str] = frozenset()


def arguments(obj: object) -> list[str]:
    """Names a caller passes: the signature without ``self``/``cls`` and ``*args``."""
    target = obj
    if inspect.isclass(obj):
        if issubclass(obj, BaseException):
            return []  # exceptions take the message, documented by the class itself
        target = obj.__init__
        if not inspect.isfunction(target):
            return []  # ``object.__init__`` or a builtin's (``dict``): nothing of ours
    try:
        sig = inspect.signature(target)
    except (TypeError, ValueError):  # pragma: no cover - builtins without a signature
        return []
    names = []
    for p in sig.parameters.values():
        if p.name in ("self", "cls") or p.kind is p.VAR_POSITIONAL:
            continue
        names.append(f"**{p.name}" if p.kind is p.VAR_KEYWORD else p.name)
    return names


def documented(obj: object) -> set[str]:
    """Parameter names listed in the numpydoc ``Parameters`` (or ``Other Parameters``) section.

    A class may list its constructor's arguments under ``Attributes`` instead: the
    result dataclasses (``SimResult``, ``Metrics``, ``CubicFit``...) are built by the
    library and read by the user, and numpydoc documents what is read as attributes.
    """
    doc = inspect.getdoc(obj) or ""
    parsed = docscrape.NumpyDocString(doc)
    sections = ["Parameters", "Other Parameters"]
    if inspect.isclass(obj):
        sections.append("Attributes")
    names: set[str] = set()
    for section in sections:
        for param in parsed[section]:
            for name in param.name.split(","):
                name = name.strip()
                names |= {name, name.lstrip("*"), f"**{name.lstrip('*')}"}
    return names


@pytest.mark.parametrize("qualname", sorted(OBJECTS))
def test_has_a_docstring(qualname):
    doc = inspect.getdoc(OBJECTS[qualname])
    assert doc and doc.strip(), f"{qualname} has no docstring"


@pytest.mark.parametrize(
    "qualname",
    [
        pytest.param(q, marks=pytest.mark.xfail(strict=True, reason="known gap"))
        if q in KNOWN_GAPS
        else q
        for q in sorted(OBJECTS)
    ],
)
def test_parameters_section_names_every_argument(qualname):
    obj = OBJECTS[qualname]
    args = arguments(obj)
    if not args:
        return
    missing = [a for a in args if a not in documented(obj)]
    where = inspect.getsourcefile(obj) or "?"
    assert not missing, (
        f"{qualname} ({where}): Parameters section does not name {missing} (signature: {args})"
    )


def test_checker_reads_grouped_names_and_flags_omissions():
    def good(a, b, *args, c=1, **kwargs):
        """Do.

        Parameters
        ----------
        a, b : float
            Two.
        c : int
            One.
        **kwargs
            More.
        """

    def bad(a, b):
        """Do.

        Parameters
        ----------
        a : float
            One.
        """

    assert [x for x in arguments(good) if x not in documented(good)] == []
    assert [x for x in arguments(bad) if x not in documented(bad)] == ["b"]
