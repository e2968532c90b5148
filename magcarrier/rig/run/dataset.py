"""Run datasets: a recorder that loses nothing, and the loader.

One folder per run, ``<root>/<UTC time>-<name>/`` (e.g.
``data/rig/20260114T101502Z-paper-58um/``), holding

``data.csv``
    One row per camera frame, a header line naming every column (names carry
    their unit: ``t_s``, ``est_x_m``, ``i_px_A``); empty cells are missing values.
``columns.json``
    The data dictionary: every column's name, unit and description.
``meta.json``
    Run metadata (scene, controller and its parameters, calibrations, camera,
    board and firmware version, package version, git commit, start, end,
    outcome). Written atomically (temporary file + :func:`os.replace`) at the
    start with ``"outcome": "running"`` and rewritten the same way at the end,
    so it is always a complete JSON document; a run that never reached its end
    (killed) still says ``"running"``, an aborted one says ``"aborted"``.
``events.csv``
    One row per event of the run (watchdog trips, firmware resets, NAKs, retries,
    timeouts, host stalls, polled firmware status …) with its time: the columns of
    :data:`EVENT_COLUMNS`, described in ``columns.json`` under ``"events"``.
``frames/`` (optional)
    The camera frames as PNG, ``<frame index>.png``.

Dataset states (:attr:`RigDataset.state`, from ``meta.json`` and the table together;
:data:`STATES`):

``complete``
    The recorder closed the run (any loop outcome but the three below) and the
    table holds every row ``meta.json`` counts.
``interrupted``
    Closed, but the run was cut short: outcome ``interrupted`` (Ctrl-C),
    ``terminated`` (SIGTERM) or ``aborted`` (an error).
``killed``
    Never closed (``meta.json`` still says ``"running"``): the process was killed
    or the machine stopped; the rows written so far are there.
``truncated``
    Closed, but the table has fewer rows than ``meta.json`` counts or ends in a
    partial line (the file was cut after the run).
``corrupt``
    ``meta.json`` is not a JSON object, ``columns.json`` is missing or unreadable, or the
    table does not match the data dictionary (missing or unknown columns, wrong cell
    counts, non-numeric cells):
    :func:`load` raises :class:`DatasetError` (with ``state = "corrupt"``) in one
    line; :func:`classify` returns the state and that line without raising.

A finished run can be compressed for shipping with :func:`archive`
(``data.csv`` → ``data.csv.gz``, about 5× smaller); :func:`load` reads both.

Flush policy: every row is written with one ``write`` call and the file object
is flushed (``flush()``) right after, so the row is in the kernel's page cache
as soon as :meth:`Recorder.write` returns and a SIGKILL of the process loses at
most the row being written. ``os.fsync`` (which protects against a power cut or
kernel crash, not against a killed process) runs at most every
``fsync_period_s`` (default 0.5 s, ``0`` = every row) and at close, to keep the
disk's latency out of the control loop. :func:`load` drops a trailing partial
line, so a file cut in the middle of a row still reads.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import math
import os
import re
import subprocess
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier import __version__
from magcarrier.artifacts import write_bytes_atomic, write_json_atomic
from magcarrier.exceptions import DatasetError

__all__ = [
    "EVENT_COLUMNS",
    "RUN_COLUMNS",
    "STATES",
    "Column",
    "DatasetError",
    "Recorder",
    "RigDataset",
    "archive",
    "classify",
    "git_commit",
    "load",
    "write_json_atomic",
]

DATA_FILE = "data.csv"
ARCHIVE_FILE = "data.csv.gz"
META_FILE = "meta.json"
DICTIONARY_FILE = "columns.json"
FRAMES_DIR = "frames"
EVENTS_FILE = "events.csv"

STATES = ("complete", "interrupted", "killed", "truncated", "corrupt")
"""Dataset states, see the module docstring."""

INTERRUPTED_OUTCOMES = frozenset({"interrupted", "terminated", "aborted"})
"""Loop outcomes of a closed run that was cut short (state ``interrupted``)."""
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")


@dataclass(frozen=True)
class Column:
    """One column of a run table.

    Parameters
    ----------
    name : str
        Column name, ending with its unit where it has one (``"est_x_m"``).
    unit : str
        Unit (``"m"``, ``"s"``, ``"A"``, ``"px"``, ``"1"`` for dimensionless).
    description : str
        What the column holds.
    """

    name: str
    unit: str
    description: str


def _c(name: str, unit: str, description: str) -> Column:
    return Column(name, unit, description)


def _xy(name: str, unit: str, description: str) -> tuple[Column, Column]:
    """The x and y columns of one quantity: ``{a}`` in the name and description is the axis."""
    return tuple(_c(name.format(a=a), unit, description.format(a=a)) for a in "xy")  # type: ignore[return-value]


_COILS = (("px", "+x"), ("mx", "-x"), ("py", "+y"), ("my", "-y"))
_GAINS = (
    ("kp", "controller unit/m", "proportional"),
    ("ki", "controller unit/(m·s)", "integral"),
    ("kd", "controller unit·s/m", "derivative"),
)

#: The columns of a rig run, in table order (the control loop writes these).
RUN_COLUMNS: tuple[Column, ...] = (
    _c("t_s", "s", "time of the frame since the run's first frame, on the camera clock"),
    _c("frame_index", "1", "camera frame sequence number (gaps are dropped frames)"),
    _c("dropped_frames", "1", "frames dropped by the camera so far in the run (cumulative)"),
    _c("found", "1", "1 when the detector found the particle in this frame, else 0"),
    _c("det_x_px", "px", "detected particle centre, image column (empty when not found)"),
    _c("det_y_px", "px", "detected particle centre, image row (empty when not found)"),
    _c("det_radius_px", "px", "detected particle radius (empty when not found)"),
    _c("det_quality", "1", "detector quality score (empty when not found)"),
    *_xy("det_{a}_m", "m", "detected centre in the reservoir frame, {a} (empty when not found)"),
    *_xy("est_{a}_m", "m", "tracker (Kalman) position estimate, {a}"),
    *_xy("est_v{a}_m_s", "m/s", "tracker velocity estimate, {a}"),
    _c("lost", "1", "1 while the tracker has lost the particle, else 0"),
    *_xy("ref_{a}_m", "m", "reference trajectory position at t_s, {a}"),
    *_xy("err_{a}_m", "m", "tracking error ref_{a}_m - est_{a}_m"),
    *_xy(
        "u_{a}",
        "controller unit",
        "controller output, {a} axis (unit in meta.json: controller.output_unit)",
    ),
    *(_c(f"i_{k}_A", "A", f"current commanded to the {s} coil") for k, s in _COILS),
    *(
        _c(f"duty_{k}", "1", f"PWM duty sent to the {s} coil's driver, in [0, 1]")
        for k, s in _COILS
    ),
    *(
        _c(f"{g}_{a}", unit, f"{what} gain in use, {a} axis")
        for a in "xy"
        for g, unit, what in _GAINS
    ),
    _c(
        "compute_s",
        "s",
        "frame arrival on the host to the SET command handed to the link (detection, "
        "tracking, control, allocation)",
    ),
    _c(
        "cpu_s",
        "s",
        "CPU time the loop's thread spent on this frame up to the SET handed to the link "
        "(time.thread_time; insensitive to other processes on the machine)",
    ),
    _c(
        "latency_s",
        "s",
        "loop latency: frame arrival on the host to the SET command written and acknowledged",
    ),
    _c("period_s", "s", "host time between this frame's arrival and the previous one's"),
    *_xy(
        "truth_{a}_m",
        "m",
        "true particle position at the frame's exposure, {a} (simulated rig only; empty on "
        "hardware)",
    ),
)


#: The columns of the events table ``events.csv`` (the loop writes these).
EVENT_COLUMNS: tuple[Column, ...] = (
    _c(
        "t_s",
        "s",
        "run time of the frame being handled when the event was seen (as t_s in data.csv)",
    ),
    _c("host_s", "s", "host time since the run's recorder started (time.monotonic)"),
    _c("frame_index", "1", "camera frame being handled (empty before the first frame)"),
    _c(
        "kind",
        "text",
        "watchdog_trip (firmware watchdog switched the coils off), firmware_reset (uptime "
        "dropped between two STATUS polls), boot (a BOOT frame: the board reset), nak, retry, "
        "timeout, stale_reply, bad_reply (link), bad_frames (the board rejected frames), "
        "link_error (a STATUS poll failed), host_stall (two commands to the board further apart "
        "than its watchdog timeout)",
    ),
    _c("count", "1", "how many of this kind the event stands for (e.g. trips since the last poll)"),
    _c("detail", "text", "one line: what happened, with numbers and units"),
)


def git_commit(cwd: str | Path | None = None) -> str | None:
    """Return the git commit of the source tree (``HEAD``), or ``None`` outside git."""
    where = Path(cwd) if cwd is not None else Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=where,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _utc_now() -> datetime:
    return datetime.now(UTC)


def _iso(t: datetime) -> str:
    return t.strftime("%Y-%m-%dT%H:%M:%S.%fZ")


class Recorder:
    """Write one run's folder: table rows as they come, metadata at start and end.

    Parameters
    ----------
    root : path
        Folder under which the run folder is created (``data/rig``).
    name : str
        Run name: letters, digits, ``.``, ``_``, ``-``; at most 64 characters.
    meta : mapping
        Metadata known at the start (scene, controller, calibration …).
    columns : sequence of Column
        Table columns (default :data:`RUN_COLUMNS`).
    fsync_period_s : float
        Longest time between ``os.fsync`` calls, s (``0`` = after every row).
    save_frames : bool
        Keep the frames given to :meth:`write` as PNG under ``frames/``.

    Notes
    -----
    Use as a context manager: leaving the block normally closes the run with
    outcome ``"completed"`` unless :meth:`close` was called with another;
    leaving it with an exception records ``"aborted"`` and the error.
    """

    def __init__(
        self,
        root: str | Path,
        name: str,
        meta: Mapping[str, Any] | None = None,
        *,
        columns: Iterable[Column] = RUN_COLUMNS,
        fsync_period_s: float = 0.5,
        save_frames: bool = False,
    ) -> None:
        if not isinstance(name, str) or not _NAME_RE.match(name):
            raise DatasetError(
                f"run name {name!r} is not valid: use 1-64 letters, digits, '.', '_' or '-'"
            )
        if not (math.isfinite(fsync_period_s) and fsync_period_s >= 0):
            raise DatasetError(f"fsync_period_s = {fsync_period_s!r} must be >= 0")
        self.columns: tuple[Column, ...] = tuple(columns)
        names = [c.name for c in self.columns]
        if len(set(names)) != len(names) or not names:
            raise DatasetError("column names must be unique and at least one")
        self._names = names
        self._index = {n: i for i, n in enumerate(names)}
        self.fsync_period_s = float(fsync_period_s)
        self.save_frames = bool(save_frames)
        self.started = _utc_now()
        root = Path(root)
        if root.exists() and not root.is_dir():
            raise DatasetError(f"dataset root {root} is a file: expected a folder for run folders")
        root.mkdir(parents=True, exist_ok=True)
        stem = f"{self.started.strftime('%Y%m%dT%H%M%SZ')}-{name}"
        folder = root / stem
        k = 1
        while True:
            try:
                folder.mkdir()
                break
            except FileExistsError:
                k += 1
                folder = root / f"{stem}-{k}"
        self.path: Path = folder
        self.rows = 0
        self.closed = False
        self.meta: dict[str, Any] = {
            "name": name,
            "format": "magcarrier-rig-run/1",
            "package_version": __version__,
            "git_commit": git_commit(),
            "start_utc": _iso(self.started),
            "end_utc": None,
            "outcome": "running",
            "table": "run" if self.columns == RUN_COLUMNS else "custom",
            **dict(meta or {}),
        }
        write_json_atomic(
            folder / DICTIONARY_FILE,
            {
                "table": DATA_FILE,
                "columns": [
                    {"name": c.name, "unit": c.unit, "description": c.description}
                    for c in self.columns
                ],
                "events": {
                    "table": EVENTS_FILE,
                    "columns": [
                        {"name": c.name, "unit": c.unit, "description": c.description}
                        for c in EVENT_COLUMNS
                    ],
                },
            },
        )
        write_json_atomic(folder / META_FILE, self.meta)
        if self.save_frames:
            (folder / FRAMES_DIR).mkdir()
        self._fh = (folder / DATA_FILE).open("w", encoding="utf-8", newline="")
        self._fh.write(",".join(names) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._last_sync = time.monotonic()
        self._t0 = self._last_sync
        self.event_counts: dict[str, int] = {}
        self._ev = (folder / EVENTS_FILE).open("w", encoding="utf-8", newline="")
        self._ev_csv = csv.writer(self._ev, lineterminator="\n")
        self._ev_csv.writerow([c.name for c in EVENT_COLUMNS])
        self._ev.flush()

    @property
    def column_names(self) -> list[str]:
        """The table's column names, in order."""
        return list(self._names)

    def update_meta(self, **items: Any) -> None:
        """Add or replace metadata items and rewrite ``meta.json`` atomically."""
        self.meta.update(items)
        write_json_atomic(self.path / META_FILE, self.meta)

    def write(self, row: Mapping[str, Any], frame: NDArray[np.uint8] | None = None) -> None:
        """Append one row (and, with ``save_frames``, its frame) and flush it.

        Parameters
        ----------
        row : mapping of str to number or None
            Values by column name; absent columns and ``None``/NaN are written
            as empty cells. Unknown names raise :class:`DatasetError`.
        frame : ndarray, optional
            Image to save as ``frames/<frame_index>.png``.
        """
        if self.closed:
            raise DatasetError(f"recorder for {self.path} is closed")
        unknown = set(row) - self._index.keys()
        if unknown:
            raise DatasetError(f"unknown column(s) {sorted(unknown)} for {self.path.name}")
        cells = [""] * len(self._names)
        for k, v in row.items():
            cells[self._index[k]] = _cell(v)
        self._fh.write(",".join(cells) + "\n")
        self._fh.flush()
        self.rows += 1
        now = time.monotonic()
        if now - self._last_sync >= self.fsync_period_s:
            os.fsync(self._fh.fileno())
            self._last_sync = now
        if frame is not None and self.save_frames:
            import cv2

            idx = int(row.get("frame_index", self.rows - 1))
            cv2.imwrite(str(self.path / FRAMES_DIR / f"{idx:06d}.png"), frame)

    def write_event(
        self,
        kind: str,
        detail: str = "",
        *,
        t_s: float | None = None,
        frame_index: int | None = None,
        count: int = 1,
    ) -> None:
        """Append one event to ``events.csv`` (flushed at once) and count it.

        Parameters
        ----------
        kind : str
            Event kind (see :data:`EVENT_COLUMNS`), letters, digits and ``_``.
        detail : str
            One line: what happened, with numbers and units.
        t_s : float, optional
            Run time of the frame being handled, s.
        frame_index : int, optional
            That frame's index.
        count : int
            How many events of this kind the row stands for (>= 1).
        """
        if self.closed:
            raise DatasetError(f"recorder for {self.path} is closed")
        if not re.fullmatch(r"[a-z0-9_]+", str(kind)):
            raise DatasetError(f"event kind {kind!r}: use lower-case letters, digits and '_'")
        host = time.monotonic() - self._t0
        self._ev_csv.writerow(
            [
                _cell(t_s),
                _cell(host),
                _cell(frame_index),
                kind,
                str(int(count)),
                " ".join(str(detail).split()),
            ]
        )
        self._ev.flush()
        self.event_counts[kind] = self.event_counts.get(kind, 0) + int(count)

    def close(self, outcome: str = "completed", **extra: Any) -> Path:
        """Close the table and complete ``meta.json`` with end time, outcome and ``extra``.

        Returns the run folder. Closing twice is a no-op.
        """
        if self.closed:
            return self.path
        self.closed = True
        try:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._ev.flush()
            os.fsync(self._ev.fileno())
        finally:
            self._fh.close()
            self._ev.close()
        self.meta.update(extra)
        self.meta.update(
            end_utc=_iso(_utc_now()),
            outcome=str(outcome),
            rows=self.rows,
            events=dict(self.event_counts),
        )
        write_json_atomic(self.path / META_FILE, self.meta)
        return self.path

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        if exc is None:
            self.close("completed")
        else:
            self.close("aborted", error=f"{type(exc).__name__}: {exc}")


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool | np.bool_):
        return "1" if v else "0"
    if isinstance(v, int | np.integer):
        return str(int(v))
    x = float(v)
    if not math.isfinite(x):
        return ""
    return f"{x:.9g}"


