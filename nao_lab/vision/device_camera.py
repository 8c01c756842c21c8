"""A live camera through OpenCV, with a grab thread that keeps only the newest frame.

OpenCV buffers several frames by default (4 with V4L2), so a loop that reads at its own pace
gets old frames. This source asks for a 1-frame buffer and runs a thread that grabs frames as
the camera delivers them and keeps only the newest, stamped when the grab returned minus the
camera's exposure-to-host latency (see :func:`default_latency_s`), so that a frame's stamp is
the instant it shows. ``read()`` returns the newest frame not yet returned.
The thread spends its time in OpenCV, which releases the GIL.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from nao_lab.errors import CameraError
from nao_lab.vision.camera import Camera, Frame

LOGGER = logging.getLogger(__name__)
#: Consecutive failed grabs after which the camera counts as lost.
MAX_FAILED_GRABS = 30


def default_latency_s(fps: float) -> float:
    """A USB camera's exposure-to-host latency when the lab has not measured its own: one
    frame period at ``fps`` [s] (33 ms at 30 fps).

    Why one period: a UVC camera sends a frame once its sensor has read it out, and a rolling
    shutter reads the rows over about a frame period, so the middle of the image was exposed
    about half a period (and half an exposure, at most 5 ms when locked for walking) before
    the frame is complete; its transfer (a compressed 1080p frame over USB 2) and the driver
    add a few ms to ten more. That is the order of the ~36 ms published for USB cameras at
    30 fps. A measured value (``trial.camera_latency_s``) replaces it.
    """
    return 1.0 / fps


class DeviceCamera(Camera):
    """A USB/V4L2 camera (or any OpenCV capture source) with a newest-frame grab thread.

    Args:
        source: Device index (0, 1, ...), device path (/dev/video0) or capture URL/path.
        width: Requested frame width [px].
        height: Requested frame height [px].
        fps: Requested frame rate [Hz].
        exposure: Fixed exposure in the driver's units (V4L2: 100 us steps), or None to keep
            auto exposure. Lock it (<= 10 ms) for walking: motion blur of ~15 px breaks detection.
        fourcc: Pixel format to ask for ("MJPG" lets USB 2 cameras deliver 1080p at 30 fps).
        latency_ns: Exposure-to-host latency subtracted from the stamps [ns] (0 stamps at the
            grab; :func:`~nao_lab.vision.sources.open_camera` gives a trial's, by default
            :func:`default_latency_s`).
        clock_ns: Clock of the stamps [ns]; monotonic by default.
        open_timeout_s: How long to wait for the first frame [s].

    Raises:
        CameraError: The source cannot be opened or delivers no frame.
    """

    def __init__(
        self,
        source: int | str,
        width: int = 1920,
        height: int = 1080,
        fps: float = 30.0,
        exposure: float | None = None,
        fourcc: str | None = "MJPG",
        latency_ns: int = 0,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        open_timeout_s: float = 5.0,
    ):
        import cv2

        self.source = source
        self.latency_ns = int(latency_ns)
        self.clock_ns = clock_ns
        if isinstance(source, str) and not source.isdigit() and "://" not in source and not Path(source).exists():
            raise CameraError(f"camera {source} not found (no such device or file)")
        index_or_path: int | str = int(source) if isinstance(source, str) and source.isdigit() else source
        backend = (
            cv2.CAP_V4L2
            if sys.platform.startswith("linux") and (isinstance(index_or_path, int) or str(index_or_path).startswith("/dev/video"))
            else cv2.CAP_ANY
        )
        self._capture = cv2.VideoCapture(index_or_path, backend)
        if not self._capture.isOpened():
            self._capture.release()
            raise CameraError(f"cannot open camera {source!r}: is it connected and not used by another program?")
        if fourcc:
            self._capture.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*fourcc))
        self._capture.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        self._capture.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        self._capture.set(cv2.CAP_PROP_FPS, fps)
        # Keep one frame in the driver: the grab thread always fetches the newest.
        self._capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        if exposure is not None:
            # V4L2 convention: 1 = manual, 3 = aperture priority (auto). Not every driver obeys.
            self._capture.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)
            if not self._capture.set(cv2.CAP_PROP_EXPOSURE, float(exposure)):
                LOGGER.warning("camera %s did not accept a fixed exposure of %s", source, exposure)
        self._condition = threading.Condition()
        self._latest: Frame | None = None
        self._returned_index = -1
        self._error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._grab_loop, name=f"camera-{source}", daemon=True)
        self._thread.start()
        with self._condition:
            if not self._condition.wait_for(lambda: self._latest is not None or self._error is not None, timeout=open_timeout_s):
                self.close()
                raise CameraError(f"camera {source!r} delivered no frame within {open_timeout_s} s")
        if self._latest is None:
            error = self._error
            self.close()
            raise CameraError(f"camera {source!r} delivered no frame: {error}")
        self._size = self._latest.image_size
        if self._size != (width, height):
            LOGGER.warning("camera %s runs at %dx%d instead of the requested %dx%d", source, *self._size, width, height)

    def _grab_loop(self) -> None:
        failures = 0
        index = 0
        while not self._stop.is_set():
            if not self._capture.grab():
                failures += 1
                if failures >= MAX_FAILED_GRABS:
                    with self._condition:
                        self._error = f"{failures} consecutive failed grabs (unplugged, or the end of a file)"
                        self._condition.notify_all()
                    return
                time.sleep(0.005)
                continue
            stamp_ns = self.clock_ns() - self.latency_ns
            ok, image = self._capture.retrieve()
            if not ok or image is None:
                failures += 1
                continue
            failures = 0
            frame = Frame(image=np.ascontiguousarray(image), stamp_ns=int(stamp_ns), index=index)
            index += 1
            with self._condition:
                self._latest = frame
                self._condition.notify_all()

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) the camera actually delivers [px]."""
        return self._size

    def read(self, timeout_s: float = 1.0) -> Frame:
        """The newest frame not returned before, waiting up to ``timeout_s`` for it.

        Frames the caller was too slow to read are skipped (their indices show the gap).

        Raises:
            CameraError: The camera is closed, lost, or delivered nothing in time.
        """
        if self.closed:
            raise CameraError(f"camera {self.source!r} is closed")
        with self._condition:
            ready = self._condition.wait_for(
                lambda: (self._latest is not None and self._latest.index > self._returned_index) or self._error is not None,
                timeout=timeout_s,
            )
            if self._latest is not None and self._latest.index > self._returned_index:
                self._returned_index = self._latest.index
                return self._latest
            if self._error is not None:
                raise CameraError(f"camera {self.source!r} stopped delivering frames: {self._error}")
        if not ready:
            raise CameraError(f"camera {self.source!r} delivered no new frame within {timeout_s} s")
        raise CameraError(f"camera {self.source!r} delivered no new frame")  # pragma: no cover

    def _close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._capture.release()
