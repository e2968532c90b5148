"""The live view of a rig run: server, Stop through the Ctrl-C path, a real browser.

The browser test drives the Debian ``chromium`` (``make apt-deps`` installs it) with
Playwright's Python API (no browser download); it skips, saying why, only where
Chromium or Playwright is not installed.
"""

from __future__ import annotations

import json
import os
import shutil
import threading
import time
import urllib.request
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from magcarrier.rig.run.live_view import (
    LiveView,
    ViewedCamera,
    attach,
    plotly_js_path,
    scene_obstacles,
)
from magcarrier.validation import ParameterError

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _get(url: str) -> tuple[int, bytes, str]:
    with urllib.request.urlopen(url, timeout=5) as r:
        return r.status, r.read(), r.headers.get("Content-Type", "")


def _row(k: int) -> dict:
    return {
        "t_s": k / 30, "frame_index": k, "err_x_m": 1e-6 * k, "err_y_m": -2e-6, "i_px_A": 0.1,
        "i_mx_A": 0.0, "i_py_A": 0.05, "i_my_A": 0.0, "latency_s": 2e-3, "dropped_frames": 0,
        "det_x_px": 320.0, "det_y_px": 240.0, "det_radius_px": 7.0, "est_x_m": 0.0,
        "est_y_m": 0.0, "ref_x_m": 1e-4, "ref_y_m": 0.0,
    }  # fmt: skip


def test_server_serves_page_state_frame_and_stop():
    frame = SimpleNamespace(image=np.full((48, 64, 3), 90, np.uint8), index=0)
    with LiveView(0, to_pixels=lambda xy: np.asarray(xy) / 7e-6 + [32, 24]) as view:
        code, body, ctype = _get(view.url)
        assert code == 200 and b"plotly.min.js" in body and "text/html" in ctype
        assert b"cdn" not in body.lower()  # offline: the page loads nothing from elsewhere
        code, js, _ = _get(view.url + "plotly.min.js")
        assert js == plotly_js_path().read_bytes()
        assert urllib.request.urlopen(view.url + "frame.jpg", timeout=5).status == 204
        view.offer_frame(frame)
        for k in range(5):
            view.offer_row(_row(k))
        code, jpg, ctype = _get(view.url + "frame.jpg")
        assert ctype == "image/jpeg" and jpg[:2] == b"\xff\xd8"
        state = json.loads(_get(view.url + "state")[1])
        assert state["rows"] == 5 and state["outcome"] == "running"
        assert state["history"]["err_x_um"] == pytest.approx([0, 1, 2, 3, 4])
        assert state["history"]["i_px_mA"] == pytest.approx([100.0] * 5)
        req = urllib.request.Request(view.url + "stop", data=b"", method="POST")
        assert urllib.request.urlopen(req, timeout=5).status == 200
        with pytest.raises(KeyboardInterrupt):  # the loop's Ctrl-C path
            view.offer_row(_row(5))
        assert json.loads(_get(view.url + "state")[1])["outcome"] == "stopping"
        with pytest.raises(urllib.error.HTTPError):
            _get(view.url + "nothing")


def test_view_counts_its_own_drops_and_validates_the_port():
    with LiveView(0) as view:
        for k in range(4):  # never fetched: the view drops them, the loop does not wait
            view.offer_frame(SimpleNamespace(image=np.zeros((4, 4, 3), np.uint8), index=k))
        assert view.view_drops == 3
    with pytest.raises(ParameterError, match="port"):
        LiveView(80)
    with LiveView(0) as a, pytest.raises(ParameterError, match="free TCP port"):
        LiveView(a.port)


@pytest.mark.e2e
def test_viewed_camera_passes_frames_through():
    class Cam:
        fps, dropped = 30.0, 0

        def read(self, timeout_s=1.0):
            return SimpleNamespace(image=np.zeros((2, 2, 3), np.uint8), index=7)

    with LiveView(0) as view:
        cam = ViewedCamera(Cam(), view)
        assert cam.read().index == 7 and cam.fps == 30.0
        assert view._frame.index == 7


def _sim_run(tmp_path: Path, view: LiveView, on_status=None):
    """A lockstep simulated run of the paper scene, its loop attached to ``view``; it ends
    only by the view's Stop (no time limit within the test's reach)."""
    from magcarrier.planning.scene import Scene, scene_path
    from magcarrier.rig.boards.simulated_rig import SimRig
    from magcarrier.rig.run.dataset import Recorder
    from magcarrier.rig.run.loop import LoopConfig
    from magcarrier.rig.run.session import plan_reference, rig_controller

    scene = Scene.load(scene_path("paper"))
    _, traj = plan_reference(scene, 58e-6)
    rig = SimRig(traj, board="auto", seed=1, watchdog_timeout_s=2.0, link_timeout_s=0.5)
    rec = Recorder(tmp_path, "view", rig.meta())
    endless = LoopConfig(max_duration_s=3600.0, settle_s=3600.0, timeout_after_end_s=3600.0)
    loop = rig.build_loop(
        traj, rig_controller("anpid"), recorder=rec, config=endless, on_status=on_status
    )
    view.obstacles = scene_obstacles(scene.to_dict())
    return rig, attach(loop, view)


