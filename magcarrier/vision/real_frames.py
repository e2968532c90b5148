"""The detector and tracker on real frames: a folder of brightfield images nobody here drew.

The shipped sequence is trackpy-examples' brightfield beads in ``data/brightfield/``
(:func:`default_frames_dir`; any folder of frames will do, :func:`load_frames`).
:func:`real_frames_study` finds every particle of every frame
(:func:`magcarrier.vision.detect.detect_all`), runs one tracker per particle of the first
frame (:meth:`magcarrier.vision.tracker.Tracker.update_many`, counting losses, switches and
ambiguous gates), and runs trackpy's own ``locate`` and ``link`` on the same frames
(:func:`trackpy_tracks`) as a reference that starts from nothing of ours; :func:`match_tracks`
pairs its tracks with ours afterwards, for paired comparisons only. :class:`RealFrames` holds
the result, radii in px to compare with :data:`REAL_NOMINAL_RADIUS_PX`. A missing or empty
folder gives a result that says so (:attr:`RealFrames.ran` False) instead of an error.

OpenCV (reading frames), pandas and trackpy (the reference) are imported only when used:
trackpy is an optional dependency of the benchmarks and tests.
"""

from __future__ import annotations

import re
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from magcarrier.exceptions import ParameterError
from magcarrier.resources import data_dir
from magcarrier.validation import require, require_int, require_positive
from magcarrier.vision.detect import Detection, DetectorParams, detect_all
from magcarrier.vision.tracker import Tracker, TrackerParams

__all__ = [
    "FRAME_SUFFIXES",
    "REAL_DIAMETER",
    "REAL_FPS",
    "REAL_NOMINAL_RADIUS_PX",
    "REAL_PIXEL_SIZE",
    "TRACKPY_DIAMETER",
    "TRACKPY_MINMASS",
    "TRACKPY_SEARCH_RANGE",
    "RealFrames",
    "default_frames_dir",
    "load_frames",
    "match_tracks",
    "real_frames_study",
    "trackpy_tracks",
]

REAL_PIXEL_SIZE = 0.15193e-6
"""Pixel size of the shipped brightfield frames (trackpy-examples' notebook), m/px."""

REAL_DIAMETER = 2.12e-6
"""Nominal diameter of their particles, m."""

REAL_NOMINAL_RADIUS_PX = REAL_DIAMETER / 2.0 / REAL_PIXEL_SIZE
"""Nominal particle radius in those frames, px (≈ 6.98)."""

REAL_FPS = 7.0
"""Their frame rate (about 7 frames/s), 1/s."""

TRACKPY_DIAMETER = 15
"""trackpy's odd feature diameter for these frames, px: the trackpy-examples notebook's
(twice its 7 px radius, plus one)."""

TRACKPY_MINMASS = 1000.0
"""trackpy's ``minmass`` for these frames: the beads' bright cores integrate to ≈ 5000–6500,
the brightest feature that is not a bead to ≈ 250."""

TRACKPY_SEARCH_RANGE = 7.0
"""trackpy's linking search range, px: about a bead radius (steps are ≈ 1 px rms per axis
between frames, the beads more than 100 px apart)."""


def default_frames_dir() -> Path:
    """The shipped brightfield frames: ``data/brightfield`` of a checkout, else the wheel's copy."""
    return data_dir("brightfield")


FRAME_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp")
"""Image files :func:`load_frames` reads (any case)."""


def _frame_order(path: Path) -> list[tuple[int, int | str]]:
    """Sort key of a frame file: its name's runs of digits by value, the rest as text, so
    ``frame2`` comes before ``frame10`` (the order of time, for numbered frames)."""
    return [
        (0, int(part)) if part.isdigit() else (1, part) for part in re.split(r"(\d+)", path.name)
    ]


