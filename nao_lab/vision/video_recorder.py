"""A trial's camera as a video file (`run-trial --save-video`): the frames as the tracker saw
them, at the camera's rate, for `nao-lab track` and `run-trial --camera` to read back.

OpenCV's VideoWriter writes MPEG-4 Part 2 (``mp4v``), which every OpenCV build writes and
reads with no codec of its own to install. A video's time is its frame count at its rate, so
each frame goes to the slot of its capture stamp: a slot with no frame of its own (a capture
the pipeline dropped while vision was behind, a frame the encoder had no time for) shows the
frame before it again, and the recording keeps the trial's time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2

from nao_lab.errors import CameraError
from nao_lab.vision.sources import quiet_opencv

#: The video's codec: MPEG-4 Part 2, in every OpenCV build.
FOURCC = "mp4v"


class VideoRecorder:
    """Frames to a video file at a fixed rate, each in the slot of its capture stamp.

    Args:
        path: The video file (``.mp4``).
        fps: The camera's frame rate [Hz].
        image_size: (width, height) of the camera's frames [px].

    Attributes:
        frames_written: Frames in the file so far.
        frames_repeated: Of those, repeats of the frame before (slots no frame came for).

    Raises:
        CameraError: The file cannot be written.
    """

    def __init__(self, path: str | Path, fps: float, image_size: tuple[int, int]):
        self.path = Path(path)
        self.fps = float(fps)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        quiet_opencv()  # a refusal is said in one line, below
        self._writer: cv2.VideoWriter | None = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*FOURCC), self.fps, self.image_size)
        if not self._writer.isOpened():
            self._writer.release()
            self._writer = None
            raise CameraError(f"cannot write the video {self.path}: its folder must exist and be writable, and its name end in .mp4")
        self._first_ns: int | None = None
        self._previous: Any = None
        self.frames_written = 0
        self.frames_repeated = 0

    def write(self, stamp_ns: int, image: Any) -> None:
        """Add the frame captured at ``stamp_ns`` [ns] (BGR or grey), after repeats of the one
        before for the slots in between."""
        if self._writer is None:
            return
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        if self._first_ns is None:
            self._first_ns = int(stamp_ns)
        slot = round((int(stamp_ns) - self._first_ns) * self.fps / 1e9)
        while self._previous is not None and self.frames_written < slot:
            self._writer.write(self._previous)
            self.frames_written += 1
            self.frames_repeated += 1
        self._writer.write(image)
        self.frames_written += 1
        self._previous = image

    def close(self) -> None:
        """Finish the file (an MP4 is readable only once its index is written). Idempotent."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
