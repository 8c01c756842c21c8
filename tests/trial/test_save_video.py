"""`run-trial --save-video OUT.mp4`: the camera's frames as the tracker saw them, at the
camera's rate, that `nao-lab track` and `run-trial --camera` read back."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest

from nao_lab.cli import main
from nao_lab.config import default_config_path
from nao_lab.errors import CameraError
from nao_lab.vision.video_recorder import VideoRecorder

SHIPPED_CALIBRATION = default_config_path().parent / "calibration" / "default_synthetic.yaml"
FPS = 30.0


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """2 s of the default trial in simulated time, recorded."""
    directory = tmp_path_factory.mktemp("video")
    video = directory / "trial.mp4"
    code = main(["run-trial", "--fast", "--duration", "2", "--no-dashboard", "--output", str(directory / "trials"), "--save-video", str(video), "--json"])
    assert code == 0
    return video


def test_the_recording_holds_the_cameras_frames_at_its_rate(recording):
    capture = cv2.VideoCapture(str(recording))
    try:
        assert capture.get(cv2.CAP_PROP_FPS) == pytest.approx(FPS)
        assert (capture.get(cv2.CAP_PROP_FRAME_WIDTH), capture.get(cv2.CAP_PROP_FRAME_HEIGHT)) == (1920, 1080)
        # 2 s at 30 fps, and the frame taken before the first tick
        assert 2 * FPS <= capture.get(cv2.CAP_PROP_FRAME_COUNT) <= 2 * FPS + 3
    finally:
        capture.release()


def test_track_finds_both_feet_in_most_frames_of_the_recording(recording, capsys):
    tracks = recording.with_suffix(".csv")
    capsys.readouterr()
    assert main(["track", str(recording), "--calibration", str(SHIPPED_CALIBRATION), "--output", str(tracks), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] >= 2 * FPS
    assert summary["detected_left"] >= 0.9 * summary["frames"] and summary["detected_right"] >= 0.9 * summary["frames"]
    with tracks.open() as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 2 * summary["frames"]


def test_a_trial_runs_on_the_recording(recording, tmp_path, capsys):
    capsys.readouterr()
    code = main(["run-trial", "--fast", "--camera", str(recording), "--duration", "1", "--no-dashboard", "--output", str(tmp_path), "--json"])
    metrics = json.loads(capsys.readouterr().out)
    assert code == 0 and metrics["abort_reason"] is None
    assert metrics["frames_processed"] >= FPS * 0.9 and metrics["lost_ticks"] == 0


def test_a_slot_without_a_frame_shows_the_one_before(tmp_path):
    video = VideoRecorder(tmp_path / "gaps.mp4", FPS, (64, 48))
    period_ns = round(1e9 / FPS)
    for slot, grey in ((0, 40), (1, 80), (4, 160), (5, 200)):  # slots 2 and 3 were dropped
        video.write(slot * period_ns + 1_000_000, np.full((48, 64), grey, dtype=np.uint8))
    video.close()
    assert (video.frames_written, video.frames_repeated) == (6, 2)
    capture = cv2.VideoCapture(str(tmp_path / "gaps.mp4"))
    levels = []
    while (frame := capture.read())[0]:
        levels.append(float(frame[1].mean()))
    capture.release()
    np.testing.assert_allclose(levels, [40, 80, 80, 80, 160, 200], atol=3)


def test_an_unwritable_video_is_refused(tmp_path):
    with pytest.raises(CameraError, match="cannot write the video"):
        VideoRecorder(tmp_path / "no" / "such" / "dir" / "out.mp4", FPS, (64, 48))


@pytest.mark.parametrize(("name", "said"), [("trial.avi", ".mp4"), ("a_file/trial.mp4", "not a directory")])
def test_a_bad_save_video_is_refused_in_one_line_before_the_trial(tmp_path, capsys, name, said):
    (tmp_path / "a_file").write_text("")
    code = main(["run-trial", "--fast", "--duration", "1", "--no-dashboard", "--output", str(tmp_path / "trials"), "--save-video", str(tmp_path / name)])
    err = capsys.readouterr().err
    assert code == 2 and said in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not list((tmp_path / "trials").glob("*.mcap"))
