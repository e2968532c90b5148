"""Where magcarrier finds its files: the source checkout first, else the installed package.

In a source checkout (``pip install -e .``, ``make figures``) the repository's own
folders are used, so ``data/`` stays the place users edit: ``data/scenes``,
``data/gains`` and ``rig/protocol``. An installed wheel carries copies of the same
files as package data under ``magcarrier/_data/`` (copied at build time by
``setup.py``), read with :mod:`importlib.resources`, so ``magcarrier plan paper``
works from any directory.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

__all__ = ["DATA_KINDS", "PACKAGE_DIR", "RIG_GAINS_FILE", "data_dir", "source_root"]

#: The package's own folder.
PACKAGE_DIR = Path(__file__).resolve().parent

#: Kind of shipped data → its folder in a source checkout, relative to the repository root.
DATA_KINDS: dict[str, str] = {
    "scenes": "data/scenes",
    "gains": "data/gains",
    "protocol": "rig/protocol",
    "brightfield": "data/brightfield",
}


def source_root() -> Path | None:
    """Root of the source checkout this package runs from, or None when installed.

    Returns
    -------
    Path or None
        The folder holding ``pyproject.toml`` and ``magcarrier/`` (the repository),
        when the package is imported from a checkout; None for an installed wheel.

    Examples
    --------
    >>> root = source_root()
    >>> root is None or (root / "pyproject.toml").is_file()
    True
    """
    root = PACKAGE_DIR.parent
    if (root / "pyproject.toml").is_file() and (root / "data").is_dir():
        return root
    return None


def data_dir(kind: str) -> Path:
    """Folder of one kind of shipped data.

    Parameters
    ----------
    kind : {"scenes", "gains", "protocol", "brightfield"}
        Which data.

    Returns
    -------
    Path
        ``<repository>/<DATA_KINDS[kind]>`` in a source checkout, else the package
        data folder ``magcarrier/_data/<kind>`` (through :func:`importlib.resources.files`).

    Raises
    ------
    ValueError
        For an unknown ``kind``.

    Examples
    --------
    >>> (data_dir("scenes") / "paper.toml").is_file()
    True
    """
    if kind not in DATA_KINDS:
        raise ValueError(f"kind must be one of {sorted(DATA_KINDS)}, got {kind!r}")
    root = source_root()
    if root is not None:
        return root / DATA_KINDS[kind]
    return Path(str(files("magcarrier") / "_data" / kind))


RIG_GAINS_FILE = data_dir("gains") / "rig.json"
"""The rig's default gains (``data/gains/rig.json``; how they were chosen: ``data/gains/README.md``),
read by :mod:`magcarrier.rig.run.session`; named here so that what only names the file (the
MPC rig study, the ``magcarrier mpc`` command) does not import the rig's control loop."""