@dataclass(frozen=True)
class RigDataset:
    """A recorded run, as arrays with its metadata.

    Attributes
    ----------
    path : Path
        The run folder.
    columns : dict of str to ndarray, each of shape (n,)
        The table, float64, NaN where a cell is empty.
    meta : dict
        ``meta.json``.
    dictionary : dict of str to dict
        Column name → ``{"unit", "description"}`` from ``columns.json``.
    truncated : bool
        True when a partial last line was dropped (the recorder was killed
        while writing it, or the file was cut).
    state : str
        One of :data:`STATES` but ``"corrupt"`` (see the module docstring).
    state_reason : str
        One line saying why the state is not ``"complete"`` (empty when it is).
    events : list of dict
        The rows of ``events.csv`` (keys of :data:`EVENT_COLUMNS`; numbers as float,
        empty cells None); empty for runs recorded before the events table existed.
    """

    path: Path
    columns: dict[str, NDArray[np.float64]]
    meta: dict[str, Any]
    dictionary: dict[str, dict[str, str]] = field(default_factory=dict)
    truncated: bool = False
    state: str = "complete"
    state_reason: str = ""
    events: list[dict[str, Any]] = field(default_factory=list)

    def __getitem__(self, name: str) -> NDArray[np.float64]:
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"no column {name!r} in {self.path.name}") from None

    def __len__(self) -> int:
        return self.n_rows

    @property
    def n_rows(self) -> int:
        """Number of rows (frames) in the table."""
        return len(next(iter(self.columns.values()))) if self.columns else 0

    @property
    def outcome(self) -> str:
        """The run's outcome (``"running"`` if it never closed)."""
        return str(self.meta.get("outcome", "unknown"))

    @property
    def closed(self) -> bool:
        """True when the recorder closed the run (whatever the outcome)."""
        return self.outcome != "running"

    @property
    def complete(self) -> bool:
        """True when the dataset is whole: :attr:`state` is ``"complete"``."""
        return self.state == "complete"

    def event_counts(self) -> dict[str, int]:
        """Events per kind (sum of their ``count``)."""
        out: dict[str, int] = {}
        for e in self.events:
            out[e["kind"]] = out.get(e["kind"], 0) + int(e.get("count") or 1)
        return out

    def xy(self, prefix: str) -> NDArray[np.float64]:
        """Stack ``<prefix>_x_m`` and ``<prefix>_y_m`` into shape (n, 2), m."""
        return np.column_stack([self[f"{prefix}_x_m"], self[f"{prefix}_y_m"]])

    def frame_path(self, index: int) -> Path:
        """Path of a saved frame (it exists only if the run kept frames)."""
        return self.path / FRAMES_DIR / f"{int(index):06d}.png"


