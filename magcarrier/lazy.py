"""Public names loaded on first access (PEP 562), shared by the package's public faces.

``magcarrier`` and ``magcarrier.rig`` each offer a few everyday names whose modules pull
in heavy dependencies (scipy, OpenCV, pyserial, filterpy). Importing those modules
eagerly would make every ``import magcarrier.…``, the command's start-up and reading a
dataset pay for all of them, so the names resolve on first access instead, through the
two module-level hooks :func:`lazy_exports` builds.

Examples
--------
>>> import types
>>> pkg = types.ModuleType("demo")
>>> pkg.__getattr__, pkg.__dir__ = lazy_exports(pkg, {"sqrt": "math"})
>>> pkg.sqrt(9.0)
3.0
>>> "sqrt" in vars(pkg)  # cached after the first access
True
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from types import ModuleType

__all__ = ["lazy_exports"]


def lazy_exports(
    package: ModuleType | str, names: Mapping[str, str]
) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """Module ``__getattr__`` and ``__dir__`` that import ``names`` on first access.

    Parameters
    ----------
    package : module or str
        The module whose attributes these are (or its name in :data:`sys.modules`).
    names : mapping of str to str
        Public name → dotted name of the module that defines it.

    Returns
    -------
    getattr_, dir_ : callable
        Assign them to the package's ``__getattr__`` and ``__dir__``. A resolved name is
        stored in the package's namespace, so later accesses do not call the hook.
    """
    import sys

    def _module() -> ModuleType:
        return sys.modules[package] if isinstance(package, str) else package

    def __getattr__(name: str) -> object:
        module = names.get(name)
        if module is None:
            raise AttributeError(f"module {_module().__name__!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        setattr(_module(), name, value)  # later accesses skip this function
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(_module()), *names})

    return __getattr__, __dir__