def load_frames(folder: str | Path | None, limit: int = 0) -> tuple[list[str], list[NDArray]]:
    """Grey frames of a folder (:data:`FRAME_SUFFIXES`), in the order of their numbers.

    Names are sorted with their runs of digits compared as numbers (``f2`` before ``f10``),
    so a numbered sequence comes in the order it was taken.

    Parameters
    ----------
    folder : path or None
        The folder; ``None`` or a missing folder gives no frames.
    limit : int
        Most frames read (0: all).

    Returns
    -------
    names : list of str
        File names, one per frame.
    frames : list of ndarray of uint8 or uint16, shape (H, W)
        One per name, all of one shape.

    Raises
    ------
    ParameterError
        Naming ``folder`` and the file, when a frame file cannot be read as an image or
        its shape differs from the first frame's (a sequence is of one camera).
    """
    import cv2

    require_int("limit", limit, minimum=0)
    if folder is None or not Path(folder).is_dir():
        return [], []
    files = sorted(
        (f for f in Path(folder).iterdir() if f.suffix.lower() in FRAME_SUFFIXES and f.is_file()),
        key=_frame_order,
    )
    if limit:
        files = files[:limit]
    frames = []
    for f in files:
        im = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH)
        if im is None:
            raise ParameterError(
                "folder", str(folder), f"a folder of readable images: {f.name} is not one"
            )
        if frames and im.shape != frames[0].shape:
            raise ParameterError(
                "folder", str(folder),
                f"frames of one shape: {f.name} is {im.shape[1]}x{im.shape[0]} px, "
                f"{files[0].name} {frames[0].shape[1]}x{frames[0].shape[0]} px",
            )  # fmt: skip
        frames.append(im)
    return [f.name for f in files], frames


