"""One factory from a source description to a :class:`~nao_lab.vision.camera.Camera`.

``"synthetic"`` is the default synthetic camera over a still scene (both feet at the start of
the path); a number or ``/dev/video*`` is a live device; a folder is an image folder; any other
existing file is a video.
"""

from __future__ import annotations

from pathlib import Path

from nao_lab.clock import Clock
from nao_lab.errors import CameraError
from nao_lab.vision.camera import Camera

#: Name of the synthetic source.
SYNTHETIC = "synthetic"


def quiet_opencv() -> None:
    """Silence OpenCV's own log lines (a missing device prints two warnings to stderr).

    Our errors say what failed and what to do; OpenCV's lines would only come on top of them.
    """
    import cv2

    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)


def is_device(source: str) -> bool:
    """Whether ``source`` names a live device (an index or /dev/videoN)."""
    return source.isdigit() or source.startswith("/dev/video")


def open_camera(
    source: str,
    width: int = 1920,
    height: int = 1080,
    fps: float = 30.0,
    exposure: float | None = None,
    latency_s: float | None = None,
    seed: int = 0,
    clock: Clock | None = None,
    folder_stamps: str = "auto",
) -> Camera:
    """Open ``source``.

    Args:
        source: "synthetic", a device index or path, an image folder or a video file.
        width: Device frame width [px].
        height: Device frame height [px].
        fps: Device frame rate, or folder stamp rate [Hz].
        exposure: Device fixed exposure (driver units), None for auto.
        latency_s: Device exposure-to-host latency subtracted from its frames' grab stamps [s]
            (None: one frame period at ``fps``, see
            :func:`~nao_lab.vision.device_camera.default_latency_s`).
        seed: Seed of the synthetic camera.
        clock: The run's clock: a device stamps its frames on it, a recording plays in real
            time on it. None: a device stamps on the monotonic clock, a recording by position.
        folder_stamps: How an image folder's frames are stamped: "auto", "names" or "fps"
            (see :class:`~nao_lab.vision.file_camera.ImageFolderCamera`); other sources
            ignore it.

    Raises:
        CameraError: The source does not exist or cannot be opened.
    """
    quiet_opencv()
    if source == SYNTHETIC:
        from nao_lab.vision.scenes import StaticWorld, world_state_from_soles
        from nao_lab.vision.synthetic_camera import SyntheticCamera

        world = StaticWorld(world_state_from_soles((-0.05, 0.05, 0.0), (-0.05, -0.05, 0.0)))
        return SyntheticCamera(world, seed=seed)
    if is_device(source):
        from nao_lab.vision.device_camera import DeviceCamera, default_latency_s

        latency_ns = round(1e9 * (default_latency_s(fps) if latency_s is None else latency_s))
        if clock is None:
            return DeviceCamera(source, width=width, height=height, fps=fps, exposure=exposure, latency_ns=latency_ns)
        return DeviceCamera(source, width=width, height=height, fps=fps, exposure=exposure, latency_ns=latency_ns, clock_ns=clock.now_ns)
    path = Path(source)
    if path.is_dir():
        from nao_lab.vision.file_camera import ImageFolderCamera

        return ImageFolderCamera(path, fps=fps, clock=clock, stamps=folder_stamps)
    if path.is_file():
        from nao_lab.vision.file_camera import VideoFileCamera

        return VideoFileCamera(path, clock=clock)
    raise CameraError(f"camera source {source!r} not found: give 'synthetic', a device index, /dev/videoN, a video file or an image folder")


def check_camera_source(source: str, fps: float = 30.0, folder_stamps: str = "auto") -> tuple[int, int]:
    """Open ``source`` once and close it: a bad camera is refused before anything moves.

    Args:
        source: As for :func:`open_camera`.
        fps: Device frame rate, or folder stamp rate [Hz].
        folder_stamps: How an image folder's frames are stamped (see :func:`open_camera`).

    Returns:
        The (width, height) of its frames [px].

    Raises:
        CameraError: Naming the source and what is wrong with it.
    """
    if source == SYNTHETIC:
        from nao_lab.vision.camera_model import default_camera

        return default_camera().image_size
    with open_camera(source, fps=fps, folder_stamps=folder_stamps) as camera:
        if not is_device(source):
            camera.read()  # a folder of broken images opens but has nothing to show
        return camera.image_size
