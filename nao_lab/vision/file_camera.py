"""Recorded frame sources: a video file and a folder of images.

Both are finite: ``read()`` raises :class:`~nao_lab.vision.camera.EndOfStream` after the last
frame. Offline (no clock), capture stamps come from the frame rate (frame ``n`` at
``start_ns + n / fps``), or for a folder whose file names are all integers, from the names
themselves (nanoseconds).

Given the run's clock, a recording plays in real time as a camera would: playback starts at
the first ``read()``, frame ``n`` shows at ``t0 + n / fps`` on that clock and is stamped then,
``read()`` waits for the next frame's instant, and frames whose instant passed while the
reader was busy are skipped, as a live camera's would be.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from nao_lab.clock import Clock
from nao_lab.errors import CameraError
from nao_lab.vision.camera import Camera, EndOfStream, Frame

#: File name suffixes read from image folders.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class _Playback:
    """Real-time playback of a recording on the run's clock.

    Args:
        clock: The run's clock.
        offsets_ns: Frame index to its instant relative to the first frame's [ns].
        frame_count: Frames in the recording, when known.
    """

    def __init__(self, clock: Clock, offsets_ns: Callable[[int], int], frame_count: int | None):
        self.clock = clock
        self.offset_ns = offsets_ns
        self.frame_count = frame_count
        self._t0_ns: int | None = None

    def next_index(self, index: int) -> int:
        """The frame to show next: ``index``, or a later one whose instant has already come
        (the frames in between were missed while the reader was busy)."""
        now = self.clock.now_ns()
        if self._t0_ns is None:
            self._t0_ns = now
        last = index if self.frame_count is None else max(index, self.frame_count - 1)
        while index < last and self._t0_ns + self.offset_ns(index + 1) <= now:
            index += 1
        return index

    def wait(self, index: int) -> int:
        """Wait until frame ``index`` shows; its stamp on the run's clock [ns]."""
        stamp_ns = self._t0_ns + self.offset_ns(index)
        self.clock.sleep_until_ns(stamp_ns)
        return stamp_ns


class VideoFileCamera(Camera):
    """Frames of a video file, decoded by OpenCV.

    Args:
        path: The video file.
        fps: Frame rate for the stamps [Hz]; by default the file's own.
        start_ns: Stamp of the first frame [ns] (offline, without a clock).
        clock: The run's clock: play in real time on it (see the module's docstring).

    Raises:
        CameraError: The file is missing, not a video, or has no readable frame.
    """

    def __init__(self, path: str | Path, fps: float | None = None, start_ns: int = 0, clock: Clock | None = None):
        import cv2

        self.path = Path(path)
        if not self.path.is_file():
            raise CameraError(f"video file {self.path} not found")
        self._capture = cv2.VideoCapture(str(self.path))
        if not self._capture.isOpened():
            raise CameraError(f"cannot open {self.path} as a video (unsupported or corrupt file)")
        ok, first = self._capture.read()
        if not ok or first is None:
            self._capture.release()
            raise CameraError(f"{self.path} has no readable video frame")
        file_fps = float(self._capture.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = float(fps) if fps else (file_fps if file_fps > 0 else 30.0)
        if not self.fps > 0:
            raise CameraError(f"frame rate must be positive, got {self.fps}")
        self.start_ns = int(start_ns)
        count = int(self._capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.frame_count: int | None = count if count > 0 else None
        self._pending: np.ndarray | None = first
        self._size = (int(first.shape[1]), int(first.shape[0]))
        self._index = 0
        self._playback = None if clock is None else _Playback(clock, lambda n: int(round(n * 1e9 / self.fps)), self.frame_count)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) [px]."""
        return self._size

    def read(self) -> Frame:
        """The next frame; EndOfStream after the last one."""
        if self.closed:
            raise CameraError(f"video {self.path} is closed")
        index = self._index if self._playback is None else self._playback.next_index(self._index)
        if self._pending is not None and index > self._index:
            self._pending = None
            self._index += 1
        while self._index < index:  # missed frames: grab without decoding
            if not self._capture.grab():
                raise EndOfStream(str(self.path))
            self._index += 1
        if self._pending is not None:
            image, self._pending = self._pending, None
        else:
            ok, image = self._capture.read()
            if not ok or image is None:
                raise EndOfStream(str(self.path))
        self._index = index + 1
        if self._playback is not None:
            return Frame(image=image, stamp_ns=self._playback.wait(index), index=index)
        return Frame(image=image, stamp_ns=self.start_ns + int(round(index * 1e9 / self.fps)), index=index)

    def _close(self) -> None:
        self._capture.release()


class ImageFolderCamera(Camera):
    """Frames from the images of a folder, in file-name order.

    Args:
        folder: The folder.
        fps: Frame rate for the stamps [Hz] when the names are not stamps.
        start_ns: Stamp of the first frame [ns] when the names are not stamps (offline).
        clock: The run's clock: play in real time on it (see the module's docstring).

    Raises:
        CameraError: The folder is missing or holds no images.
    """

    def __init__(self, folder: str | Path, fps: float = 30.0, start_ns: int = 0, clock: Clock | None = None):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise CameraError(f"image folder {self.folder} not found")
        self.files = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
        if not self.files:
            raise CameraError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {self.folder}")
        if not fps > 0:
            raise CameraError(f"frame rate must be positive, got {fps}")
        stems = [p.stem for p in self.files]
        self._stamps_from_names = all(stem.isdigit() for stem in stems)
        if self._stamps_from_names:
            self.files.sort(key=lambda p: int(p.stem))
        self.fps = float(fps)
        self.start_ns = int(start_ns)
        self.frame_count = len(self.files)
        self._index = 0
        self._size = self._load(self.files[0]).shape[1::-1]
        self._playback = None if clock is None else _Playback(clock, self._offset_ns, self.frame_count)
        if self._stamps_from_names and len(self.files) > 1:
            # the rate the names imply (a live trial schedules its frames by it)
            span_s = (int(self.files[-1].stem) - int(self.files[0].stem)) * 1e-9
            if span_s > 0:
                self.fps = (len(self.files) - 1) / span_s

    def _offset_ns(self, index: int) -> int:
        if self._stamps_from_names:
            return int(self.files[index].stem) - int(self.files[0].stem)
        return int(round(index * 1e9 / self.fps))

    def _load(self, path: Path) -> np.ndarray:
        import cv2

        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise CameraError(f"cannot read image {path} (corrupt or unsupported)")
        return image

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of the first image [px]."""
        return (int(self._size[0]), int(self._size[1]))

    def read(self) -> Frame:
        """The next image; EndOfStream after the last one."""
        if self.closed:
            raise CameraError(f"image folder {self.folder} is closed")
        if self._index >= len(self.files):
            raise EndOfStream(str(self.folder))
        index = self._index if self._playback is None else self._playback.next_index(self._index)
        self._index = index + 1
        path = self.files[index]
        image = self._load(path)
        if self._playback is not None:
            return Frame(image=image, stamp_ns=self._playback.wait(index), index=index)
        stamp_ns = int(path.stem) if self._stamps_from_names else self.start_ns + int(round(index * 1e9 / self.fps))
        return Frame(image=image, stamp_ns=stamp_ns, index=index)

    def _close(self) -> None:
        pass