def trackpy_tracks(
    frames: list[NDArray],
    *,
    diameter: int = TRACKPY_DIAMETER,
    minmass: float = TRACKPY_MINMASS,
    search_range: float = TRACKPY_SEARCH_RANGE,
    memory: int = 3,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """trackpy's own ``locate`` (bright features) on every frame, linked by ``link``.

    Nothing of our detector or tracker goes in: a reference for comparisons that must not
    start from our answer.

    Parameters
    ----------
    frames : list of ndarray, shape (H, W)
        Grey frames in time order.
    diameter : int
        Odd feature diameter, px.
    minmass : float
        Smallest integrated brightness kept.
    search_range : float
        Largest displacement linked between frames, px.
    memory : int
        Frames a particle may vanish and still keep its track.

    Returns
    -------
    tracks : ndarray, shape (n_tracks, n_frames, 2)
        ``(x, y)`` = (column, row) of each trackpy track, px (NaN: not found).
    locate_ms : ndarray, shape (n_frames,)
        Wall time of ``locate`` per frame, ms.
    """
    import logging

    import pandas as pd
    import trackpy

    found, times = [], np.zeros(len(frames))
    for k, f in enumerate(frames):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            feats = trackpy.locate(f, diameter, minmass=minmass)
        times[k] = (time.perf_counter() - t0) * 1e3
        found.append(feats.assign(frame=k))
    if all(len(f) == 0 for f in found):  # nothing to link (trackpy's link fails on it)
        return np.zeros((0, len(frames), 2)), times
    log = logging.getLogger("trackpy")
    level = log.level
    log.setLevel(logging.WARNING)  # link reports every frame at INFO
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # trackpy's own deprecation notices from pandas
            linked = trackpy.link(pd.concat(found, ignore_index=True), search_range, memory=memory)
    finally:
        log.setLevel(level)
    ids = np.unique(linked["particle"].to_numpy())
    out = np.full((ids.size, len(frames), 2), np.nan)
    rows = np.searchsorted(ids, linked["particle"].to_numpy())
    out[rows, linked["frame"].to_numpy()] = linked[["x", "y"]].to_numpy()
    return out, times


def match_tracks(a: NDArray, b: NDArray, max_distance: float) -> NDArray[np.int64]:
    """For each track of ``a``, the track of ``b`` of the same particle (−1: none).

    The partner is the track of ``b`` with the smallest median distance over the frames
    both hold, if within ``max_distance``; each track of ``b`` partners one track of ``a``
    at most (the closest pairs first).

    Parameters
    ----------
    a, b : ndarray, shape (n_a, n_frames, 2) and (n_b, n_frames, 2)
        Tracks, px (NaN: not held).
    max_distance : float
        Largest median distance of a pair, px (> 0).

    Returns
    -------
    ndarray of int, shape (n_a,)
    """
    require_positive("max_distance", max_distance)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a pair sharing no frame: NaN
        dist = np.nanmedian(np.linalg.norm(a[:, None] - b[None], axis=-1), axis=-1)
    dist = np.where(np.isfinite(dist), dist, np.inf).reshape(len(a), len(b))
    pairs = np.full(len(a), -1, dtype=np.int64)
    for flat in np.argsort(dist, axis=None):
        i, j = np.unravel_index(flat, dist.shape)
        if dist[i, j] > max_distance:
            break
        if pairs[i] < 0 and j not in pairs:
            pairs[i] = j
    return pairs


@dataclass(frozen=True)
class RealFrames:
    """The detector and tracker on a folder of real frames.

    Parameters
    ----------
    folder : str
        Where the frames came from ("" when none were found).
    names : list of str
        Frame file names.
    detections : list of ndarray, shape (n_k, 4)
        Per frame, every detection ``(x, y, radius, quality)``, px.
    tracks : ndarray, shape (n_tracks, n_frames, 2)
        Tracked centre of each particle acquired in the first frame, px (NaN: not held).
    radii : ndarray, shape (n_tracks, n_frames)
        Detected radius on each track, px.
    appearance : list of str
        Appearance of each first-frame detection.
    losses, switches : int
        Tracker losses and switches over all tracks.
    ambiguous : int
        Track-frames with more than one candidate inside the gate.
    trackpy : ndarray, shape (n_ref, n_frames, 2) or None
        trackpy's own tracks (:func:`trackpy_tracks`), px (None: not run).
    pairs : ndarray of int, shape (n_tracks,)
        For each of our tracks, its partner in ``trackpy`` (:func:`match_tracks`; −1: none).
    first_frame : ndarray or None
        The first frame (for the figure).
    detect_ms : ndarray, shape (n_frames,)
        Wall time of :func:`detect_all` per frame, ms.
    trackpy_ms : ndarray, shape (n_frames,) or (0,)
        Wall time of trackpy's ``locate`` per frame, ms.
    message : str
        Why the study was skipped (empty when it ran).
    """

    folder: str
    names: list[str]
    detections: list[NDArray[np.float64]]
    tracks: NDArray[np.float64]
    radii: NDArray[np.float64]
    appearance: list[str]
    losses: int
    switches: int
    ambiguous: int
    trackpy: NDArray[np.float64] | None
    pairs: NDArray[np.int64]
    first_frame: NDArray | None
    detect_ms: NDArray[np.float64]
    trackpy_ms: NDArray[np.float64]
    message: str = ""

    @property
    def ran(self) -> bool:
        """Whether any frame was analysed."""
        return len(self.names) > 0

    @property
    def found_all(self) -> bool:
        """Whether there is a track and every track has a detection in every frame."""
        return bool(self.ran and self.tracks.shape[0] > 0 and np.all(np.isfinite(self.tracks)))

    def offsets(self) -> NDArray[np.float64]:
        """Our centre minus trackpy's on each paired track, px, shape (n_pairs, n_frames, 2).

        NaN where either did not hold the particle; empty without trackpy.
        """
        if self.trackpy is None:
            return np.zeros((0, self.tracks.shape[1], 2))
        ok = self.pairs >= 0
        return self.tracks[ok] - self.trackpy[self.pairs[ok]]

    def radius_spread(self) -> NDArray[np.float64]:
        """Frame-to-frame relative spread (std / mean) of each track's radius."""
        return np.nanstd(self.radii, axis=1) / np.nanmean(self.radii, axis=1)


def _absent(folder: object, message: str) -> RealFrames:
    z = np.zeros((0, 0))
    return RealFrames(str(folder or ""), [], [], np.zeros((0, 0, 2)), z, [], 0, 0, 0, None,
                      np.zeros(0, dtype=np.int64), None, np.zeros(0), np.zeros(0), message)  # fmt: skip


def real_frames_study(
    folder: str | Path | None,
    *,
    limit: int = 0,
    reference: bool = True,
    params: DetectorParams | None = None,
    fps: float = REAL_FPS,
    pixel_size: float = REAL_PIXEL_SIZE,
    trackpy_options: Mapping[str, float] | None = None,
) -> RealFrames:
    """Detect and track every particle of a folder of real frames; trackpy's tracks beside.

    Parameters
    ----------
    folder : path or None
        Folder of frames (None or missing: the study is skipped, ``message`` says why).
    limit : int
        Most frames used (0: all).
    reference : bool
        Also run trackpy's ``locate`` + ``link`` (:func:`trackpy_tracks`; needs trackpy) and
        pair its tracks with ours (:func:`match_tracks`, within a nominal particle radius).
    params : DetectorParams, optional
        Detector settings (default: ``appearance="auto"``).
    fps : float
        Frame rate for the trackers' time stamps, 1/s.
    pixel_size : float
        m/px, to run the trackers in metres.
    trackpy_options : mapping, optional
        Keyword arguments of :func:`trackpy_tracks` (``diameter``, ``minmass``,
        ``search_range``, ``memory``); the defaults are for the shipped frames, whose beads
        are bright-cored and about 7 px in radius: other frames need their own. Tracks are
        paired within half the ``diameter`` (default: :data:`REAL_NOMINAL_RADIUS_PX`).

    Returns
    -------
    RealFrames

    Raises
    ------
    ParameterError
        For a bad ``limit``, ``fps``, ``pixel_size`` or ``trackpy_options`` key, or a
        frame file that cannot be read (:func:`load_frames`).
    """
    require_int("limit", limit, minimum=0)
    require_positive("fps", fps)
    require_positive("pixel_size", pixel_size)
    options = dict(trackpy_options or {})
    unknown = sorted(set(options) - {"diameter", "minmass", "search_range", "memory"})
    require(
        not unknown,
        "trackpy_options",
        unknown,
        "keys among diameter, minmass, search_range, memory",
    )
    names, frames = load_frames(folder, limit)
    if not frames:
        return _absent(folder, f"no frames found in {folder} (folder absent or empty)")
    dets: list[list[Detection]] = []
    times = np.zeros(len(frames))
    for k, f in enumerate(frames):
        t0 = time.perf_counter()
        dets.append(detect_all(f, params))
        times[k] = (time.perf_counter() - t0) * 1e3
    first = dets[0]
    n_t, n_f = len(first), len(frames)
    # diffusing beads: steps of a few px per frame, no drift to speak of
    tp = TrackerParams(
        accel_std=2e-4,
        measurement_std=0.2 * pixel_size,
        max_misses=3,
        init_velocity_std=2.0 * pixel_size * fps,
    )
    trackers = [Tracker(tp, keep_history=False) for _ in range(n_t)]
    tracks = np.full((n_t, n_f, 2), np.nan)
    radii = np.full((n_t, n_f), np.nan)
    ambiguous = 0
    for k, ds in enumerate(dets):
        xy = np.array([[d.x, d.y] for d in ds]).reshape(-1, 2)
        for i, trk in enumerate(trackers):
            cand = xy * pixel_size
            if k == 0:
                cand = cand[i : i + 1]  # track i starts on detection i
            est, j = trk.update_many(k / fps, cand)
            ambiguous += int(est.in_gate > 1)
            if j is not None:
                jj = i if k == 0 else j
                tracks[i, k] = xy[jj]
                radii[i, k] = ds[jj].radius
    ref, pairs, ref_ms = None, np.full(n_t, -1, dtype=np.int64), np.zeros(0)
    if reference:
        ref, ref_ms = trackpy_tracks(frames, **options)  # type: ignore[arg-type]
        near = options["diameter"] / 2.0 if "diameter" in options else REAL_NOMINAL_RADIUS_PX
        pairs = match_tracks(tracks, ref, near)
    return RealFrames(
        str(folder), names, [np.array([[d.x, d.y, d.radius, d.quality] for d in ds]).reshape(-1, 4) for ds in dets],
        tracks, radii, [d.appearance for d in first], sum(t.losses for t in trackers),
        sum(t.switches for t in trackers), ambiguous, ref, pairs, frames[0], times, ref_ms,
    )  # fmt: skip
