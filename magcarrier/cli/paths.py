"""Where the sub-commands write: output files and folders checked before any work, and one
line saying where each file went (this module is not a sub-command).

One rule for every command:

* an output **file** (``plan --plot``, ``simulate --trace``, ``rig replay --plot``,
  ``rig calibrate --output``/``--plot``) must be a file name with one of the suffixes the
  option writes; a folder there is an error naming the option (never a sibling file
  beside it);
* an output **folder** (``sweep --out``, ``rig run --out``) must not be a file;
* a missing parent folder is created, the same way everywhere, and the line that says
  where the command wrote (:func:`report_written`) names the folders it created;
* anything in the way (a file where a folder is needed, a folder that cannot be written)
  is refused at once, before the command plans, simulates or drives anything.

Outside a source checkout, ``rig run`` and ``rig calibrate`` write their datasets under
the user data folder :func:`user_rig_dir` (``$XDG_DATA_HOME/magcarrier/rig``, by default
``~/.local/share/magcarrier/rig``) instead of ``./data/rig`` wherever the user stands.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from magcarrier.exceptions import CommandError

__all__ = [
    "CSV",
    "JSON",
    "PLOT",
    "RIG_OUT_CHECKOUT",
    "check_output_file",
    "check_output_folder",
    "default_rig_out",
    "prepare_parent",
    "report_written",
    "rig_out",
    "user_rig_dir",
]

PLOT = (".png", ".pdf", ".svg")
"""Suffixes of a figure option (the formats matplotlib writes without extra packages)."""

CSV = (".csv",)
"""Suffix of a table option."""

JSON = (".json",)
"""Suffix of a calibration file option."""

RIG_OUT_CHECKOUT = "data/rig"
"""Default folder of the rig datasets in a source checkout (relative to the current folder)."""


def _missing_parents(path: Path) -> list[Path]:
    """The ancestors of ``path`` that do not exist yet, outermost first."""
    missing = []
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        missing.append(parent)
        parent = parent.parent
    return missing[::-1]


def _check_ancestors(flag: str, path: Path) -> None:
    """Refuse ``path`` when the nearest existing ancestor is a file or not writable."""
    anchor = path.parent
    while not anchor.exists() and anchor != anchor.parent:
        anchor = anchor.parent
    if not anchor.is_dir():
        raise CommandError(f"{flag} {path}: {anchor} is a file, not a folder")
    if not os.access(anchor, os.W_OK | os.X_OK):
        raise CommandError(f"{flag} {path}: folder {anchor} is not writable")


def check_output_file(flag: str, path: str | Path, suffixes: tuple[str, ...]) -> Path:
    """An output file named on the command line, checked before the command does any work.

    Parameters
    ----------
    flag : str
        The option as the user types it (``"--plot"``), named in every error.
    path : str or Path
        The file to write.
    suffixes : tuple of str
        Accepted suffixes (lower case, with the dot): :data:`PLOT`, :data:`CSV`, :data:`JSON`.

    Returns
    -------
    Path
        ``path``, unchanged (missing parent folders are created when the file is written,
        see :func:`report_written`).

    Raises
    ------
    CommandError
        Exit code 2 when ``path`` is a folder, lacks one of ``suffixes``, or lies below a
        file or an unwritable folder.

    Examples
    --------
    >>> check_output_file("--plot", "fig.png", PLOT)
    PosixPath('fig.png')
    >>> check_output_file("--trace", "run.txt", CSV)
    Traceback (most recent call last):
    ...
    magcarrier.exceptions.CommandError: --trace run.txt: expected a file name ending in .csv
    """
    p = Path(path)
    allowed = " or ".join(suffixes)
    if p.is_dir():
        raise CommandError(
            f"{flag} {path}: is a folder, expected a file name ending in {allowed} "
            f"(e.g. {p / ('out' + suffixes[0])})"
        )
    if p.suffix.lower() not in suffixes:
        raise CommandError(f"{flag} {path}: expected a file name ending in {allowed}")
    _check_ancestors(flag, p)
    return p


def check_output_folder(flag: str, path: str | Path) -> Path:
    """An output folder named on the command line, checked before any work.

    Parameters
    ----------
    flag : str
        The option (``"--out"``).
    path : str or Path
        The folder (created by the command when it writes).

    Returns
    -------
    Path

    Raises
    ------
    CommandError
        Exit code 2 when ``path`` is a file, or lies below a file or an unwritable folder.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise CommandError(f"{flag} {path}: is a file, expected a folder")
    if not p.exists():
        _check_ancestors(flag, p / "x")
    elif not os.access(p, os.W_OK | os.X_OK):
        raise CommandError(f"{flag} {path}: folder {p} is not writable")
    return p


def prepare_parent(path: str | Path) -> list[Path]:
    """Create the missing parent folders of ``path``; return those created (outermost first).

    Parameters
    ----------
    path : str or Path
        A file about to be written.
    """
    created = _missing_parents(Path(path))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return created


def report_written(what: str, path: str | Path, created: list[Path] | None = None) -> None:
    """Say on stderr where the command wrote ``what`` (one line), and which folders it made.

    stdout keeps the command's result (text or ``--json``); this line is beside it.

    Parameters
    ----------
    what : str
        What was written (``"figure"``, ``"trace"``, ``"calibration"``).
    path : str or Path
        Where.
    created : list of Path, optional
        Folders created for it (:func:`prepare_parent`).
    """
    made = f" (created {', '.join(map(str, created))})" if created else ""
    print(f"{what}: {path}{made}", file=sys.stderr)


def user_rig_dir() -> Path:
    """The user data folder of rig datasets when running outside a source checkout.

    ``$XDG_DATA_HOME/magcarrier/rig`` when that variable holds an absolute path (the XDG
    base directory rule), else ``~/.local/share/magcarrier/rig``.

    Examples
    --------
    >>> user_rig_dir().parts[-2:]
    ('magcarrier', 'rig')
    """
    base = os.environ.get("XDG_DATA_HOME", "")
    root = Path(base) if base and Path(base).is_absolute() else Path.home() / ".local" / "share"
    return root / "magcarrier" / "rig"


def default_rig_out(given: str | None) -> tuple[Path, bool]:
    """The folder of a rig command's datasets: ``--out``, else the default of where it runs.

    Parameters
    ----------
    given : str or None
        ``--out`` as given (None: not given).

    Returns
    -------
    folder : Path
        ``given``; else :data:`RIG_OUT_CHECKOUT` in a source checkout, :func:`user_rig_dir`
        for an installed package.
    is_user_dir : bool
        True when the user data folder was chosen (the command then says so).
    """
    from magcarrier.resources import source_root

    if given is not None:
        return Path(given), False
    if source_root() is not None:
        return Path(RIG_OUT_CHECKOUT), False
    return user_rig_dir(), True


def rig_out(given: str | None) -> Path:
    """The folder of a rig command's datasets (``rig run``/``rig calibrate`` ``--out``),
    checked before any work; when it is the user data folder, one line on stderr says so.

    Parameters
    ----------
    given : str or None
        ``--out`` as given (None: the default, :func:`default_rig_out`).

    Returns
    -------
    Path

    Raises
    ------
    CommandError
        When the folder is a file or cannot be written (:func:`check_output_folder`).
    """
    out, user_dir = default_rig_out(given)
    check_output_folder("--out", out)
    if user_dir:
        print(
            f"datasets go to {out} (the user data folder outside a source checkout; "
            "--out DIR chooses another)",
            file=sys.stderr,
        )
    return out
