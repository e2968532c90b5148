"""Sphinx hooks that make the site's build faster without changing a byte of what it writes.

Measured on the full site (about 2,900 documented objects, a serial build under cProfile),
four places repeated work that gives the same result each time:

* numpydoc's ``autodoc-process-signature`` listener parses every docstring a second time,
  looking for a ``Signature`` section (a convention for compiled functions) that no
  docstring of the package has: disconnected (:func:`without_numpydoc_signatures`);
* numpydoc builds a jinja environment and compiles its docstring template for each of
  about 2,600 docstrings: compiled once per builder (:func:`numpydoc_template_once`);
* the Python domain resolves each type in a signature (``float``, ``numpy.ndarray``, …) in
  its "fuzzy" mode, and each name it does not hold (every type from outside the package)
  costs a scan of all its objects, up to three times (class, then data, then attribute):
  about 24,000 scans of 3,000 names. :class:`IndexedPythonDomain` answers "no object ends
  in this name" from a set of the objects' last name components and otherwise leaves the
  search to Sphinx;
* autodoc reads each function's source three times (twice to keep its defaults as written,
  ``autodoc_preserve_defaults``; once for type comments), and :func:`inspect.getsource`
  tokenizes the function's lines again each time: remembered (:func:`getsource_once`).

:func:`setup` applies all four; ``docs/conf.py`` lists this extension after numpydoc.
"""

from __future__ import annotations

import inspect
from typing import Any

from sphinx.application import Sphinx
from sphinx.domains.python import PythonDomain

__all__ = [
    "IndexedPythonDomain",
    "getsource_once",
    "numpydoc_template_once",
    "setup",
    "without_numpydoc_signatures",
]


def without_numpydoc_signatures(app: Sphinx) -> None:
    """Disconnect numpydoc's ``autodoc-process-signature`` listener, and no other.

    autodoc's signatures, read from the objects themselves, stand.
    """
    from numpydoc.numpydoc import mangle_signature

    for listener in list(app.events.listeners["autodoc-process-signature"]):
        if listener.handler is mangle_signature:
            app.disconnect(listener.id)


def numpydoc_template_once() -> None:
    """Let numpydoc compile its docstring template once per builder, not once per docstring.

    The function :func:`numpydoc.numpydoc.mangle_docstrings` calls
    (``numpydoc.numpydoc.get_doc_object``) is replaced by one that lets numpydoc make the
    template at its first call for a builder and hands that template to numpydoc's own
    rendering (``get_doc_object_orig`` with numpydoc's Sphinx classes) afterwards, so what
    is rendered is numpydoc's. A second call changes nothing.
    """
    from numpydoc import docscrape_sphinx as ds
    from numpydoc import numpydoc as nd

    if getattr(nd.get_doc_object, "compiles_once", False):
        return
    first_call = ds.get_doc_object
    compiled: dict[int, tuple[Any, Any]] = {}  # id(builder) -> (builder, template)

    def get_doc_object(
        obj: Any, what: Any = None, doc: Any = None, config: Any = None, builder: Any = None
    ) -> Any:
        config = {} if config is None else config
        held = compiled.get(id(builder))
        if held is None or held[0] is not builder:
            result = first_call(obj, what=what, doc=doc, config=config, builder=builder)
            compiled[id(builder)] = (builder, config["template"])
            return result
        config["template"] = held[1]
        return ds.get_doc_object_orig(
            obj,
            what=what,
            doc=doc,
            config=config,
            class_doc=ds.SphinxClassDoc,
            func_doc=ds.SphinxFunctionDoc,
            obj_doc=ds.SphinxObjDoc,
        )

    get_doc_object.compiles_once = True  # type: ignore[attr-defined]
    nd.get_doc_object = get_doc_object


def _source_key(obj: Any) -> Any:
    """What :func:`inspect.getsource`'s answer for ``obj`` depends on: the code object of the
    function it reads (decorators' wrappers unwrapped, as it does: their own code object is
    shared by every function they wrap), else the object itself (a class, a module)."""
    obj = inspect.unwrap(obj)
    obj = getattr(obj, "__func__", obj)  # a method: its function
    code = getattr(obj, "__code__", None)
    return obj if code is None else code


def getsource_once() -> None:
    """Let :func:`inspect.getsource` read each function's or class's source once per process.

    The replacement remembers each answer by :func:`_source_key` and asks the original for
    what it has not seen, for what it cannot key (an unhashable object) and for each failure,
    which it does not remember (the original's exception reaches the caller). The sources
    do not change during a build. A second call changes nothing.
    """
    if getattr(inspect.getsource, "remembers", False):
        return
    first = inspect.getsource
    seen: dict[Any, str] = {}

    def getsource(obj: Any) -> str:
        try:
            key = _source_key(obj)
            return seen[key]
        except KeyError:
            seen[key] = text = first(obj)
            return text
        except (TypeError, ValueError):  # unhashable, or a cycle of __wrapped__
            return first(obj)

    getsource.__doc__ = first.__doc__
    getsource.remembers = True  # type: ignore[attr-defined]
    inspect.getsource = getsource


class IndexedPythonDomain(PythonDomain):
    """Sphinx's Python domain, told in one set lookup when a fuzzy search cannot match.

    In its "refspecific" mode :meth:`PythonDomain.find_obj` tries ``module.class.name``,
    ``module.name`` and ``name``, then every object whose full name ends in ``.name``.
    Each of those names has the last dotted component of ``name`` as its own last
    component, so when no object has that last component the search finds nothing. The set
    of last components is rebuilt whenever the number of objects has changed; every other
    search is Sphinx's, unchanged.
    """

    _tails: frozenset[str] = frozenset()
    _tails_of: int = -1

    def find_obj(
        self,
        env: Any,
        modname: str,
        classname: str,
        name: str,
        type: str | None,
        searchmode: int = 0,
    ) -> list[tuple[str, Any]]:
        """:meth:`PythonDomain.find_obj`, answered at once where it can only be empty."""
        if searchmode == 1:
            objects = self.objects
            if self._tails_of != len(objects):
                self._tails = frozenset(o.rpartition(".")[2] for o in objects)
                self._tails_of = len(objects)
            tail = name.removesuffix("()").rpartition(".")[2]
            if tail and tail not in self._tails:
                return []
        return super().find_obj(env, modname, classname, name, type, searchmode)


def setup(app: Sphinx) -> dict[str, Any]:
    """Apply the four changes (numpydoc must be set up before this extension)."""
    without_numpydoc_signatures(app)
    numpydoc_template_once()
    getsource_once()
    app.add_domain(IndexedPythonDomain, override=True)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
