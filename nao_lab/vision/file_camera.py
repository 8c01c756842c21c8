"""Recorded frame sources: a video file and a folder of images.

Both are finite: ``read()`` raises :class:`~nao_lab.vision.camera.EndOfStream` after the last
frame. Offline (no clock), capture stamps come from the frame rate (frame ``n`` at
``start_ns + n / fps``), or for a folder named by its stamps, from the names themselves
(nanoseconds; see :class:`ImageFolderCamera`).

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
#: How an image folder's frames are stamped: ``auto``, ``names`` or ``fps`` (see
#: :class:`ImageFolderCamera`).
FOLDER_STAMPS = ("auto", "names", "fps")
#: The smallest file name ``auto`` takes for an epoch stamp [ns]: 1e15 ns is 11.6 days after
#: 1970, far above any frame number (``0000.png``) and far below the date of any recording.
EPOCH_STAMP_MIN_NS = 10**15


def _is_number(stem: str) -> bool:
    return stem.isascii() and stem.isdigit()  # isdigit alone takes "²", which int() refuses


def _name_order(path: Path) -> tuple[int, int, str]:
    """Numbered names in numeric order (``2.png`` before ``10.png``), the others lexically."""
    return (0, int(path.stem), "") if _is_number(path.stem) else (1, 0, path.name)


def _name_stamps_ns(files: list[Path], folder: Path) -> list[int]:
    """The stamps the file names are [ns], in file order.

    Raises:
        CameraError: A name is not an integer, or two names are the same stamp.
    """
    for path in files:
        if not _is_number(path.stem):
            raise CameraError(
                f"image {path.name} in {folder} is not named by a stamp: stamps from the names need integer names [ns] "
                "(to play the folder at its frame rate: --camera-stamps fps)"
            )
    stamps_ns = [int(path.stem) for path in files]
    for earlier, later, before_ns, stamp_ns in zip(files, files[1:], stamps_ns, stamps_ns[1:]):
        if stamp_ns <= before_ns:  # in numeric order, only equal stamps (0001.png, 1.jpg) are left
            raise CameraError(f"images {earlier.name} and {later.name} in {folder} have the same stamp: stamps from the names must increase strictly")
    return stamps_ns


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
    """Frames from the images of a folder, in file-name order (numbered names numerically).

    A folder's names are most often frame numbers (``0000.png``, ffmpeg's ``%04d``) and play
    at ``fps``; a recorder that names its images by their capture instants (nanoseconds since
    the epoch) gives them their own stamps.

    Args:
        folder: The folder.
        fps: Frame rate for the stamps [Hz] when the names are not stamps.
        start_ns: Stamp of the first frame [ns] when the names are not stamps (offline).
        clock: The run's clock: play in real time on it (see the module's docstring).
        stamps: ``auto``: the names are stamps when every one is an integer of at least
            :data:`EPOCH_STAMP_MIN_NS`, else the frames play at ``fps``; ``names``: the names
            are stamps [ns]; ``fps``: the frames play at ``fps`` whatever their names.

    Raises:
        CameraError: The folder is missing or holds no images, or its names are to be stamps
            and are not integers that increase strictly.
    """

    def __init__(self, folder: str | Path, fps: float = 30.0, start_ns: int = 0, clock: Clock | None = None, stamps: str = "auto"):
        self.folder = Path(folder)
        if stamps not in FOLDER_STAMPS:
            raise CameraError(f"unknown stamps {stamps!r} for an image folder; choose one of {', '.join(FOLDER_STAMPS)}")
        if not self.folder.is_dir():
            raise CameraError(f"image folder {self.folder} not found")
        self.files = sorted((p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()), key=_name_order)
        if not self.files:
            raise CameraError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {self.folder}")
        if not fps > 0:
            raise CameraError(f"frame rate must be positive, got {fps}")
        if stamps == "auto":
            # in numeric order the first name is the smallest
            self._stamps_from_names = all(_is_number(p.stem) for p in self.files) and int(self.files[0].stem) >= EPOCH_STAMP_MIN_NS
        else:
            self._stamps_from_names = stamps == "names"
        self._stamps_ns = _name_stamps_ns(self.files, self.folder) if self._stamps_from_names else []
        self.fps = float(fps)
        self.start_ns = int(start_ns)
        self.frame_count = len(self.files)
        self._index = 0
        self._size = self._load(self.files[0]).shape[1::-1]
        self._playback = None if clock is None else _Playback(clock, self._offset_ns, self.frame_count)
        if self._stamps_from_names and len(self.files) > 1:
            # the rate the names imply (a live trial schedules its frames by it)
            self.fps = (len(self.files) - 1) / ((self._stamps_ns[-1] - self._stamps_ns[0]) * 1e-9)

    def _offset_ns(self, index: int) -> int:
        if self._stamps_from_names:
            return self._stamps_ns[index] - self._stamps_ns[0]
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
        stamp_ns = self._stamps_ns[index] if self._stamps_from_names else self.start_ns + int(round(index * 1e9 / self.fps))
        return Frame(image=image, stamp_ns=stamp_ns, index=index)

    def _close(self) -> None:
        pass
