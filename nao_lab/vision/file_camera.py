"""Recorded frame sources: a video file and a folder of images.

Both are finite: ``read()`` raises :class:`~nao_lab.vision.camera.EndOfStream` after the last
frame. Capture stamps come from the frame rate (frame ``n`` at ``start_ns + n / fps``), or for
a folder whose file names are all integers, from the names themselves (nanoseconds).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nao_lab.errors import CameraError
from nao_lab.vision.camera import Camera, EndOfStream, Frame

#: File name suffixes read from image folders.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class VideoFileCamera(Camera):
    """Frames of a video file, decoded by OpenCV.

    Args:
        path: The video file.
        fps: Frame rate for the stamps [Hz]; by default the file's own.
        start_ns: Stamp of the first frame [ns].

    Raises:
        CameraError: The file is missing, not a video, or has no readable frame.
    """

    def __init__(self, path: str | Path, fps: float | None = None, start_ns: int = 0):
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

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) [px]."""
        return self._size

    def read(self) -> Frame:
        """The next frame; EndOfStream after the last one."""
        if self.closed:
            raise CameraError(f"video {self.path} is closed")
        if self._pending is not None:
            image, self._pending = self._pending, None
        else:
            ok, image = self._capture.read()
            if not ok or image is None:
                raise EndOfStream(str(self.path))
        index = self._index
        self._index += 1
        return Frame(image=image, stamp_ns=self.start_ns + int(round(index * 1e9 / self.fps)), index=index)

    def _close(self) -> None:
        self._capture.release()


class ImageFolderCamera(Camera):
    """Frames from the images of a folder, in file-name order.

    Args:
        folder: The folder.
        fps: Frame rate for the stamps [Hz] when the names are not stamps.
        start_ns: Stamp of the first frame [ns] when the names are not stamps.

    Raises:
        CameraError: The folder is missing or holds no images.
    """

    def __init__(self, folder: str | Path, fps: float = 30.0, start_ns: int = 0):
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
        index = self._index
        self._index += 1
        path = self.files[index]
        stamp_ns = int(path.stem) if self._stamps_from_names else self.start_ns + int(round(index * 1e9 / self.fps))
        return Frame(image=self._load(path), stamp_ns=stamp_ns, index=index)

    def _close(self) -> None:
        pass
