"""Row labels of controller metrics: one quantity, one label.

The same metric of the same controller is reported by several sections (the ablation,
the MPC comparison, the adaptation study, the robustness sweep) from different set-ups:
another gain set, another plant prior or number of draws, another path, speed or
meniscus, so the numbers differ. A label built here names every one of them, each in a
fixed place::

    <metric>, <controller> [<gain set>]; <plant>; <where>
    <metric>, <controller> [<gain set>] − <controller> [<gain set>]; <plant>; <where>

(a paired difference, or with ``/`` a ratio). No field may hold ``;``, ``[`` or ``]``, the
metric no ``,`` either, so :meth:`SetupLabel.parse` reads every field back from the text:
two labels are equal only when all their fields are (``tests/test_labels.py``).

A plant prior is named once in a section's notes (:func:`prior_note`, its definition
computed from the :class:`~magcarrier.control.plant_draws.PlantPrior`) and by its short
name in the labels (:func:`prior_name`, :func:`draws_text`).

Examples
--------
>>> arm = Arm("A-NPID", gain_file("tuned"))
>>> setup_label("mean SSE", arm, draws_text(DEFAULT_PRIOR, 20),
...             where_text("wall_goal", 44e-6, meniscus=True))
'mean SSE, A-NPID [anpid_tuned.json]; default prior, 20 draws; wall_goal path at 44 µm/s, meniscus on'
>>> pid = Arm(display_name("pid"), gain_file("tuned", "pid"))
>>> setup_label("paired SSE difference", (arm, pid), "paper model, 5 noise seeds", "nominal")
'paired SSE difference, A-NPID [anpid_tuned.json] − PID [linear part of anpid_tuned.json]; paper model, 5 noise seeds; nominal'
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from magcarrier.control.plant_draws import PlantPrior
from magcarrier.validation import ParameterError, require, require_int

if TYPE_CHECKING:  # pragma: no cover
    from magcarrier.reporting.report import Row

__all__ = [
    "DEFAULT_PRIOR",
    "DIFFERENCE",
    "DISPLAY_NAMES",
    "RATIO",
    "Arm",
    "SetupLabel",
    "display_name",
    "draws_text",
    "gain_file",
    "merge_same",
    "prior_name",
    "prior_note",
    "setup_label",
    "where_text",
]

DISPLAY_NAMES = {"pid": "PID", "npid": "NPID", "anpid": "A-NPID", "mpc": "MPC"}
"""Controller kind (as the studies and gain files name it) → its name in the report."""

DEFAULT_PRIOR = "default prior"
"""Short name of :class:`~magcarrier.control.plant_draws.PlantPrior` ``()`` in labels."""

DIFFERENCE = " − "
"""Between the arms of a paired difference (a minus sign, U+2212)."""

RATIO = " / "
"""Between the arms of a ratio."""

_FORBIDDEN = (";", "[", "]")
"""Characters no field may hold: they delimit the fields (see the module docstring)."""

_ARM = re.compile(r"(?P<controller>[^\[\];]+) \[(?P<gains>[^\[\];]+)\]")


def _field(name: str, value: str, *, comma: bool = True) -> None:
    """Raise unless ``value`` is a non-empty, stripped string without a delimiter."""
    bad = _FORBIDDEN if comma else (*_FORBIDDEN, ",")
    require(
        isinstance(value, str) and value != "" and value == value.strip(),
        name,
        value,
        "a non-empty string without leading or trailing spaces",
    )
    require(
        not any(c in value for c in bad),
        name,
        value,
        "text without " + ", ".join(repr(c) for c in bad),
    )


@dataclass(frozen=True)
class Arm:
    """One controller of a label and its gain set.

    Parameters
    ----------
    controller : str
        Display name (:func:`display_name`, or a study's cell name such as
        ``"A-NPID (MIT)"``).
    gains : str
        The gain set: a gain file (:func:`gain_file`), ``"hand gains"``, ``"defaults"`` …

    Raises
    ------
    ParameterError
        When either is empty, padded with spaces, or holds ``;``, ``[`` or ``]``.
    """

    controller: str
    gains: str

    def __post_init__(self) -> None:
        _field("controller", self.controller)
        _field("gains", self.gains)

    @property
    def text(self) -> str:
        """``"<controller> [<gains>]"``."""
        return f"{self.controller} [{self.gains}]"


@dataclass(frozen=True)
class SetupLabel:
    """A controller metric's label: the metric, the controllers with their gain sets, the
    plant and where it was measured.

    Parameters
    ----------
    metric : str
        The statistic and metric, e.g. ``"mean ISE"``, ``"failed runs"`` (no ``,``).
    arms : tuple of Arm
        One controller, or two or more for a difference or ratio.
    plant : str
        The plant: a prior and its draws (:func:`draws_text`), or a model and its noise
        seeds (``"paper model, 20 noise seeds"``).
    where : str
        Path, speed and meniscus (:func:`where_text`), or what else fixes the runs.
    op : str
        :data:`DIFFERENCE` or :data:`RATIO` between the arms (only :data:`DIFFERENCE`
        for one arm, where it is not printed).

    Raises
    ------
    ParameterError
        On an empty or padded field, a delimiter in a field, no arm, or another ``op``.
    """

    metric: str
    arms: tuple[Arm, ...]
    plant: str
    where: str
    op: str = DIFFERENCE

    def __post_init__(self) -> None:
        _field("metric", self.metric, comma=False)
        require(
            isinstance(self.arms, tuple)
            and len(self.arms) >= 1
            and all(isinstance(a, Arm) for a in self.arms),
            "arms",
            self.arms,
            "a non-empty tuple of Arm",
        )
        _field("plant", self.plant)
        _field("where", self.where)
        require(self.op in (DIFFERENCE, RATIO), "op", self.op, f"{DIFFERENCE!r} or {RATIO!r}")
        require(
            len(self.arms) > 1 or self.op == DIFFERENCE,
            "op",
            self.op,
            f"{DIFFERENCE!r} for one arm (a ratio needs two)",
        )

    @property
    def text(self) -> str:
        """The label as the report prints it (module docstring)."""
        arms = self.op.join(a.text for a in self.arms)
        return f"{self.metric}, {arms}; {self.plant}; {self.where}"

    @classmethod
    def parse(cls, text: str) -> SetupLabel:
        """Read a label's fields back from its text (the inverse of :attr:`text`).

        Parameters
        ----------
        text : str
            A label as :attr:`text` writes it.

        Returns
        -------
        SetupLabel

        Raises
        ------
        ParameterError
            When ``text`` is not of that form.
        """
        parts = text.split("; ")
        require(len(parts) == 3, "label", text, "'<metric>, <arms>; <plant>; <where>'")
        head, plant, where = parts
        metric, sep, rest = head.partition(", ")
        require(sep != "", "label", text, "'<metric>, <arms>; …'")
        arms, op, pos = [], DIFFERENCE, 0
        while True:
            m = _ARM.match(rest, pos)
            if m is None:
                raise ParameterError("label", text, "arms of the form '<controller> [<gains>]'")
            arms.append(Arm(m["controller"], m["gains"]))
            pos = m.end()
            if pos == len(rest):
                break
            sep = rest[pos : pos + len(DIFFERENCE)]
            require(
                sep in (DIFFERENCE, RATIO) and (len(arms) == 1 or sep == op),
                "label",
                text,
                f"arms joined by one of {DIFFERENCE!r}, {RATIO!r}",
            )
            op, pos = sep, pos + len(sep)
        return cls(metric, tuple(arms), plant, where, op)


def setup_label(
    metric: str, arms: Arm | Sequence[Arm], plant: str, where: str, *, op: str = DIFFERENCE
) -> str:
    """The label of a controller metric (:class:`SetupLabel`'s text).

    Parameters
    ----------
    metric : str
        Statistic and metric, e.g. ``"mean ISE"``.
    arms : Arm or sequence of Arm
        The controller, or the controllers of a difference (``a − b``) or ratio.
    plant : str
        The plant and how many draws or seeds.
    where : str
        Path, speed, meniscus.
    op : str
        :data:`DIFFERENCE` or :data:`RATIO`.

    Returns
    -------
    str

    Raises
    ------
    ParameterError
        As :class:`SetupLabel`.
    """
    arms = (arms,) if isinstance(arms, Arm) else tuple(arms)
    return SetupLabel(metric, arms, plant, where, op).text


def display_name(kind: str) -> str:
    """A controller kind's name in the report (:data:`DISPLAY_NAMES`).

    Parameters
    ----------
    kind : str
        ``"pid"``, ``"npid"``, ``"anpid"`` or ``"mpc"``.

    Returns
    -------
    str
        E.g. ``"A-NPID"``.

    Raises
    ------
    ParameterError
        For another kind.
    """
    require(kind in DISPLAY_NAMES, "kind", kind, f"one of {tuple(DISPLAY_NAMES)}")
    return DISPLAY_NAMES[kind]


def gain_file(name: str, kind: str = "anpid") -> str:
    """The gain set of :func:`magcarrier.analysis.gain_sets.gain_set` in a label.

    Parameters
    ----------
    name : str
        The set (``"hand"``, ``"tuned"`` …: ``data/gains/anpid_<name>.json``).
    kind : {"anpid", "pid"}
        ``"pid"``: the file's linear part, as a PID runs it.

    Returns
    -------
    str
        ``"anpid_<name>.json"`` or ``"linear part of anpid_<name>.json"``.

    Raises
    ------
    ParameterError
        For another kind.
    """
    require(kind in ("anpid", "pid"), "kind", kind, "'anpid' or 'pid'")
    file = f"anpid_{name}.json"
    return file if kind == "anpid" else f"linear part of {file}"


def prior_name(prior: PlantPrior | str, other: str) -> str:
    """The short name of a plant prior in labels.

    Parameters
    ----------
    prior : PlantPrior or str
        The prior, or its :meth:`~magcarrier.control.plant_draws.PlantPrior.describe`.
    other : str
        The name of a prior that is not the default (e.g. ``"ablation prior"``).

    Returns
    -------
    str
        :data:`DEFAULT_PRIOR` for ``PlantPrior()``, else ``other``.
    """
    default = PlantPrior()
    same = prior == default if isinstance(prior, PlantPrior) else prior == default.describe()
    return DEFAULT_PRIOR if same else other


def prior_note(name: str, prior: PlantPrior | str) -> str:
    """The definition of a named prior, for a section's notes.

    Parameters
    ----------
    name : str
        Its short name (:func:`prior_name`).
    prior : PlantPrior or str
        The prior, or its description.

    Returns
    -------
    str
        E.g. ``"*default prior*: force error U[-30 %, +30 %], …"``.
    """
    text = prior.describe() if isinstance(prior, PlantPrior) else prior
    return f"*{name}*: {text}"


def draws_text(
    name: str, n: int, seed: int = 0, *, used: int | None = None, which: str = ""
) -> str:
    """A label's plant: ``n`` draws from the prior ``name``, or ``used`` of them.

    Parameters
    ----------
    name : str
        The prior's short name (:func:`prior_name`).
    n : int
        Number of draws (>= 1).
    seed : int
        Seed of the draws (>= 0); named unless 0.
    used : int, optional
        Of the ``n`` draws, how many the number is over (0 … n; None: all).
    which : str
        Which those are (e.g. ``"the PID did not fail"``), with ``used``.

    Returns
    -------
    str
        E.g. ``"default prior, 20 draws"``, ``"default prior, 20 draws, draw seed 3"``,
        ``"default prior, 9 of 20 draws the PID did not fail"``.

    Raises
    ------
    ParameterError
        On ``n`` < 1, ``seed`` < 0 or ``used`` outside 0 … n.
    """
    require_int("n", n, minimum=1)
    require_int("seed", seed, minimum=0)
    count = f"{n} draws"
    if used is not None:
        require_int("used", used, minimum=0, maximum=n)
        count = f"{used} of {n} draws" + (f" {which}" if which else "")
    return f"{name}, {count}" + (f", draw seed {seed}" if seed else "")


def where_text(scene: str, speed: float | Sequence[float], *, meniscus: bool | None = None) -> str:
    """A label's place: path, speed and, when given, the meniscus.

    Parameters
    ----------
    scene : str
        Shipped scene whose planned path is the reference (several: joined by ``/``).
    speed : float or sequence of float
        Average reference speed, m/s (each > 0; several pooled runs: joined by ``/``).
    meniscus : bool, optional
        The wall meniscus on or off (None: not stated).

    Returns
    -------
    str
        E.g. ``"paper path at 1000 µm/s, no meniscus"``, ``"straight path at 500/1000 µm/s"``.

    Raises
    ------
    ParameterError
        On no speed, or a speed that is not > 0.
    """
    speeds = (speed,) if isinstance(speed, int | float) else tuple(speed)
    require(
        len(speeds) >= 1 and all(v > 0 for v in speeds), "speed", speed, "> 0 m/s, at least one"
    )
    text = f"{scene} path at {'/'.join(f'{v * 1e6:g}' for v in speeds)} µm/s"
    if meniscus is None:
        return text
    return text + (", meniscus on" if meniscus else ", no meniscus")


def merge_same(rows: Iterable[Row]) -> list[Row]:
    """One row per label: rows of one label (the same set-up, so the same runs) merged into
    the first, its item naming every item they came from.

    A study may run one set-up under two of its tests (the MPC, which takes no gain set, on
    two paths that differ only in the other controllers' gains): the label says it is one
    quantity, and the report prints it once.

    Parameters
    ----------
    rows : iterable of Row

    Returns
    -------
    list of Row
        In the order of each label's first row.

    Raises
    ------
    ParameterError
        When rows of one label hold different values or units: the label fails to name
        what separates them.
    """
    out: dict[str, Row] = {}
    for r in rows:
        first = out.get(r.quantity)
        if first is None:
            out[r.quantity] = r
            continue
        require(
            (first.ours, first.unit) == (r.ours, r.unit),
            "rows",
            r.quantity,
            f"one value per label (it holds {first.ours!r} {first.unit} and {r.ours!r} {r.unit})",
        )
        if r.item not in first.item.split(", "):
            out[r.quantity] = replace(first, item=f"{first.item}, {r.item}")
    return list(out.values())
