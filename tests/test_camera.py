"""Cameras: newest-frame grabbing, replay from files, the simulated camera."""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest

from magcarrier.rig.run.cameras import (
    CameraError,
    OpenCVCamera,
    ReplayCamera,
    SimulatedCamera,
    open_camera,
)


class FakeCapture:
    """A VideoCapture stand-in whose frames come only when the test releases them."""

    def __init__(self, opened: bool = True, frames: int | None = None) -> None:
        self.opened = opened
        self.gate = threading.Semaphore(0)
        self.made = 0
        self.limit = frames
        self.released = False

    def isOpened(self):
        return self.opened

    def set(self, prop, value):
        return True

    def get(self, prop):
        return 0.0

    def read(self):
        if self.limit is not None and self.made >= self.limit:
            return False, None
        if not self.gate.acquire(timeout=5):
            return False, None
        img = np.full((4, 4, 3), self.made % 256, np.uint8)
        self.made += 1
        return True, img

    def release(self):
        self.released = True
        self.gate.release(100)


def _wait_until(cond, timeout=5.0):
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError("condition not reached")
        time.sleep(0.001)


def test_opencv_camera_hands_the_newest_frame_and_counts_drops():
    fake = FakeCapture()
    fake.gate.release()  # the first frame, needed by the constructor
    cam = OpenCVCamera(0, capture_factory=lambda src: fake)
    try:
        f0 = cam.read(timeout_s=2)
        assert f0.index == 0 and f0.image[0, 0, 0] == 0
        fake.gate.release(5)  # five frames arrive while the loop is busy
        _wait_until(lambda: fake.made == 6 and cam._box._frame.index == 5)
        f = cam.read(timeout_s=2)
        assert f.index == 5 and f.image[0, 0, 0] == 5  # the newest, not the stale next one
        assert cam.dropped == 4
        assert f.t >= f0.t and f.arrival == f.t
        with pytest.raises(CameraError, match="no frame within"):
            cam.read(timeout_s=0.05)  # nothing newer
    finally:
        fake.gate.release(100)  # let the grabber's pending read return
        cam.close()
    assert fake.released


def test_opencv_camera_errors():
    with pytest.raises(CameraError, match="cannot open camera"):
        OpenCVCamera(3, capture_factory=lambda src: FakeCapture(opened=False))
    with pytest.raises(CameraError, match="gave no frame"):
        OpenCVCamera(3, capture_factory=lambda src: FakeCapture(frames=0))
    with pytest.raises(ValueError, match="first_frame_timeout_s"):
        OpenCVCamera(3, capture_factory=lambda src: FakeCapture(), first_frame_timeout_s=0)


def test_opencv_camera_end_of_stream_returns_none():
    fake = FakeCapture(frames=1)
    fake.gate.release()
    cam = OpenCVCamera("x", capture_factory=lambda src: fake)
    assert cam.read().index == 0
    assert cam.read(timeout_s=2) is None
    cam.close()


def _frames(n):
    return [np.full((12, 16, 3), 20 * k, np.uint8) for k in range(n)]


def test_replay_folder_in_order(tmp_path):
    for k, img in enumerate(_frames(4)):
        cv2.imwrite(str(tmp_path / f"f{k:03d}.png"), img)
    (tmp_path / "notes.txt").write_text("ignored")
    cam = ReplayCamera(tmp_path, fps=25)
    got = []
    while (f := cam.read()) is not None:
        got.append(f)
    assert [f.index for f in got] == [0, 1, 2, 3]
    np.testing.assert_allclose([f.t for f in got], np.arange(4) / 25)
    assert [int(f.image[0, 0, 0]) for f in got] == [0, 20, 40, 60]
    assert cam.dropped == 0 and cam.info()["kind"] == "replay"
    assert (
        cam.info()["realtime"] is False and ReplayCamera(tmp_path, realtime=True).info()["realtime"]
    )


def test_replay_video_file(tmp_path):
    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 20.0, (16, 12))
    assert w.isOpened()
    for img in _frames(6):
        w.write(img)
    w.release()
    with ReplayCamera(path) as cam:
        assert cam.fps == pytest.approx(20.0)
        n = 0
        while cam.read() is not None:
            n += 1
    assert n == 6


