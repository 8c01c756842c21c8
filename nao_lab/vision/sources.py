"""One factory from a source description to a :class:`~nao_lab.vision.camera.Camera`.

``"synthetic"`` is the default synthetic camera over a still scene (both feet at the start of
the path); a number or ``/dev/video*`` is a live device; a folder is an image folder; any other
existing file is a video.
"""

from __future__ import annotations

from pathlib import Path

from nao_lab.errors import CameraError
from nao_lab.vision.camera import Camera

#: Name of the synthetic source.
SYNTHETIC = "synthetic"


def open_camera(source: str, width: int = 1920, height: int = 1080, fps: float = 30.0, exposure: float | None = None, seed: int = 0) -> Camera:
    """Open ``source``.

    Args:
        source: "synthetic", a device index or path, an image folder or a video file.
        width: Device frame width [px].
        height: Device frame height [px].
        fps: Device frame rate, or folder stamp rate [Hz].
        exposure: Device fixed exposure (driver units), None for auto.
        seed: Seed of the synthetic camera.

    Raises:
        CameraError: The source does not exist or cannot be opened.
    """
    if source == SYNTHETIC:
        from nao_lab.vision.scenes import StaticWorld, world_state_from_soles
        from nao_lab.vision.synthetic_camera import SyntheticCamera

        world = StaticWorld(world_state_from_soles((-0.05, 0.05, 0.0), (-0.05, -0.05, 0.0)))
        return SyntheticCamera(world, seed=seed)
    if source.isdigit() or source.startswith("/dev/video"):
        from nao_lab.vision.device_camera import DeviceCamera

        return DeviceCamera(source, width=width, height=height, fps=fps, exposure=exposure)
    path = Path(source)
    if path.is_dir():
        from nao_lab.vision.file_camera import ImageFolderCamera

        return ImageFolderCamera(path, fps=fps)
    if path.is_file():
        from nao_lab.vision.file_camera import VideoFileCamera

        return VideoFileCamera(path)
    raise CameraError(f"camera source {source!r} not found: give 'synthetic', a device index, /dev/videoN, a video file or an image folder")
