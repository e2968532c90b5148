"""A live view of a rig run in the browser (``rig run --view``, ``rig calibrate --view``).

A local web page (``http://127.0.0.1:PORT/``) shows the live camera frame with the
detection, the tracker's estimate, the reference, the planned path and the scene's
obstacles drawn over it; the x/y error and the four coil currents as scrolling plots;
the status numbers (frame, time, frame rate, latency, drops, outcome); and a **Stop**
button that ends the run through the same path as Ctrl-C (the loop's
``KeyboardInterrupt``: coils off, dataset completed, outcome ``"interrupted"``).
Nothing else on the page can command the coils, and the server listens on loopback
unless told otherwise.

*Library choice.* The server is the standard library's
:class:`http.server.ThreadingHTTPServer` (no new dependency, one small read-only JSON
endpoint and a JPEG one; polling rather than websockets keeps it that simple); the plots
are plotly.js served from the ``plotly`` Python package's own bundled
``plotly.min.js`` (well kept, offline: no CDN).

*Not slowing the loop.* The control thread only hands over references
(:meth:`LiveView.offer_frame` through :class:`ViewedCamera`, :meth:`LiveView.offer_row`
through the loop's existing ``on_status`` callback): one attribute store (a one-slot
handoff, the newest frame replaces the one before), one ``deque.append`` of the
row and a notify of the server threads waiting for it, no copy, no conversion.
Everything else happens in the server's threads when the browser asks: the plot
history is converted from the rows there (only the rows new since the last request),
``/state?since=N`` sends only the rows the page does
not have yet, and drawing and JPEG encoding (``cv2``, which releases the GIL) work on
the newest frame only, so a slow browser simply gets fewer frames (the view's own
drops, counted in ``/state``). The frame and the row offered must not be changed
afterwards (the loop makes a new row per frame and never writes into a frame).
While a view is open the interpreter's thread switch interval is lowered to
:data:`SWITCH_INTERVAL_S`, so that the control thread waits at most that long for
the GIL while a server thread runs Python code (restored by :meth:`LiveView.close`).

What that leaves is measured by ``make bench`` (``tests/bench/bench_rig.py``) against
no view and against two controls (the page's polling served by a static server in
another process, and in a thread of the loop's process): on a virtual machine with
heavy steal (about 30 %) the view lengthened the loop's latency tail while the loop's
median CPU time per frame did not change; at about 6 % and at 0.3 % steal no difference
was resolved (at 0.3 % the loop met its latency and drop targets with the view open).

*After the SET, not during it.* A request for the frame or the state waits (at most
:data:`ALIGN_WAIT_S`) for the next row the loop offers, which the loop does after that
frame's SET was acknowledged, and is then served at once: the drawing, the JPEG
encoding, the JSON and the browser's own work on the reply fall in the idle part of the
frame period instead of wherever the page's timers put them, so they do not compete
with the loop and the board for the machine's cores between a frame's arrival and its
SET. (A/B on the simulated rig, 2 cores, four alternated 15 s runs per mode, the page's
request rate equal in both, pooled: the link's round-trip p99 with the view was 7.2 ms
unaligned and 5.9 ms aligned, at 4-22 % of the CPU time stolen by the hypervisor; the
host's noise is of the size of the effect, so read it as a direction.) The loop's side
is one uncontended lock and a notify per frame. When no rows come, a request waits at
most :data:`ALIGN_WAIT_S` (``LiveView(align_wait_s=...)``) and is served anyway; after
:meth:`LiveView.finish` it does not wait.
"""

from __future__ import annotations

import contextlib
import json
import math
import re
import sys
import threading
from collections import deque
from collections.abc import Callable, Mapping
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

import numpy as np
from numpy.typing import NDArray

from magcarrier.validation import ParameterError, require_in_range, require_int

__all__ = [
    "ALIGN_WAIT_S",
    "SWITCH_INTERVAL_S",
    "LiveView",
    "ViewedCamera",
    "attach",
    "plotly_js_path",
    "scene_obstacles",
]

_HISTORY = 900
"""Rows kept for the scrolling plots (30 s at 30 frames/s)."""

_FPS_ROWS = 60
"""Rows the frame rate in ``/state`` is measured over (2 s at 30 frames/s)."""