def archive(path: str | Path) -> Path:
    """Compress a closed run's table: ``data.csv`` → ``data.csv.gz`` (atomic; returns it).

    Raises
    ------
    DatasetError
        When the run is still open (``meta.json`` says ``"running"``) or has no table.
    """
    folder = Path(path)
    src = folder / DATA_FILE
    if not src.is_file():
        raise DatasetError(f"no {DATA_FILE} in {folder}")
    meta = json.loads((folder / META_FILE).read_text(encoding="utf-8"))
    if meta.get("outcome") == "running":
        raise DatasetError(f"{folder.name} is still running (or was killed): not archived")
    dst = write_bytes_atomic(
        folder / ARCHIVE_FILE, gzip.compress(src.read_bytes(), compresslevel=9, mtime=0)
    )
    src.unlink()  # only once the archive is safely on disk
    return dst


def classify(path: str | Path) -> tuple[str, str]:
    """The state of a dataset folder and why, without raising for a corrupt one.

    Parameters
    ----------
    path : path
        The run folder (or a file in it).

    Returns
    -------
    (str, str)
        One of :data:`STATES` and a one-line reason (empty for ``"complete"``).

    Raises
    ------
    DatasetError
        When there is no dataset at ``path`` at all (no folder, no ``meta.json``
        or no table).
    """
    try:
        ds = load(path)
    except DatasetError as err:
        if err.state == "corrupt":
            return "corrupt", str(err)
        raise
    return ds.state, ds.state_reason