@pytest.mark.e2e
def test_stop_in_the_view_ends_a_simulated_run_as_interrupted(tmp_path):
    from magcarrier.rig.run.dataset import load

    with LiveView(0) as view:

        def press_stop_at_frame_40(row):  # as the Stop button does (lockstep: deterministic)
            if row["frame_index"] >= 40:
                view.stop_requested.set()

        rig, loop = _sim_run(tmp_path, view, on_status=press_stop_at_frame_40)
        try:
            res = loop.run()
        finally:
            rig.close()
    assert res.outcome == "interrupted"
    ds = load(res.path)
    assert ds.meta["coils_off"] == "host" and ds.n_rows == res.frames == 41


def test_simrig_watchdog_option_is_validated():
    from magcarrier.rig.boards.simulated_rig import SimRigOptions

    with pytest.raises(ParameterError, match="watchdog_timeout_s"):
        SimRigOptions(watchdog_timeout_s=10.0)


@pytest.mark.e2e
@pytest.mark.skipif(CHROMIUM is None, reason="Debian chromium is not installed (make apt-deps)")
def test_browser_sees_frames_and_plots_update_and_stops_the_run(tmp_path):
    pw = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    from magcarrier.rig.run.dataset import load

    with LiveView(0) as view:
        rig, loop = _sim_run(tmp_path, view)
        box: dict = {}
        worker = threading.Thread(target=lambda: box.update(res=loop.run()), daemon=True)
        worker.start()
        try:
            with pw.sync_playwright() as p:
                browser = p.chromium.launch(
                    executable_path=CHROMIUM,
                    args=["--headless", "--no-sandbox", "--disable-gpu",
                          "--disable-background-networking", "--disable-dev-shm-usage"],
                )  # fmt: skip
                page = browser.new_page(viewport={"width": 1200, "height": 1000})
                page.goto(view.url, wait_until="domcontentloaded", timeout=120_000)
                wait = 120_000  # generous: the machine may be shared
                page.wait_for_function("(+document.body.dataset.images || 0) >= 3", timeout=wait)
                page.wait_for_function("(+document.body.dataset.updates || 0) >= 3", timeout=wait)
                f0 = int(page.evaluate("document.body.dataset.frame"))
                page.wait_for_function(f"+document.body.dataset.frame > {f0 + 10}", timeout=wait)
                n_err = page.evaluate("document.getElementById('err').data[0].x.length")
                assert n_err > 5  # the scrolling plot holds the run's rows
                # the README's screenshot is refreshed only on request (it is a tracked file)
                shot = Path(os.environ.get("MAGCARRIER_SCREENSHOT", tmp_path / "live_view.png"))
                shot.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(shot))
                assert shot.stat().st_size > 10_000  # a rendered page, not a blank one
                page.click("#stop")
                worker.join(120)
                assert not worker.is_alive()
                browser.close()
        finally:
            view.stop_requested.set()
            worker.join(60)
            rig.close()
    res = box["res"]
    assert res.outcome == "interrupted"
    ds = load(res.path)
    assert ds.meta["outcome"] == "interrupted" and ds.meta["coils_off"] == "host"
    assert ds.n_rows == res.frames  # every frame recorded
    assert np.all(np.diff(ds["frame_index"]) >= 1)


def test_state_since_sends_only_new_rows_and_keeps_the_last_900():
    with LiveView(0) as view:
        for k in range(1000):
            view.offer_row(_row(k))
        full = json.loads(_get(view.url + "state")[1])
        assert full["rows"] == full["history_end"] == 1000
        # the last 900 rows, converted to µm (independently: 1e-6·k m → k µm)
        assert full["history"]["err_x_um"] == pytest.approx(np.arange(100, 1000))
        assert json.loads(_get(view.url + "state?since=1000")[1])["history"]["t_s"] == []
        for k in range(1000, 1003):
            view.offer_row(_row(k))
        part = json.loads(_get(view.url + "state?since=1000")[1])
        assert part["history"]["err_x_um"] == pytest.approx([1000, 1001, 1002])
        assert part["history_end"] == 1003


