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
through the loop's existing ``on_status`` callback): no copy, no encoding. Drawing
and JPEG encoding happen in the server's threads when the browser asks, on the newest
frame only, so a slow browser simply gets fewer frames (the view's own drops, counted
in ``/state``).
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.validation import ParameterError, require_int

__all__ = ["LiveView", "ViewedCamera", "attach", "plotly_js_path", "scene_obstacles"]

_HISTORY = 900
"""Rows kept for the scrolling plots (30 s at 30 frames/s)."""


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
    ) -> None:
        if port != 0:
            require_int("port", port, minimum=1024, maximum=65535)
        self.host, self.title = host, title
        self.to_pixels = to_pixels
        self.path = None if path is None else np.asarray(path, dtype=float).reshape(-1, 2)
        self.obstacles = [tuple(map(float, o)) for o in obstacles]
        self.stop_requested = threading.Event()
        self._lock = threading.Lock()
        self._frame: Any = None
        self._frame_no = 0
        self._served_no = -1
        self.view_drops = 0
        self.frames_served = 0
        self._row: dict[str, Any] | None = None
        self._rows = 0
        self._history: deque[tuple[float, ...]] = deque(maxlen=_HISTORY)
        self._outcome: str | None = None
        self._arrivals: deque[float] = deque(maxlen=60)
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
        self._thread.start()

    @property
    def url(self) -> str:
        """The page's address."""
        return f"http://{self.host}:{self.port}/"

    # -- control thread side (cheap: references only) ------------------------------------
    def offer_frame(self, frame: Any) -> None:
        """Keep a reference to the newest frame (``.image``, ``.index``)."""
        with self._lock:
            if self._frame_no > self._served_no + 1 and self._frame is not None:
                self.view_drops += 1  # the previous one was never fetched
            self._frame = frame
            self._frame_no += 1

    def offer_row(self, row: Mapping[str, Any]) -> None:
        """Keep the newest dataset row and its plot values; raise ``KeyboardInterrupt``
        after the Stop button was pressed (the loop's Ctrl-C path).

        Pass as (or call from) the loop's ``on_status``.
        """
        g = row.get
        with self._lock:
            self._row = dict(row)
            self._rows += 1
            self._arrivals.append(time.monotonic())
            self._history.append(
                (
                    float(g("t_s", math.nan)),
                    float(g("err_x_m", math.nan)) * 1e6,
                    float(g("err_y_m", math.nan)) * 1e6,
                    *(float(g(f"i_{k}_A", 0.0)) * 1e3 for k in ("px", "mx", "py", "my")),
                )
            )
        if self.stop_requested.is_set():
            raise KeyboardInterrupt("stop pressed in the live view")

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
    def state(self) -> dict[str, Any]:
        """What ``/state`` returns: status numbers and the plot history."""
        with self._lock:
            row = dict(self._row or {})
            hist = np.array(self._history, dtype=float).reshape(-1, 7)
            arr = list(self._arrivals)
            outcome = self._outcome
            frame_no = self._frame_no
        fps = (len(arr) - 1) / (arr[-1] - arr[0]) if len(arr) > 1 and arr[-1] > arr[0] else None

        def clean(v: Any) -> Any:
            if isinstance(v, float | np.floating):
                return float(v) if math.isfinite(v) else None
            if isinstance(v, np.integer | np.bool_):
                return v.item()
            return v

        cols = ["t_s", "err_x_um", "err_y_um", "i_px_mA", "i_mx_mA", "i_py_mA", "i_my_mA"]
        return {
            "frame": frame_no,
            "rows": self._rows,
            "fps": fps,
            "latency_ms": None if row.get("latency_s") is None else row["latency_s"] * 1e3,
            "dropped": row.get("dropped_frames"),
            "view_drops": self.view_drops,
            "outcome": outcome or ("stopping" if self.stop_requested.is_set() else "running"),
            "row": {k: clean(v) for k, v in row.items()},
            "history": {c: [clean(x) for x in hist[:, j]] for j, c in enumerate(cols)},
        }

    def jpeg(self) -> bytes | None:
        """The newest frame with the overlays, as JPEG (None before the first frame)."""
        import cv2

        with self._lock:
            frame, row, no = self._frame, dict(self._row or {}), self._frame_no
            self._served_no = no
        if frame is None or frame.image.size == 0:
            return None
        img = frame.image.copy()
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        self._draw(img, row)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
        self.frames_served += 1
        return buf.tobytes() if ok else None

    def _px(self, xy: Any) -> NDArray[np.float64] | None:
        if self.to_pixels is None:
            return None
        p = np.asarray(self.to_pixels(np.asarray(xy, dtype=float)), dtype=float)
        return p if np.all(np.isfinite(p)) else None

    def _draw(self, img: NDArray[np.uint8], row: dict[str, Any]) -> None:
        import cv2

        if self.path is not None and self.to_pixels is not None:
            pts = self._px(self.path)
            if pts is not None:
                cv2.polylines(img, [np.rint(pts).astype(np.int32)], False, (255, 160, 0), 1)
        for x, y, r in self.obstacles:
            c = self._px([x, y])
            e = self._px([x + r, y])
            if c is not None and e is not None:
                rad = round(float(np.hypot(*(e - c))))
                cv2.circle(img, tuple(np.rint(c).astype(int)), rad, (80, 80, 220), 1)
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
                route = self.path.split("?", 1)[0]
                if route == "/":
                    self._send(200, _page(view.title).encode(), "text/html; charset=utf-8")
                elif route == "/plotly.min.js":
                    self._send(200, view._js, "application/javascript")
                elif route == "/state":
                    body = json.dumps(view.state(), allow_nan=False).encode()
                    self._send(200, body, "application/json")
                elif route == "/frame.jpg":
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
        """Stop the server."""
        self._server.shutdown()
        self._server.server_close()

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
    return _PAGE.replace("__TITLE__", title)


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
let busy = false, imgBusy = false, updates = 0;
async function tick() {
  if (busy) return; busy = true;
  try {
    const s = await (await fetch("/state")).json();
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
    Plotly.update("err", {x: [h.t_s, h.t_s], y: [h.err_x_um, h.err_y_um]});
    Plotly.update("cur", {x: [h.t_s, h.t_s, h.t_s, h.t_s],
                          y: [h.i_px_mA, h.i_mx_mA, h.i_py_mA, h.i_my_mA]});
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