def _corrupt(message: str) -> DatasetError:
    return DatasetError(f"corrupt dataset: {message}", state="corrupt")


def _read_dictionary(dict_path: Path) -> tuple[dict[str, dict[str, str]], list[str]]:
    """Column name → unit/description, and the names in order, from ``columns.json``."""
    try:
        doc = json.loads(dict_path.read_text(encoding="utf-8"))
        cols = doc["columns"]
        if not isinstance(cols, list):
            raise TypeError("'columns' is not a list")
        dictionary = {c["name"]: {"unit": c["unit"], "description": c["description"]} for c in cols}
        return dictionary, [c["name"] for c in cols]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as err:
        raise _corrupt(f"unreadable {dict_path}: {err}") from None


def _read_events(folder: Path) -> list[dict[str, Any]]:
    path = folder / EVENTS_FILE
    if not path.is_file():
        return []
    text = path.read_text(encoding="utf-8", errors="replace")
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # a killed run: drop the partial line
    rows = list(csv.reader(io.StringIO(text)))
    names = [c.name for c in EVENT_COLUMNS]
    if not rows or rows[0] != names:
        raise _corrupt(f"{path}: header is not {','.join(names)}")
    out = []
    for k, r in enumerate(rows[1:], start=2):
        if len(r) != len(names):
            raise _corrupt(f"{path}: row {k} has {len(r)} cells, header has {len(names)}")
        e: dict[str, Any] = dict(zip(names, r, strict=True))
        try:
            for key in ("t_s", "host_s", "frame_index", "count"):
                e[key] = float(e[key]) if e[key] != "" else None
        except ValueError as err:
            raise _corrupt(f"{path}: row {k}: non-numeric cell ({err})") from None
        out.append(e)
    return out