SWITCH_INTERVAL_S = 5e-4
"""Thread switch interval while a view is open, s (CPython's default is 5 ms)."""

ALIGN_WAIT_S = 0.1
"""Longest a frame or state request waits for the next row (the loop's SET done), s."""

_SINCE = re.compile("[0-9]{1,18}")
"""What ``/state?since=`` accepts: a row count in ASCII digits (anything else is a 400)."""

_COLS = ("t_s", "err_x_um", "err_y_um", "i_px_mA", "i_mx_mA", "i_py_mA", "i_my_mA")
_SOURCES = (
    ("t_s", 1.0, math.nan),
    ("err_x_m", 1e6, math.nan),
    ("err_y_m", 1e6, math.nan),
    *((f"i_{k}_A", 1e3, 0.0) for k in ("px", "mx", "py", "my")),
)  # row key, factor to the column's unit, value when missing


def plotly_js_path() -> Path:
    """The ``plotly.min.js`` bundled with the ``plotly`` Python package (served offline)."""
    import plotly

    path = Path(plotly.__file__).parent / "package_data" / "plotly.min.js"
    if not path.is_file():
        raise FileNotFoundError(f"plotly.min.js not found in {path.parent}")
    return path


class ViewedCamera:
    """A camera that hands each frame it returns to a :class:`LiveView` (by reference)."""

    def __init__(self, camera: Any, view: LiveView) -> None:
        self._camera = camera
        self._view = view

    def read(self, timeout_s: float = 1.0) -> Any:
        """The wrapped camera's next frame, offered to the view."""
        frame = self._camera.read(timeout_s)
        if frame is not None:
            self._view.offer_frame(frame)
        return frame

    def __getattr__(self, name: str) -> Any:
        return getattr(self._camera, name)


