"""The camera interface: every frame source (device, video file, image folder, synthetic).

A :class:`Camera` hands out :class:`Frame` objects: an image and the time it was captured.
Sources are context managers and ``close()`` may be called any number of times.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Frame:
    """One camera image.

    Attributes:
        image: (H, W, 3) uint8 BGR or (H, W) uint8 gray image.
        stamp_ns: Capture time [ns] on the run's clock (not the time it was read).
        index: Sequence number of the frame in its source, from 0.
        ground_truth: What was really in front of the camera, for synthetic frames; else None.
    """

    image: np.ndarray
    stamp_ns: int
    index: int = 0
    ground_truth: Any = None

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) [px]."""
        return int(self.image.shape[1]), int(self.image.shape[0])


class Camera(abc.ABC):
    """A source of frames.

    Subclasses implement :meth:`read` and :meth:`_close`. ``read()`` raises
    :class:`~nao_lab.errors.CameraError` when the source fails and :class:`EndOfStream` when
    a finite source (a file or a folder) has no more frames.
    """

    _closed: bool = False

    @property
    @abc.abstractmethod
    def image_size(self) -> tuple[int, int]:
        """(width, height) of the frames [px]."""

    @abc.abstractmethod
    def read(self) -> Frame:
        """The next frame (for live sources: the newest one)."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Release the source; called once."""

    def close(self) -> None:
        """Release the source. Idempotent."""
        if not self._closed:
            self._closed = True
            self._close()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    def __enter__(self) -> Camera:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def __iter__(self):
        """Frames until the source ends."""
        while True:
            try:
                yield self.read()
            except EndOfStream:
                return


class EndOfStream(Exception):
    """A finite source has delivered its last frame (not an error)."""
