"""Every camera source honours the Camera contract; bad sources fail with CameraError."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from nao_lab.errors import CameraError
from nao_lab.vision.camera import Camera, EndOfStream
from nao_lab.vision.device_camera import DeviceCamera
from nao_lab.vision.file_camera import ImageFolderCamera, VideoFileCamera
from nao_lab.vision.scenes import StaticWorld, world_state_from_soles
from nao_lab.vision.sources import open_camera
from nao_lab.vision.synthetic_camera import SyntheticCamera

SIZE = (320, 240)
FRAMES = 12


def _pattern(index: int) -> np.ndarray:
    image = np.zeros((SIZE[1], SIZE[0], 3), dtype=np.uint8)
    image[:, :, 1] = 60
    x = 10 + 20 * index
    image[100:140, x : x + 20] = 255  # a bright block that moves: frames are distinguishable
    return image


@pytest.fixture(scope="module")
def media(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    import cv2

    root = tmp_path_factory.mktemp("media")
    video = root / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, SIZE)
    assert writer.isOpened()
    for index in range(FRAMES):
        writer.write(_pattern(index))
    writer.release()
    folder = root / "frames"
    folder.mkdir()
    for index in range(4):
        cv2.imwrite(str(folder / f"frame_{index:03d}.png"), _pattern(index))
    stamped = root / "stamped"
    stamped.mkdir()
    for stamp in (1_000, 34_000_000, 67_000_000):
        cv2.imwrite(str(stamped / f"{stamp}.png"), _pattern(0))
    # a device is read while it delivers: a clip long enough that its grab thread is still
    # decoding when the reads come (a 12-frame clip can end before the second read)
    long_video = root / "long.avi"
    writer = cv2.VideoWriter(str(long_video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, SIZE)
    for index in range(2000):
        writer.write(_pattern(index % FRAMES))
    writer.release()
    return {"video": video, "folder": folder, "stamped": stamped, "long_video": long_video}


def _open(kind: str, media: dict[str, Path]) -> Camera:
    if kind == "video":
        return VideoFileCamera(media["video"])
    if kind == "folder":
        return ImageFolderCamera(media["folder"], fps=20.0)
    if kind == "device":
        # A capture source is any path OpenCV opens: a file exercises the grab thread for real.
        return DeviceCamera(str(media["long_video"]), width=SIZE[0], height=SIZE[1], fourcc=None)
    return SyntheticCamera(StaticWorld(world_state_from_soles((0.3, 0.05, 0.0), (0.3, -0.05, 0.0))))


@pytest.mark.parametrize("kind", ["video", "folder", "device", "synthetic"])
def test_camera_contract(kind: str, media: dict[str, Path]) -> None:
    with _open(kind, media) as camera:
        frames = [camera.read() for _ in range(3)]
        for frame in frames:
            assert frame.image.dtype == np.uint8 and frame.image.ndim == 3
            assert frame.image_size == camera.image_size
        stamps = [frame.stamp_ns for frame in frames]
        indices = [frame.index for frame in frames]
        assert stamps == sorted(stamps) and indices == sorted(set(indices))
    camera.close()
    assert camera.closed
    with pytest.raises(CameraError, match="closed"):
        camera.read()


def test_video_stamps_follow_the_frame_rate_and_end(media: dict[str, Path]) -> None:
    with VideoFileCamera(media["video"]) as camera:
        frames = list(camera)
    assert len(frames) == FRAMES
    assert [f.stamp_ns for f in frames[:3]] == [0, 100_000_000, 200_000_000]
    assert int(np.argmax(frames[2].image[120, :, 0] > 128)) == 50  # the block of frame 2


def test_folder_stamps_from_names(media: dict[str, Path]) -> None:
    with ImageFolderCamera(media["stamped"], stamps="names") as camera:  # names below 1e15 ns are stamps only when said
        assert [frame.stamp_ns for frame in camera] == [1_000, 34_000_000, 67_000_000]
        with pytest.raises(EndOfStream):
            camera.read()


def test_device_keeps_only_the_newest_frame(media: dict[str, Path]) -> None:
    before = time.monotonic_ns()
    with DeviceCamera(str(media["video"]), width=SIZE[0], height=SIZE[1], fourcc=None) as camera:
        time.sleep(0.3)  # the grab thread decodes the whole clip meanwhile
        frame = camera.read()
        assert frame.index == FRAMES - 1  # older frames were dropped, not queued
        assert before <= frame.stamp_ns <= time.monotonic_ns()
        with pytest.raises(CameraError, match="stopped delivering frames|no new frame"):
            camera.read(timeout_s=2.0)


def test_bad_sources_raise_camera_errors(tmp_path: Path, media: dict[str, Path]) -> None:
    corrupt = tmp_path / "corrupt.avi"
    corrupt.write_bytes(b"not a video" * 100)
    with pytest.raises(CameraError, match="cannot open|no readable"):
        VideoFileCamera(corrupt)
    with pytest.raises(CameraError, match="not found"):
        VideoFileCamera(tmp_path / "missing.avi")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(CameraError, match="no images"):
        ImageFolderCamera(empty)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "0.png").write_bytes((media["folder"] / "frame_000.png").read_bytes())
    (broken / "1.png").write_bytes(b"garbage")
    with ImageFolderCamera(broken) as camera:
        camera.read()
        with pytest.raises(CameraError, match="cannot read image"):
            camera.read()
    with pytest.raises(CameraError, match="not found"):
        open_camera(str(tmp_path / "nothing"))
    with pytest.raises(CameraError, match="not found"):
        DeviceCamera("/dev/video-does-not-exist")