class LiveView:
    """The live-view web server of one run (a context manager).

    Parameters
    ----------
    port : int
        TCP port, 0 (any free port) or 1024-65535.
    host : str
        Interface to listen on (default loopback only).
    to_pixels : callable, optional
        ``(..., 2) m -> (..., 2) px`` (the camera calibration), for the overlays.
    path : array_like, shape (n, 2), optional
        The planned path, m.
    obstacles : sequence of (x, y, r), optional
        Circular obstacles of the scene, m.
    title : str
        Page title.
    align_wait_s : float
        Longest time a frame or state request waits for the loop's next row, s, in
        [0, 10] (default :data:`ALIGN_WAIT_S`; 0: serve at once, not aligned).
    """

    def __init__(
        self,
        port: int = 8765,
        host: str = "127.0.0.1",
        *,
        to_pixels: Callable[[Any], NDArray[np.float64]] | None = None,
        path: Any = None,
        obstacles: Any = (),
        title: str = "magcarrier rig",
        align_wait_s: float = ALIGN_WAIT_S,
    ) -> None:
        if port != 0:
            require_int("port", port, minimum=1024, maximum=65535)
        self.align_wait_s = require_in_range("align_wait_s", align_wait_s, 0.0, 10.0)
        self.host, self.title = host, title
        self.to_pixels = to_pixels
        self.path = None if path is None else np.asarray(path, dtype=float).reshape(-1, 2)
        self.obstacles = [tuple(map(float, o)) for o in obstacles]
        self.stop_requested = threading.Event()
        # control thread → view: plain stores and deque appends (atomic under the GIL)
        self._slot: tuple[int, Any] = (0, None)  # (frames offered, the newest frame)
        self._row: Mapping[str, Any] | None = None
        self._rows = 0
        self._new_row = threading.Condition()  # notified after each row (after its SET)
        self._recent: deque[tuple[int, Mapping[str, Any]]] = deque(maxlen=_HISTORY)
        # view threads only, under their lock
        self._lock = threading.Lock()
        self._served_no = 0
        self.frames_served = 0
        self._hist = np.full((_HISTORY, len(_COLS)), np.nan)
        self._hist_rows = 0  # rows converted into the history so far
        self._overlay: tuple[tuple[int, ...], Any, list[tuple[Any, int]]] | None = None
        self._outcome: str | None = None
        self._js = plotly_js_path().read_bytes()
        try:
            self._server = ThreadingHTTPServer((host, port), self._handler())
        except OSError as err:
            raise ParameterError("view port", port, f"a free TCP port ({err.strerror})") from None
        self._server.daemon_threads = True
        self.port = int(self._server.server_address[1])
        self._thread = threading.Thread(
            target=self._server.serve_forever, name="live-view", daemon=True
        )
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(min(self._switch, SWITCH_INTERVAL_S))
        self._thread.start()

    @property
    def url(self) -> str:
        """The page's address."""
        return f"http://{self.host}:{self.port}/"

    # -- control thread side (cheap: references only) ------------------------------------
    def offer_frame(self, frame: Any) -> None:
        """Hand over the newest frame (``.image``, ``.index``) by reference (no lock, no copy).

        It replaces the one before: a frame the view did not fetch in time is dropped
        (:attr:`view_drops`).
        """
        self._slot = (self._slot[0] + 1, frame)  # one store: only this thread writes it

    def offer_row(self, row: Mapping[str, Any]) -> None:
        """Hand over the newest dataset row by reference; raise ``KeyboardInterrupt``
        after the Stop button was pressed (the loop's Ctrl-C path).

        Pass as (or call from) the loop's ``on_status``. The row must not change later.
        """
        self._recent.append((self._rows, row))
        self._row = row
        self._rows += 1
        with self._new_row:  # the requests waiting for it are served now, in the idle time
            self._new_row.notify_all()
        if self.stop_requested.is_set():
            raise KeyboardInterrupt("stop pressed in the live view")

    @property
    def _frame(self) -> Any:
        """The newest frame offered (None before the first)."""
        return self._slot[1]

    @property
    def view_drops(self) -> int:
        """Frames offered that the view never served (replaced before a browser asked)."""
        offered, served = self._slot[0], self.frames_served
        pending = 1 if offered > self._served_no else 0  # the newest, not fetched yet
        return max(offered - served - pending, 0)

    def status_callback(
        self, other: Callable[[Mapping[str, Any]], None] | None = None
    ) -> Callable[[Mapping[str, Any]], None]:
        """An ``on_status`` that feeds the view, then calls ``other`` (e.g. the status line)."""

        def on_status(row: Mapping[str, Any]) -> None:
            if other is not None:
                other(row)
            self.offer_row(row)

        return on_status

    def finish(self, outcome: str) -> None:
        """Show the run's outcome (the page keeps being served until :meth:`close`)."""
        with self._lock:
            self._outcome = outcome

    # -- server side ---------------------------------------------------------------------
    def wait_for_row(self, timeout_s: float | None = None) -> bool:
        """Block (a server thread) until the loop offers its next row, at most ``timeout_s``.

        Parameters
        ----------
        timeout_s : float, optional
            Longest wait, s, in [0, 10] (default :attr:`align_wait_s`).

        Returns
        -------
        bool
            True if a row came (its frame's SET is done); False on timeout, at once
            once the run has finished (:meth:`finish`: no rows will come).
        """
        t = (
            self.align_wait_s
            if timeout_s is None
            else require_in_range("timeout_s", timeout_s, 0.0, 10.0)
        )
        if self._outcome is not None or t == 0:
            return False
        n0 = self._rows
        with self._new_row:
            return self._new_row.wait_for(lambda: self._rows != n0, timeout=t)

    def _history(self) -> tuple[NDArray[np.float64], int]:
        """The plot history (oldest first, at most :data:`_HISTORY` rows, in :data:`_COLS`
        units) and the number of rows it ends at; converts only the rows new since the last
        call (view threads, under the view's lock)."""
        recent = self._recent.copy()  # C-level copy: consistent while the loop appends
        rows = [r for k, r in recent if k >= self._hist_rows]
        if rows:
            new = len(rows)
            vals = np.array(
                [[float(r.get(k, d)) for k, _, d in _SOURCES] for r in rows], dtype=float
            ) * np.array([f for _, f, _ in _SOURCES])
            self._hist = np.vstack([self._hist[new:], vals])
            self._hist_rows = recent[-1][0] + 1
        held = min(self._hist_rows, _HISTORY)
        return self._hist[_HISTORY - held :], self._hist_rows

    def state(self, since: int = 0) -> dict[str, Any]:
        """What ``/state`` returns: status numbers and the plot history.

        Parameters
        ----------
        since : int
            Rows the caller already has: the history holds only the later ones (of the
            last :data:`_HISTORY`); ``history_end`` is the count to ask with next time.

        Returns
        -------
        dict
            JSON-ready (no NaN: missing values are ``None``):

            - ``frame`` (int): frames offered so far;
            - ``rows``, ``history_end`` (int): rows offered so far;
            - ``fps`` (float or None): frame rate over the last :data:`_FPS_ROWS` rows
              of the whole history (whatever ``since`` is), frames/s; None with fewer
              than two rows;
            - ``latency_ms`` (float or None): the newest row's loop latency, ms;
            - ``dropped`` (int or None): the camera's dropped frames (newest row);
            - ``view_drops`` (int): see :attr:`view_drops`;
            - ``outcome`` (str): the run's outcome, else ``"stopping"`` or ``"running"``;
            - ``row`` (dict): the newest row as it is (SI units);
            - ``history`` (dict of list): the rows after ``since``, oldest first, one
              list per column of :data:`_COLS` (s, µm, mA).
        """
        with self._lock:
            row = dict(self._row or {})
            hist, end = self._history()
            outcome = self._outcome
            frame_no = self._slot[0]
        t = hist[-_FPS_ROWS:, 0]  # the rate from the whole history, not the rows sent
        t = t[np.isfinite(t)]
        fps = (t.size - 1) / (t[-1] - t[0]) if t.size > 1 and t[-1] > t[0] else None
        hist = hist[max(hist.shape[0] - max(end - max(int(since), 0), 0), 0) :]

        def clean(v: Any) -> Any:
            if isinstance(v, float | np.floating):
                return float(v) if math.isfinite(v) else None
            if isinstance(v, np.integer | np.bool_):
                return v.item()
            return v

        return {
            "frame": frame_no,
            "rows": end,
            "history_end": end,
            "fps": fps,
            "latency_ms": None if row.get("latency_s") is None else row["latency_s"] * 1e3,
            "dropped": row.get("dropped_frames"),
            "view_drops": self.view_drops,
            "outcome": outcome or ("stopping" if self.stop_requested.is_set() else "running"),
            "row": {k: clean(v) for k, v in row.items()},
            "history": {c: [clean(x) for x in hist[:, j].tolist()] for j, c in enumerate(_COLS)},
        }

    def jpeg(self) -> bytes | None:
        """The newest frame with the overlays, as JPEG (None before the first frame)."""
        import cv2

        (no, frame), row = self._slot, dict(self._row or {})
        if frame is None or frame.image.size == 0:
            return None
        img = frame.image.copy()
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        self._draw(img, row)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
        with self._lock:
            if no > self._served_no:  # a frame counts once, however often it is fetched
                self._served_no = no
                self.frames_served += 1
        return buf.tobytes() if ok else None

    def _px(self, xy: Any) -> NDArray[np.float64] | None:
        if self.to_pixels is None:
            return None
        p = np.asarray(self.to_pixels(np.asarray(xy, dtype=float)), dtype=float)
        return p if np.all(np.isfinite(p)) else None

    def _static_overlay(self) -> tuple[Any, list[tuple[Any, int]]]:
        """The planned path (polyline, px) and the obstacles (centre, radius px), computed
        once per path/calibration/obstacle set."""
        key = (id(self.path), id(self.to_pixels), hash(tuple(self.obstacles)))
        if self._overlay is None or self._overlay[0] != key:
            line = None
            if self.path is not None and self.to_pixels is not None:
                pts = self._px(self.path)
                line = None if pts is None else np.rint(pts).astype(np.int32)
            circles = []
            for x, y, r in self.obstacles:
                c, e = self._px([x, y]), self._px([x + r, y])
                if c is not None and e is not None:
                    rad = round(float(np.hypot(*(e - c))))
                    circles.append((tuple(int(v) for v in np.rint(c)), rad))
            self._overlay = (key, line, circles)
        return self._overlay[1], self._overlay[2]

    def _draw(self, img: NDArray[np.uint8], row: dict[str, Any]) -> None:
        import cv2

        line, circles = self._static_overlay()
        if line is not None:
            cv2.polylines(img, [line], False, (255, 160, 0), 1)
        for c, rad in circles:
            cv2.circle(img, c, rad, (80, 80, 220), 1)
        for key, color, size in (("ref", (0, 200, 0), 6), ("est", (0, 220, 255), 4)):
            xy = (row.get(f"{key}_x_m"), row.get(f"{key}_y_m"))
            if None not in xy:
                p = self._px(xy)
                if p is not None:
                    cv2.drawMarker(img, tuple(np.rint(p).astype(int)), color,
                                   cv2.MARKER_CROSS, 2 * size, 1)  # fmt: skip
        if row.get("det_x_px") is not None and row.get("det_radius_px") is not None:
            c = (round(row["det_x_px"]), round(row["det_y_px"]))
            cv2.circle(img, c, round(row["det_radius_px"]) + 2, (0, 0, 255), 1)

    def _handler(self) -> type[BaseHTTPRequestHandler]:
        view = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:  # quiet
                return

            def _send(self, code: int, body: bytes, ctype: str) -> None:
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                    self.wfile.write(body)

            def do_GET(self) -> None:
                route, _, query = self.path.partition("?")
                if route == "/":
                    self._send(200, _page(view.title).encode(), "text/html; charset=utf-8")
                elif route == "/plotly.min.js":
                    self._send(200, view._js, "application/javascript")
                elif route == "/state":
                    since = parse_qs(query).get("since", ["0"])[0]
                    if _SINCE.fullmatch(since) is None:  # not "²", "-1", "1e3", 5000 digits
                        self._send(400, b"since: a row count (1 to 18 ASCII digits)", "text/plain")
                        return
                    view.wait_for_row()
                    body = json.dumps(view.state(int(since)), allow_nan=False).encode()
                    self._send(200, body, "application/json")
                elif route == "/frame.jpg":
                    view.wait_for_row()
                    jpg = view.jpeg()
                    if jpg is None:
                        self._send(204, b"", "image/jpeg")
                    else:
                        self._send(200, jpg, "image/jpeg")
                else:
                    self._send(404, b"not found", "text/plain")

            def do_POST(self) -> None:
                if self.path.split("?", 1)[0] == "/stop":
                    view.stop_requested.set()
                    self._send(200, b'{"stopping": true}', "application/json")
                else:
                    self._send(404, b"not found", "text/plain")

        return Handler

    def close(self) -> None:
        """Stop the server (and restore the thread switch interval)."""
        self._server.shutdown()
        self._server.server_close()
        sys.setswitchinterval(self._switch)

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def attach(loop: Any, view: LiveView) -> Any:
    """Show ``loop``'s run in ``view``: wrap its camera, chain its ``on_status``, and take its
    calibration and reference (sampled over its duration) for the overlays. Returns ``loop``.

    The loop itself is unchanged: its camera and ``on_status`` are the only seams used.
    """
    view.to_pixels = loop.to_pixels
    if view.path is None:
        t = np.linspace(0.0, float(loop.reference_duration), 400)
        view.path = np.array([np.asarray(loop.reference(float(x))[0], dtype=float) for x in t])
    loop.camera = ViewedCamera(loop.camera, view)
    loop.on_status = view.status_callback(loop.on_status)
    return loop


