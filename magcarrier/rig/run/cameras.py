"""Cameras for the control loop: a live OpenCV camera, a replay camera, a simulated one.

Every camera hands out :class:`Frame` objects through one method,
``read(timeout_s) -> Frame | None`` (``None`` when the stream has ended), and
counts the frames it dropped. Timestamps are on the host's monotonic clock
(:func:`time.perf_counter`, s) except for simulated and replayed frames, whose
``t`` is on the stream's own clock (frame index / fps), while ``arrival`` is
always the host time at which the frame became available to the loop (the
start of the loop latency).

*Newest frame, not a stale one.* :class:`OpenCVCamera` runs a grabber thread
that reads the device continuously (draining OpenCV's and the driver's
buffers) and keeps only the newest frame; :meth:`Camera.read` returns a frame
newer than the last one returned, waiting for it if needed. A frame replaced
before the loop took it counts as dropped. The paced simulated camera does the
same with a producer thread, so the loop sees the same behaviour on the
simulated rig as on the real one.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from magcarrier.exceptions import CameraError
from magcarrier.validation import require_int, require_positive

__all__ = [
    "Camera",
    "CameraError",
    "Frame",
    "OpenCVCamera",
    "Plant",
    "ReplayCamera",
    "SimulatedCamera",
    "open_camera",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@dataclass(frozen=True)
class Frame:
    """One camera frame.

    Attributes
    ----------
    image : ndarray, shape (H, W, 3) or (H, W), uint8
        The image (BGR for colour, as OpenCV gives it).
    index : int
        Sequence number of the frame on the camera (gaps are dropped frames).
    t : float
        Capture time on the camera's clock, s (host ``perf_counter`` for a live
        camera, ``index / fps`` for simulated and replayed streams).
    arrival : float
        Host ``perf_counter`` time when the frame became available, s.
    truth : object, optional
        Ground truth of simulated frames (the true position, (2,) m).
    """

    image: NDArray[np.uint8]
    index: int
    t: float
    arrival: float
    truth: Any = None


class Camera:
    """Base class: ``read``, ``close``, context manager, dropped-frame count."""

    #: Nominal frame rate, frames/s.
    fps: float = 30.0

    def __init__(self) -> None:
        self.dropped = 0
        self._last_index: int | None = None

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        """Return the next (newest) frame, or ``None`` at the end of the stream.

        Raises
        ------
        CameraError
            When no frame arrives within ``timeout_s`` seconds.
        """
        raise NotImplementedError

    def info(self) -> dict[str, Any]:
        """Description of the camera for the dataset's metadata."""
        return {"kind": type(self).__name__, "fps": self.fps}

    def close(self) -> None:
        """Release the device or stop the producer."""

    def _count(self, frame: Frame) -> Frame:
        if self._last_index is not None and frame.index > self._last_index + 1:
            self.dropped += frame.index - self._last_index - 1
        self._last_index = frame.index
        return frame

    def __enter__(self) -> Camera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Latest:
    """A one-frame mailbox: the producer overwrites, the consumer waits for a newer one."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._frame: Frame | None = None
        self._taken = -1
        self.ended = False
        self.error: BaseException | None = None

    def put(self, frame: Frame) -> None:
        with self._cond:
            self._frame = frame
            self._cond.notify_all()

    def end(self, error: BaseException | None = None) -> None:
        with self._cond:
            self.ended = True
            self.error = error
            self._cond.notify_all()

    def wait_first(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` s for a first frame (or the end); whether one came."""
        with self._cond:
            self._cond.wait_for(lambda: self._frame is not None or self.ended, timeout_s)
            return self._frame is not None

    def get(self, timeout_s: float) -> Frame | None:
        deadline = time.perf_counter() + timeout_s
        with self._cond:
            while self._frame is None or self._frame.index <= self._taken:
                if self.ended:
                    if self.error is not None:
                        raise CameraError(str(self.error))
                    return None
                left = deadline - time.perf_counter()
                if left <= 0:
                    raise CameraError(f"no frame within {timeout_s:g} s")
                self._cond.wait(left)
            self._taken = self._frame.index
            return self._frame