def test_replay_errors(tmp_path):
    with pytest.raises(CameraError, match="no image files"):
        ReplayCamera(tmp_path)
    with pytest.raises(CameraError, match="no video file"):
        ReplayCamera(tmp_path / "absent.avi")
    (tmp_path / "junk.avi").write_bytes(b"not a video")
    with pytest.raises(CameraError):
        ReplayCamera(tmp_path / "junk.avi")


class LinePlant:
    """Moves at constant velocity: position = v * t."""

    def __init__(self, v=(1e-4, -2e-4)):
        self.v = np.asarray(v)
        self.t = 0.0

    @property
    def position(self):
        return self.v * self.t

    def advance(self, dt):
        self.t += dt


def _render(pos, index):
    img = np.zeros((6, 6, 3), np.uint8)
    if pos is not None:
        img[...] = 255
    return img


def test_simulated_camera_lockstep_drop_hide_and_end():
    plant = LinePlant()
    cam = SimulatedCamera(
        plant, _render, fps=10, drop=lambda i: i in (3, 4), hide=lambda i: i == 6, duration_s=0.9
    )
    frames = []
    while (f := cam.read()) is not None:
        frames.append(f)
    assert [f.index for f in frames] == [0, 1, 2, 5, 6, 7, 8, 9]
    assert cam.dropped == 2
    for f in frames:
        np.testing.assert_allclose(f.t, f.index / 10)
        np.testing.assert_allclose(f.truth, plant.v * f.index / 10, atol=1e-15)
        assert f.image[0, 0, 0] == (0 if f.index == 6 else 255)


def test_simulated_camera_realtime_delivers_newest_until_the_end():
    plant = LinePlant()
    cam = SimulatedCamera(plant, _render, fps=200, realtime=True, duration_s=0.1)
    try:
        idx = []
        while (f := cam.read(timeout_s=2)) is not None:
            idx.append(f.index)
            np.testing.assert_allclose(f.truth, plant.v * f.t, atol=1e-15)
        assert idx == sorted(set(idx)) and idx[-1] <= 20
        assert cam.dropped == idx[-1] + 1 - len(idx) - (idx[0])
    finally:
        cam.close()


def test_simulated_camera_latency_shows_the_position_frames_earlier():
    plant = LinePlant()
    shown = []

    def render(pos, index):
        shown.append(np.array(pos))
        return _render(pos, index)

    cam = SimulatedCamera(plant, render, fps=10, latency_frames=2, duration_s=0.5)
    frames = []
    while (f := cam.read()) is not None:
        frames.append(f)
    assert [f.index for f in frames] == [0, 1, 2, 3, 4, 5]
    for f, pos in zip(frames, shown, strict=True):
        exposed = max(f.index - 2, 0) / 10  # two periods before delivery (the start holds)
        np.testing.assert_allclose(f.t, f.index / 10)
        np.testing.assert_allclose(f.truth, plant.v * exposed, atol=1e-15)
        np.testing.assert_allclose(pos, f.truth, atol=0)
    assert cam.info()["latency_frames"] == 2


def test_simulated_camera_rejects_bad_rate():
    with pytest.raises(ValueError, match="fps"):
        SimulatedCamera(LinePlant(), _render, fps=0)
    with pytest.raises(ValueError, match="latency_frames"):
        SimulatedCamera(LinePlant(), _render, latency_frames=-1)
    with pytest.raises(ValueError, match="latency_frames"):
        SimulatedCamera(LinePlant(), _render, latency_frames=11)


def test_open_camera_dispatch(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), _frames(1)[0])
    assert isinstance(open_camera(str(tmp_path)), ReplayCamera)
    with pytest.raises(CameraError, match="no camera at"):
        open_camera("/dev/video-absent-42")
    with pytest.raises(CameraError, match="no camera, video file"):
        open_camera("nowhere/at/all")
    with pytest.raises(CameraError):
        open_camera("99")  # no such device index
    with pytest.raises(CameraError, match="no camera, video file"):
        open_camera("²")  # a digit to str.isdigit, not a device index