def scene_obstacles(scene: Mapping[str, Any] | None) -> list[tuple[float, float, float]]:
    """``(x, y, r)`` of a scene's obstacles from its ``to_dict()`` (as in ``meta.json``), m."""
    if not scene:
        return []
    return [(*o["center"], o["radius"]) for o in scene.get("obstacle", [])]


def _page(title: str) -> str:
    return _PAGE.replace("__TITLE__", title).replace("__HISTORY__", str(_HISTORY))


_PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>__TITLE__</title>
<script src="/plotly.min.js"></script>
<style>
 body { font-family: sans-serif; margin: 10px; background: #fafafa; }
 #top { display: flex; gap: 14px; align-items: flex-start; }
 #frame { border: 1px solid #999; width: 640px; background: #222; min-height: 480px; }
 #status td { padding: 2px 8px; } #status td:first-child { color: #555; }
 #stop { font-size: 20px; padding: 8px 26px; background: #c62828; color: white;
         border: none; border-radius: 5px; cursor: pointer; margin-top: 10px; }
 .plot { width: 640px; height: 230px; }
</style></head>
<body>
<h3>__TITLE__</h3>
<div id="top">
 <div><img id="frame" alt="live frame"></div>
 <div>
  <table id="status">
   <tr><td>outcome</td><td id="s-outcome">-</td></tr>
   <tr><td>frame</td><td id="s-frame">-</td></tr>
   <tr><td>time</td><td id="s-t">-</td></tr>
   <tr><td>frame rate</td><td id="s-fps">-</td></tr>
   <tr><td>loop latency</td><td id="s-lat">-</td></tr>
   <tr><td>camera drops</td><td id="s-drop">-</td></tr>
   <tr><td>view drops</td><td id="s-vdrop">-</td></tr>
   <tr><td>error</td><td id="s-err">-</td></tr>
  </table>
  <button id="stop">Stop</button>
  <p style="color:#555;font-size:12px">red: detection, yellow: estimate, green: reference,<br>
  blue: planned path, dark red: obstacles</p>
 </div>