class OpenCVCamera(Camera):
    """A live camera on OpenCV ``VideoCapture`` with a grabber thread (newest frame).

    Parameters
    ----------
    source : int or str
        Device index (``0``), device path (``/dev/video0``) or a stream URL.
    width, height : int, optional
        Requested frame size, px.
    fps : float, optional
        Requested frame rate, frames/s (the device may ignore it).
    capture_factory : callable, optional
        Replaces ``cv2.VideoCapture`` (tests use a fake device).
    first_frame_timeout_s : float
        Longest wait for the device's first frame, s (> 0).

    Raises
    ------
    CameraError
        When the device cannot be opened or gives no first frame.
    """

    def __init__(
        self,
        source: int | str,
        *,
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
        capture_factory: Callable[[int | str], Any] | None = None,
        first_frame_timeout_s: float = 3.0,
    ) -> None:
        super().__init__()
        import cv2

        require_positive("first_frame_timeout_s", first_frame_timeout_s)
        self.source = source
        factory = capture_factory or cv2.VideoCapture
        cap = factory(source)
        if cap is None or not cap.isOpened():
            raise CameraError(f"cannot open camera {source!r}")
        if width:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(width))
        if height:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(height))
        if fps:
            cap.set(cv2.CAP_PROP_FPS, float(fps))
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        reported = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = float(fps or (reported if reported > 0 else 30.0))
        self._cap = cap
        self._box = _Latest()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._grab, name="camera-grabber", daemon=True)
        self._thread.start()
        if not self._box.wait_first(first_frame_timeout_s):
            self.close()
            raise CameraError(f"camera {source!r} opened but gave no frame")

    def _grab(self) -> None:
        index = 0
        try:
            while not self._stop.is_set():
                ok, image = self._cap.read()
                now = time.perf_counter()
                if not ok or image is None:
                    self._box.end()
                    return
                self._box.put(Frame(image, index, now, now))
                index += 1
        except Exception as err:  # a device error ends the stream with that error
            self._box.end(err)

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        """Return the newest frame not returned yet; see :meth:`Camera.read`."""
        frame = self._box.get(timeout_s)
        return None if frame is None else self._count(frame)

    def info(self) -> dict[str, Any]:
        """Source and frame rate, for the metadata."""
        return {"kind": "opencv", "source": self.source, "fps": self.fps}

    def close(self) -> None:
        """Stop the grabber and release the device."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)
        self._cap.release()


class ReplayCamera(Camera):
    """Frames from a video file or a folder of images, in order, none dropped.

    Parameters
    ----------
    source : path
        A video file OpenCV can read, or a folder of images (sorted by name).
    fps : float, optional
        Frame rate of the stream, frames/s (default: the video's, else 30).
    realtime : bool
        Hand frames out no faster than ``fps`` (default: as fast as read).

    Raises
    ------
    CameraError
        When the source does not exist or holds no frame.
    """

    def __init__(self, source: str | Path, *, fps: float | None = None, realtime: bool = False):
        super().__init__()
        import cv2

        self.source = Path(source)
        self.realtime = bool(realtime)
        self._files: list[Path] | None = None
        self._cap = None
        if self.source.is_dir():
            self._files = sorted(
                p for p in self.source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES
            )
            if not self._files:
                raise CameraError(f"no image files in {self.source}")
            self.fps = float(fps or 30.0)
        elif self.source.is_file():
            cap = cv2.VideoCapture(str(self.source))
            if not cap.isOpened():
                raise CameraError(f"cannot read video {self.source}")
            self._cap = cap
            reported = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
            self.fps = float(fps or (reported if reported > 0 else 30.0))
        else:
            raise CameraError(f"no video file or frame folder at {self.source}")
        require_positive("fps", self.fps)
        self._index = 0
        self._t0: float | None = None

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        """Return the next frame of the file, or ``None`` after the last."""
        import cv2

        if self._files is not None:
            if self._index >= len(self._files):
                return None
            image = cv2.imread(str(self._files[self._index]), cv2.IMREAD_COLOR)
            if image is None:
                raise CameraError(f"cannot read image {self._files[self._index]}")
        else:
            ok, image = self._cap.read()
            if not ok:
                return None
        t = self._index / self.fps
        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now
        if self.realtime and now < self._t0 + t:
            time.sleep(self._t0 + t - now)
            now = time.perf_counter()
        frame = Frame(image, self._index, t, now)
        self._index += 1
        return self._count(frame)

    def info(self) -> dict[str, Any]:
        """Source, frame rate and whether frames are paced (``realtime``), for the metadata."""
        return {
            "kind": "replay",
            "source": str(self.source),
            "fps": self.fps,
            "realtime": self.realtime,
        }

    def close(self) -> None:
        """Release the video file."""
        if self._cap is not None:
            self._cap.release()


class Plant(Protocol):
    """What the simulated camera films: a plant that advances in time."""

    @property
    def position(self) -> NDArray[np.float64]:
        """True particle position, (2,) m."""
        ...

    def advance(self, dt: float) -> None:
        """Integrate the plant over ``dt`` seconds with the coils as they are now."""
        ...


class SimulatedCamera(Camera):
    """Renders frames of a simulated plant at a fixed frame rate.

    Each frame first advances the plant by one frame period, then renders the
    particle where it was ``latency_frames`` periods earlier (0: at its new true
    position): the exposure, readout and transfer of a real camera deliver a
    frame after it was exposed. ``Frame.truth`` is the true position at the
    exposure, the one the image shows.

    Parameters
    ----------
    plant : Plant
        The simulated particle; ``advance(dt)`` reads the coils' state itself.
    renderer : callable
        ``renderer(position (2,) m or None, index) -> image``; ``None`` means the
        particle is out of view (for fault tests).
    fps : float
        Frame rate, frames/s (the paper's camera gives 25-30).
    realtime : bool
        ``False`` (default): lockstep, each :meth:`read` produces the next frame
        at once, so a run takes as long as its computation (tests, datasets).
        ``True``: a producer thread makes frames at ``fps`` in wall time and the
        loop gets the newest one, like a live camera (benchmark); the stream
        starts with the first :meth:`read`, so the plant does not drift
        uncontrolled while the run is being set up. Each frame is
        rendered half a period before it is due, so the rendering does not
        compete with the loop's processing of the previous frame.
    drop : callable, optional
        ``drop(index) -> bool``: frames the camera loses (never delivered).
    hide : callable, optional
        ``hide(index) -> bool``: frames rendered without the particle.
    duration_s : float, optional
        End of the stream, s of stream time.
    latency_frames : int
        Camera latency, whole frame periods (0-10).
    """

    def __init__(
        self,
        plant: Plant,
        renderer: Callable[[NDArray[np.float64] | None, int], NDArray[np.uint8]],
        *,
        fps: float = 30.0,
        realtime: bool = False,
        drop: Callable[[int], bool] | None = None,
        hide: Callable[[int], bool] | None = None,
        duration_s: float | None = None,
        latency_frames: int = 0,
    ) -> None:
        super().__init__()
        self.fps = require_positive("fps", fps)
        self.latency_frames = require_int("latency_frames", latency_frames, minimum=0, maximum=10)
        self._exposed: deque[NDArray[np.float64]] = deque(maxlen=self.latency_frames + 1)
        if duration_s is not None:
            require_positive("duration_s", duration_s)
        self.plant = plant
        self.renderer = renderer
        self.realtime = bool(realtime)
        self._drop = drop or (lambda i: False)
        self._hide = hide or (lambda i: False)
        self.duration_s = duration_s
        self._index = 0
        self._lock = threading.Lock()
        self._box: _Latest | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if self.realtime:  # the producer starts with the first read (the loop's start)
            self._box = _Latest()
            self._thread = threading.Thread(target=self._produce, name="sim-camera", daemon=True)

    def _make(self) -> Frame | None:
        """Advance one period and render; ``None`` at the end or for a dropped frame."""
        with self._lock:
            i = self._index
            t = i / self.fps
            if self.duration_s is not None and t > self.duration_s + 1e-12:
                return None
            if i > 0:
                self.plant.advance(1.0 / self.fps)
            self._index += 1
            self._exposed.append(np.array(self.plant.position, dtype=float))
            truth = self._exposed[0].copy()  # exposed latency_frames periods ago
            if self._drop(i):
                return Frame(np.empty((0, 0, 3), np.uint8), i, t, time.perf_counter(), truth)
            image = self.renderer(None if self._hide(i) else truth, i)
            return Frame(image, i, t, time.perf_counter(), truth)

    def _produce(self) -> None:
        assert self._box is not None
        start = time.perf_counter()
        period = 1.0 / self.fps
        try:
            while not self._stop.is_set():
                # render half a period before the frame is due, not while the loop is
                # busy with the previous one (a real camera exposes without the host's CPU)
                early = start + self._index * period - 0.5 * period - time.perf_counter()
                if early > 0:
                    self._stop.wait(early)
                frame = self._make()
                if frame is None:
                    self._box.end()
                    return
                due = start + frame.t
                now = time.perf_counter()
                if due > now:
                    time.sleep(due - now)
                if frame.image.size:
                    self._box.put(
                        Frame(frame.image, frame.index, frame.t, time.perf_counter(), frame.truth)
                    )
        except Exception as err:
            self._box.end(err)

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        """Return the next delivered frame (lockstep) or the newest one (realtime)."""
        if self._box is not None:
            if self._thread is not None and not self._thread.is_alive() and not self._box.ended:
                self._thread.start()
            frame = self._box.get(timeout_s)
            return None if frame is None else self._count(frame)
        while True:
            frame = self._make()
            if frame is None:
                return None
            if frame.image.size:
                return self._count(frame)

    @property
    def frames_made(self) -> int:
        """Frames produced so far (delivered or not)."""
        return self._index

    def info(self) -> dict[str, Any]:
        """Frame rate and mode, for the metadata."""
        return {
            "kind": "simulated",
            "fps": self.fps,
            "realtime": self.realtime,
            "latency_frames": self.latency_frames,
        }

    def close(self) -> None:
        """Stop the producer thread (realtime mode)."""
        self._stop.set()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout=2.0)


def open_camera(spec: str, *, fps: float | None = None) -> Camera:
    """Open a camera from a command-line spec.

    Parameters
    ----------
    spec : str
        A device index (``"0"``), a device path (``/dev/video0``), a video file
        or a folder of frames (both replayed).
    fps : float, optional
        Frame rate to request (live) or to assume (replay), frames/s.

    Raises
    ------
    CameraError
        When the device or file cannot be opened.
    """
    if spec.isascii() and spec.isdigit():  # "²" is a digit to str.isdigit, not to int()
        return OpenCVCamera(int(spec), fps=fps)
    path = Path(spec)
    if path.is_dir() or (path.is_file() and not str(path).startswith("/dev/")):
        return ReplayCamera(path, fps=fps)
    if str(path).startswith("/dev/"):
        if not path.exists():
            raise CameraError(f"no camera at {spec}")
        return OpenCVCamera(spec, fps=fps)
    raise CameraError(f"no camera, video file or frame folder at {spec!r}")