def _state(meta: dict[str, Any], n_rows: int, truncated: bool) -> tuple[str, str]:
    outcome = str(meta.get("outcome", "unknown"))
    if outcome == "running":
        return "killed", (
            f"never closed: meta.json still says 'running' ({n_rows} rows on disk; the "
            "process was killed or the machine stopped)"
        )
    rows = meta.get("rows")
    if isinstance(rows, int) and n_rows < rows:
        return "truncated", f"the table holds {n_rows} of the {rows} rows meta.json counts"
    if truncated:
        return "truncated", "the table ends in a partial line (the file was cut)"
    if outcome in INTERRUPTED_OUTCOMES:
        err = meta.get("error")
        return "interrupted", f"the run ended {outcome}" + (f" ({err})" if err else "")
    return "complete", ""


def load(path: str | Path) -> RigDataset:
    """Read a run folder written by :class:`Recorder` and classify it.

    Parameters
    ----------
    path : path
        The run folder, or its ``data.csv`` (``data.csv.gz``) / ``meta.json``.

    Returns
    -------
    RigDataset
        With :attr:`RigDataset.state` ``complete``, ``interrupted``, ``killed`` or
        ``truncated`` (see the module docstring) and the reason.

    Raises
    ------
    DatasetError
        One line, when the folder, the table or the metadata is missing, or (with
        ``state = "corrupt"``) when ``meta.json`` is not a JSON object, the data
        dictionary ``columns.json`` is missing or unreadable, or the table does not match
        it (every dataset the :class:`Recorder` writes has one: without it the table
        cannot be checked, so it is not read on trust).
    """
    folder = Path(path)
    if folder.is_file():
        folder = folder.parent
    if not folder.is_dir():
        raise DatasetError(f"no dataset at {path}: not a folder")
    meta_path, data_path = folder / META_FILE, folder / DATA_FILE
    if not data_path.is_file() and (folder / ARCHIVE_FILE).is_file():
        data_path = folder / ARCHIVE_FILE
    for p in (meta_path, data_path):
        if not p.is_file():
            raise DatasetError(f"no dataset at {folder}: {p.name} is missing")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise _corrupt(f"unreadable {meta_path}: {' '.join(str(err).split())}") from None
    if not isinstance(meta, dict):
        raise _corrupt(f"{meta_path}: expected a JSON object, got a JSON {type(meta).__name__}")
    dict_path = folder / DICTIONARY_FILE
    if not dict_path.is_file():
        raise _corrupt(
            f"{folder}: {DICTIONARY_FILE}, the data dictionary, is missing: the table cannot "
            "be checked against it"
        )
    dictionary, expected = _read_dictionary(dict_path)
    where = DICTIONARY_FILE
    if meta.get("table", "run") == "run" and str(meta.get("format", "")).startswith(
        "magcarrier-rig-run"
    ):
        lacking = [c.name for c in RUN_COLUMNS if c.name not in dictionary]
        if lacking:
            raise _corrupt(f"{dict_path}: run table without column(s) {', '.join(lacking)}")
    if data_path.suffix == ".gz":
        try:
            raw = gzip.decompress(data_path.read_bytes())
        except (OSError, EOFError) as err:
            raise _corrupt(f"unreadable {data_path}: {err}") from None
    else:
        raw = data_path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise _corrupt(f"{data_path}: not UTF-8 text (byte {err.start})") from None
    truncated = bool(text) and not text.endswith("\n")
    if truncated:
        text = text[: text.rfind("\n") + 1]
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        raise _corrupt(f"{data_path} has no header line")
    header = rows[0]
    missing = [n for n in expected if n not in header]
    unknown = [n for n in header if n not in dictionary]
    if missing:
        raise _corrupt(
            f"{data_path}: lacks column(s) {', '.join(missing[:5])}"
            + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
            + f" of the data dictionary ({where})"
        )
    if unknown:
        raise _corrupt(
            f"{data_path}: column(s) {', '.join(unknown[:5])} not in the data dictionary ({where})"
        )
    body = rows[1:]
    bad = [i for i, r in enumerate(body) if len(r) != len(header)]
    if bad:
        raise _corrupt(
            f"{data_path}: row {bad[0] + 2} has {len(body[bad[0]])} cells, header has {len(header)}"
        )
    if body:
        cells = np.array(body, dtype=object)
        cells[cells == ""] = "nan"
        try:
            table = cells.astype(np.float64)
        except ValueError as err:
            raise _corrupt(f"{data_path}: non-numeric cell ({err})") from None
    else:
        table = np.empty((0, len(header)))
    columns = {name: table[:, j].copy() for j, name in enumerate(header)}
    if isinstance(meta.get("rows"), int) and len(body) > meta["rows"]:
        raise _corrupt(f"{data_path}: {len(body)} rows, meta.json counts {meta['rows']}")
    events = _read_events(folder)
    state, reason = _state(meta, len(body), truncated)
    return RigDataset(folder, columns, meta, dictionary, truncated, state, reason, events)
