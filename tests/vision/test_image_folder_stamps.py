"""Image folders as a lab has them: frame numbers play at the frame rate, epoch names are stamps.

A folder is most often ``0000.png, 0001.png, ...`` (ffmpeg's ``%04d``): those names are frame
numbers, not nanoseconds (read as stamps, 90 frames were 89 ns long and a trial ended after two
of them). Only names that are every one an epoch stamp in nanoseconds (>= 1e15) stamp their
frames, unless ``--camera-stamps`` says otherwise.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from nao_lab.cli import main
from nao_lab.errors import CameraError
from nao_lab.vision.calibration import default_calibration, save_calibration
from nao_lab.vision.file_camera import ImageFolderCamera
from nao_lab.vision.sources import open_camera
from tests.trial import test_recorded_cameras as recorded

# the lab's recording of a walk, rendered by the synthetic camera through its own set-up
lab = recorded.lab

FRAMES = 90
#: A recorder's epoch stamps: 2025-12-17, 30 fps [ns].
EPOCH_NS = 1_766_000_000_000_000_000
PERIOD_NS = 33_333_333


def _folder(root: Path, names: list[str]) -> Path:
    """A folder of tiny images with these names, the k-th of value k (to tell their order)."""
    root.mkdir()
    for k, name in enumerate(names):
        cv2.imwrite(str(root / name), np.full((12, 16, 3), k, np.uint8))
    return root


def _played(camera) -> tuple[list[int], list[int]]:
    """The stamps [ns] and the image values (file order) of every frame."""
    with camera:
        frames = list(camera)
    return [f.stamp_ns for f in frames], [int(f.image[0, 0, 0]) for f in frames]


@pytest.mark.parametrize("pattern", ["{:04d}.png", "frame_{:04d}.png"])
def test_frame_numbers_play_at_the_frame_rate(tmp_path, pattern):
    folder = _folder(tmp_path / "frames", [pattern.format(k) for k in range(FRAMES)])
    camera = open_camera(str(folder), fps=30.0)
    assert camera.fps == 30.0 and camera.frame_count == FRAMES
    stamps_ns, values = _played(camera)
    assert stamps_ns == [round(k * 1e9 / 30.0) for k in range(FRAMES)]  # 0, 33.3 ms, ...
    assert values == list(range(FRAMES))


def test_numbered_names_sort_numerically_and_others_lexically(tmp_path):
    numbered = _folder(tmp_path / "numbered", ["1.png", "2.png", "10.png"])
    assert [p.name for p in ImageFolderCamera(numbered).files] == ["1.png", "2.png", "10.png"]
    named = _folder(tmp_path / "named", ["b.png", "a2.png", "a10.png"])
    assert [p.name for p in ImageFolderCamera(named).files] == ["a10.png", "a2.png", "b.png"]


def test_epoch_nanosecond_names_are_the_stamps(tmp_path):
    stamps_ns = [EPOCH_NS + k * PERIOD_NS for k in range(10)]
    folder = _folder(tmp_path / "stamped", [f"{s}.png" for s in stamps_ns])
    camera = ImageFolderCamera(folder, fps=5.0)
    assert camera.fps == pytest.approx(30.0, rel=1e-6)  # the names' rate, not the one given
    assert _played(camera) == (stamps_ns, list(range(10)))


def test_stamps_fps_plays_stamp_names_at_the_frame_rate(tmp_path):
    folder = _folder(tmp_path / "stamped", [f"{EPOCH_NS + k * PERIOD_NS}.png" for k in range(5)])
    camera = ImageFolderCamera(folder, fps=10.0, stamps="fps")
    assert camera.fps == 10.0
    assert _played(camera) == ([k * 100_000_000 for k in range(5)], list(range(5)))


def test_stamps_names_takes_small_numbers_for_stamps_and_refuses_repeated_ones(tmp_path):
    folder = _folder(tmp_path / "small", ["0.png", "5000000.png", "10000000.png"])
    assert _played(ImageFolderCamera(folder, stamps="names"))[0] == [0, 5_000_000, 10_000_000]
    twice = _folder(tmp_path / "twice", ["7.png", "0007.jpg"])
    with pytest.raises(CameraError, match="same stamp: stamps from the names must increase strictly"):
        ImageFolderCamera(twice, stamps="names")


@pytest.fixture()
def named_frames(tmp_path) -> tuple[Path, Path]:
    """A folder of frame_NNNN.png and a calibration file for the commands that need one."""
    calibration = tmp_path / "calibration.yaml"
    save_calibration(default_calibration(), calibration)
    return _folder(tmp_path / "frames", [f"frame_{k:04d}.png" for k in range(3)]), calibration


@pytest.mark.parametrize("command", ["run-trial", "track", "calibrate"])
def test_stamps_names_on_names_that_are_not_numbers_is_refused_in_one_line(named_frames, tmp_path, capsys, command):
    folder, calibration = named_frames
    argv = {
        "run-trial": ["run-trial", "--fast", "--no-dashboard", "--camera", str(folder), "--output", str(tmp_path / "trials")],
        "track": ["track", str(folder), "--calibration", str(calibration), "--output", str(tmp_path / "track.csv")],
        "calibrate": ["calibrate", "--camera", str(folder), "--output", str(tmp_path / "floor.yaml")],
    }[command]
    code = main([*argv, "--camera-stamps", "names"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "frame_0000.png" in err and "is not named by a stamp" in err and "--camera-stamps fps" in err


def test_the_options_are_in_the_help(capsys):
    for command in ("run-trial", "track", "calibrate"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        out = " ".join(capsys.readouterr().out.split())
        assert "--camera-stamps {auto,names,fps}" in out and "epoch stamp in nanoseconds" in out
    with pytest.raises(SystemExit):
        main(["run-trial", "--help"])
    assert "trial.camera_fps" in capsys.readouterr().out


def test_run_trial_refuses_a_frame_rate_that_is_not_positive(tmp_path, capsys):
    code = main(["run-trial", "--fast", "--no-dashboard", "--fps", "0", "--output", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "--fps must be a positive frame rate" in err and "Traceback" not in err


@pytest.mark.slow
def test_track_stamps_frame_numbers_at_its_fps(lab, tmp_path, capsys):
    numbered = _linked(tmp_path / "numbered", [f"{k:04d}.png" for k in range(3)], sorted(lab["images"].iterdir())[:3])
    output = tmp_path / "track.csv"
    calibration, feet = lab["folder"] / "cal.yaml", lab["folder"] / "feet.yaml"
    code = main(["track", str(numbered), "--fps", "10", "--calibration", str(calibration), "--feet", str(feet), "--output", str(output), "--json"])
    assert code == 0, capsys.readouterr().err
    stamps = [line.split(",")[1] for line in output.read_text().splitlines()[1::2]]
    assert stamps == ["0", "100000000", "200000000"]


def _linked(folder: Path, names: list[str], frames: list[Path]) -> Path:
    folder.mkdir()
    for name, frame in zip(names, frames):
        (folder / name).symlink_to(frame)
    return folder


@pytest.mark.slow
@pytest.mark.parametrize("naming", ["frame numbers at 30 fps", "epoch stamps at 15 fps"])
def test_a_trial_on_a_folder_plays_it_over_its_duration(lab, tmp_path, capsys, naming):
    """3 s of the lab's walk: every frame is processed, and the recording ends the trial at 3 s
    (read as stamps, 0000.png ... 0089.png had ended it after two frames)."""
    recording = sorted(lab["images"].iterdir())
    if naming.startswith("frame numbers"):
        folder = _linked(tmp_path / "numbers", [f"{k:04d}.png" for k in range(FRAMES)], recording[:FRAMES])
        frames = FRAMES
    else:  # every other frame, named by its instant: the trial's schedule follows the names' rate
        frames = FRAMES // 2
        folder = _linked(tmp_path / "stamps", [f"{EPOCH_NS + k * 2 * PERIOD_NS}.png" for k in range(frames)], recording[: 2 * frames : 2])
    argv = ["run-trial", "--fast", "--no-dashboard", "--camera", str(folder), "--config", str(lab["config"]), "--duration", "5"]
    code = main([*argv, "--json", "--output", str(tmp_path / "trials")])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    metrics = json.loads(captured.out)
    assert metrics["camera_ended"] and metrics["abort_reason"] is None
    assert metrics["duration_s"] == pytest.approx(3.0, abs=0.2)
    assert frames - 2 <= metrics["frames_processed"] <= metrics["frames_captured"] <= frames
    assert metrics["rms_estimate_error_m"] < 0.01  # the recording's walk, at its own pace