def test_frame_rate_comes_from_the_whole_history_not_the_rows_sent():
    """The page polls with ``since`` = what it has: 0-6 new rows each time. The rate must
    not depend on that (it flickered to "-" when 0-1 rows were new)."""
    with LiveView(0) as view:
        for k in range(100):  # 10 frames/s for 2 s, then 30 frames/s for the last 80 rows
            view.offer_row({**_row(k), "t_s": k / 10 if k < 20 else 1.9 + (k - 19) / 30})
        for since in (0, 98, 99, 100):  # 2, 1 and 0 rows new: the same rate
            s = json.loads(_get(view.url + f"state?since={since}")[1])
            assert len(s["history"]["t_s"]) == 100 - since
            assert s["fps"] == pytest.approx(30.0)  # the last 60 rows are all at 30/s
        view.offer_row({**_row(100), "t_s": 1.9 + 81 / 30 + 1.0})  # a 1 s gap in the window
        s = json.loads(_get(view.url + "state?since=101")[1])
        assert s["fps"] == pytest.approx(59 / (59 / 30 + 1.0))  # 60 rows over 59/30 s + 1 s
    with LiveView(0) as view:  # fewer than two rows: no rate
        assert json.loads(_get(view.url + "state")[1])["fps"] is None
        view.offer_row(_row(0))
        assert json.loads(_get(view.url + "state?since=1")[1])["fps"] is None


@pytest.mark.parametrize("since", ["%C2%B2", "-1", "1e3", "abc", "1.5", "+3", "9" * 19, "0" * 5000])
def test_a_malformed_since_is_a_400_and_the_server_keeps_serving(since):
    with LiveView(0) as view:
        view.offer_row(_row(0))
        with pytest.raises(urllib.error.HTTPError) as err:  # "²" is a digit to str.isdigit
            _get(view.url + f"state?since={since}")
        assert err.value.code == 400 and b"since" in err.value.read()
        assert json.loads(_get(view.url + "state?since=")[1])["rows"] == 1  # blank: 0
        assert len(json.loads(_get(view.url + "state?since=0")[1])["history"]["t_s"]) == 1


def test_the_control_thread_only_hands_over_references():
    class Poison(float):  # a value the control thread must never convert
        def __float__(self):
            raise AssertionError("converted")

    import sys

    before = sys.getswitchinterval()
    with LiveView(0) as view:
        assert sys.getswitchinterval() <= 5e-4
        frame = SimpleNamespace(image=np.zeros((8, 8, 3), np.uint8), index=0)
        view.offer_frame(frame)
        row = {**_row(0), "err_x_m": Poison(1.0)}
        view.offer_row(row)  # no conversion, no copy: nothing raises here
        assert view._frame is frame and view._row is row
        for _ in range(3):  # the same frame fetched again is not a new frame served
            assert _get(view.url + "frame.jpg")[0] == 200
        assert view.frames_served == 1 and view.view_drops == 0
        with pytest.raises(AssertionError, match="converted"):  # the view's side converts
            view.state()
    assert sys.getswitchinterval() == before


def test_page_waits_for_first_frame_without_error():
    with LiveView(0) as view:
        state = json.loads(_get(view.url + "state")[1])
        assert state["rows"] == 0 and state["history"]["t_s"] == []
        time.sleep(0.05)


def test_a_request_is_served_right_after_the_next_row():
    """/state and /frame.jpg wait for the loop's next row (its frame's SET done) and are
    answered on it, in the idle part of the frame period; with no rows coming they are
    answered after ``align_wait_s``, and at once after ``finish``."""
    frame = SimpleNamespace(image=np.full((48, 64, 3), 90, np.uint8), index=0)
    with LiveView(0, align_wait_s=5.0) as view:
        waiting = threading.Event()
        real_wait = view.wait_for_row

        def wait_for_row(timeout_s=None):
            waiting.set()
            return real_wait(timeout_s)

        view.wait_for_row = wait_for_row
        view.offer_frame(frame)
        view.offer_row(_row(0))
        for k, route in enumerate(("state?since=0", "frame.jpg")):
            got = {}

            def fetch(route=route, got=got):
                got["code"] = _get(view.url + route)[0]
                got["done"] = time.perf_counter()

            waiting.clear()
            th = threading.Thread(target=fetch)
            th.start()
            assert waiting.wait(5)
            time.sleep(0.05)  # the handler is in (or about to enter) its 5 s wait
            assert "done" not in got  # no answer before a row
            offered = time.perf_counter()
            for j in range(10):  # a row every 0.2 s (a later one if it began waiting late)
                view.offer_row(_row(10 * k + j + 1))
                th.join(0.2)
                if not th.is_alive():
                    break
            th.join(10)
            assert got["code"] == 200 and got["done"] >= offered
            assert got["done"] - offered < 2.5  # on a row, far sooner than the 5 s wait
        assert not view.wait_for_row(0.01)  # no row within 10 ms
        view.finish("reached")
        t0 = time.perf_counter()
        assert not view.wait_for_row(5.0)  # finished: no rows will come, no wait
        assert time.perf_counter() - t0 < 1.0
    for bad in (-1.0, 11.0, float("nan")):
        with pytest.raises(ValueError, match="align_wait_s"):
            LiveView(0, align_wait_s=bad)
    with LiveView(0, align_wait_s=0.0) as view:  # 0: serve at once, not aligned
        assert not view.wait_for_row()
        with pytest.raises(ValueError, match="timeout_s"):
            view.wait_for_row(-1.0)
