"""The checks an experiment's ``Params`` repeats, named once.

Most experiments' ``__post_init__`` asks the same three things of its fields: a
distance, time or current is finite and > 0 (or ≥ 0), a count of samples, seeds or
repeats is an integer with a least value, and a mode string is one of a few choices.
:func:`check_fields` asks them by field name, raising
:class:`~magcarrier.validation.ParameterError` (the field, its value and the valid
range) like the single checks of :mod:`magcarrier.validation`; a check particular to
one experiment (``roi_half <= reservoir_half``, an increasing pair) stays beside it.

Examples
--------
>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class Params:
...     z_max: float = 0.05
...     n_axis: int = 51
...     model: str = "paper"
...
...     def __post_init__(self) -> None:
...         check_fields(self, positive=("z_max",), counts={"n_axis": 2},
...                      choices={"model": ("paper", "full")})
>>> Params(n_axis=1)
Traceback (most recent call last):
...
magcarrier.exceptions.ParameterError: n_axis = 1 is out of range: must be an integer in [2, inf]
>>> Params(model="exact")
Traceback (most recent call last):
...
magcarrier.exceptions.ParameterError: model = 'exact' is out of range: must be 'paper' or 'full'
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from magcarrier.validation import require, require_int, require_positive

__all__ = ["check_fields"]


def check_fields(
    params: Any,
    *,
    positive: Iterable[str] = (),
    nonnegative: Iterable[str] = (),
    counts: Mapping[str, int | tuple[int, int]] | None = None,
    choices: Mapping[str, Sequence[Any]] | None = None,
) -> None:
    """Check fields of ``params`` by name (call it from ``Params.__post_init__``).

    The groups are checked in the order of the arguments, the fields of a group in the
    order given.

    Parameters
    ----------
    params : object
        The parameters (a frozen dataclass); the fields are read with ``getattr``.
    positive : iterable of str
        Fields that must be finite and > 0.
    nonnegative : iterable of str
        Fields that must be finite and >= 0.
    counts : mapping of str to int or (int, int), optional
        Integer fields → their least value, or ``(least, greatest)``.
    choices : mapping of str to sequence, optional
        Fields → the values they may take (``model`` → ``("paper", "full")``).

    Raises
    ------
    ParameterError
        Naming the first field that fails, its value and the valid range.
    """
    for name in positive:
        require_positive(name, getattr(params, name))
    for name in nonnegative:
        require_positive(name, getattr(params, name), allow_zero=True)
    for name, bounds in (counts or {}).items():
        lo, hi = bounds if isinstance(bounds, tuple) else (bounds, None)
        require_int(name, getattr(params, name), minimum=lo, maximum=hi)
    for name, allowed in (choices or {}).items():
        value = getattr(params, name)
        require(value in allowed, name, value, _one_of(allowed))


def _one_of(allowed: Sequence[Any]) -> str:
    """``"'paper' or 'full'"``; ``"'a', 'b' or 'c'"`` for more."""
    names = [repr(a) for a in allowed]
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} or {names[-1]}"