</div>
<div id="err" class="plot"></div>
<div id="cur" class="plot"></div>
<script>
const fmt = (v, d, u) => (v === null || v === undefined) ? "-" : v.toFixed(d) + (u || "");
Plotly.newPlot("err", [{x: [], y: [], name: "x error"}, {x: [], y: [], name: "y error"}],
  {title: {text: "tracking error (µm)"}, margin: {t: 40, b: 40}, xaxis: {title: {text: "t (s)"}}});
Plotly.newPlot("cur", ["+x", "-x", "+y", "-y"].map(n => ({x: [], y: [], name: "I " + n})),
  {title: {text: "coil currents (mA)"}, margin: {t: 40, b: 40}, xaxis: {title: {text: "t (s)"}}});
let busy = false, imgBusy = false, updates = 0, have = 0;
async function tick() {
  if (busy) return; busy = true;
  try {
    const s = await (await fetch("/state?since=" + have)).json();
    const h = s.history, r = s.row;
    document.getElementById("s-outcome").textContent = s.outcome;
    document.getElementById("s-frame").textContent = s.frame;
    document.getElementById("s-t").textContent = fmt(r.t_s, 2, " s");
    document.getElementById("s-fps").textContent = fmt(s.fps, 1, " /s");
    document.getElementById("s-lat").textContent = fmt(s.latency_ms, 2, " ms");
    document.getElementById("s-drop").textContent = s.dropped === null ? "-" : s.dropped;
    document.getElementById("s-vdrop").textContent = s.view_drops;
    const e = (r.err_x_m === null || r.err_x_m === undefined) ? null : Math.hypot(r.err_x_m, r.err_y_m) * 1e6;
    document.getElementById("s-err").textContent = fmt(e, 1, " µm");
    if (h.t_s.length) {  // only the rows new since the last request: append them
      Plotly.extendTraces("err", {x: [h.t_s, h.t_s], y: [h.err_x_um, h.err_y_um]}, [0, 1], __HISTORY__);
      Plotly.extendTraces("cur", {x: [h.t_s, h.t_s, h.t_s, h.t_s],
                                  y: [h.i_px_mA, h.i_mx_mA, h.i_py_mA, h.i_my_mA]}, [0, 1, 2, 3], __HISTORY__);
    }
    have = s.history_end;
    updates += 1; document.body.dataset.updates = updates;
    document.body.dataset.outcome = s.outcome; document.body.dataset.frame = s.frame;
  } catch (err) { document.getElementById("s-outcome").textContent = "server gone"; }
  busy = false;
}
function nextFrame() {
  if (imgBusy) return; imgBusy = true;
  const img = document.getElementById("frame");
  img.onload = () => { imgBusy = false; document.body.dataset.images = (+(document.body.dataset.images || 0)) + 1; };
  img.onerror = () => { imgBusy = false; };
  img.src = "/frame.jpg?n=" + Date.now();
}
document.getElementById("stop").onclick = async () => {
  document.getElementById("stop").disabled = true;
  await fetch("/stop", {method: "POST"});
};
setInterval(tick, 200); setInterval(nextFrame, 100);
</script></body></html>
"""
