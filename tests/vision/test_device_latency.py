"""A device's frames are stamped at their exposure: the grab's instant on the run's clock minus
the camera's exposure-to-host latency (trial.camera_latency_s; one frame period by default)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from nao_lab.config import load_config
from nao_lab.errors import ConfigError
from nao_lab.vision import device_camera
from nao_lab.vision.device_camera import DeviceCamera, default_latency_s
from nao_lab.vision.pipeline import VisionSpec, _open_worker_camera
from nao_lab.vision.sources import open_camera


class StillClock:
    """A run's clock that stands at one instant: every grab is stamped from it."""

    realtime = True

    def __init__(self, now_ns: int):
        self._now_ns = now_ns

    def now_ns(self) -> int:
        return self._now_ns

    def sleep_until_ns(self, deadline_ns: int) -> None:
        pass


@pytest.fixture(scope="module")
def capture_source(tmp_path_factory):
    """A short video: OpenCV opens it as it opens a device."""
    path = tmp_path_factory.mktemp("device") / "frames.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    for i in range(10):
        writer.write(np.full((48, 64, 3), 20 * i, dtype=np.uint8))
    writer.release()
    return str(path)


def test_a_grab_is_stamped_on_the_run_clock_minus_the_latency(capture_source):
    clock = StillClock(10_000_000_000)
    with DeviceCamera(capture_source, width=64, height=48, fourcc=None, latency_ns=36_000_000, clock_ns=clock.now_ns) as camera:
        frame = camera.read()
    assert frame.stamp_ns == 10_000_000_000 - 36_000_000


class _Recorded:
    """Stands in for DeviceCamera: keeps what it was opened with."""

    opened: dict = {}

    def __init__(self, source, **options):
        _Recorded.opened = dict(options, source=source)


@pytest.fixture()
def recorded(monkeypatch):
    monkeypatch.setattr(device_camera, "DeviceCamera", _Recorded)
    return _Recorded


def test_open_camera_subtracts_one_frame_period_by_default(recorded):
    clock = StillClock(5)
    open_camera("0", fps=25.0, clock=clock)
    assert recorded.opened["latency_ns"] == round(1e9 * default_latency_s(25.0)) == 40_000_000
    assert recorded.opened["clock_ns"] == clock.now_ns


def test_a_measured_latency_replaces_the_default(recorded):
    open_camera("/dev/video3", fps=30.0, latency_s=0.052)
    assert recorded.opened["latency_ns"] == 52_000_000
    open_camera("1", fps=30.0, latency_s=0.0)
    assert recorded.opened["latency_ns"] == 0


def test_the_trial_config_reaches_the_vision_worker_camera(recorded, tmp_path):
    (tmp_path / "lab.yaml").write_text("trial: {camera_latency_s: 0.045}\n")
    latency_s = load_config(tmp_path / "lab.yaml").config.trial.camera_latency_s
    assert latency_s == 0.045 and load_config().config.trial.camera_latency_s is None
    spec = VisionSpec("0", calibration=None, feet=None, fps=30.0, clock=StillClock(0), device_latency_s=latency_s)
    _open_worker_camera(spec)
    assert recorded.opened["latency_ns"] == 45_000_000


def test_a_negative_latency_is_refused(tmp_path):
    (tmp_path / "lab.yaml").write_text("trial: {camera_latency_s: -0.01}\n")
    with pytest.raises(ConfigError, match="camera_latency_s"):
        load_config(tmp_path / "lab.yaml")
