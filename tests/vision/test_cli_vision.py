"""`nao-lab calibrate`, `calibrate-intrinsics` and `track` end to end, including every refusal."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from nao_lab.cli import main
from nao_lab.vision.calibration import default_calibration, load_calibration, save_calibration
from nao_lab.vision.camera_model import PinholeCamera, default_camera, look_at
from nao_lab.vision.intrinsics import CameraIntrinsics, save_intrinsics
from nao_lab.vision.layout import default_layout
from nao_lab.vision.render import PatchRenderer, chessboard_patch
from nao_lab.vision.scenes import ScriptedWalk
from nao_lab.vision.synthetic_camera import SyntheticCamera

ROOT = Path(__file__).resolve().parents[2]
INTRINSICS = ROOT / "configs" / "camera" / "logitech_4k_pro_1080p_intrinsics.yaml"


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str], message: str) -> None:
    code, _, err = _run(argv, capsys)
    assert code == 2, err
    assert message in err
    assert "Traceback" not in err


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A calibration image and a folder of walking frames from the default synthetic camera."""
    import cv2

    root = tmp_path_factory.mktemp("scene")
    now = [0]
    camera = SyntheticCamera(ScriptedWalk(lambda: now[0], step_length_m=0.08, step_duration_s=0.3), lambda: now[0], seed=5)
    image = root / "floor.png"
    cv2.imwrite(str(image), camera.read().image)
    frames = root / "frames"
    frames.mkdir()
    for index in range(4):
        now[0] = int(index * 1e9 / 10)
        cv2.imwrite(str(frames / f"{now[0]}.png"), camera.read().image)
    small = root / "small"
    small.mkdir()
    cv2.imwrite(str(small / "0.png"), np.zeros((720, 1280, 3), np.uint8))
    calibration = root / "calibration.yaml"
    save_calibration(default_calibration(), calibration)
    return {"root": root, "image": image, "frames": frames, "small": small, "calibration": calibration}


def test_calibrate_from_image_with_intrinsics(scene: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    output = scene["root"] / "out" / "floor.yaml"
    code, out, err = _run(["calibrate", "--image", str(scene["image"]), "--intrinsics", str(INTRINSICS), "--output", str(output), "--json"], capsys)
    assert code == 0, err
    result = json.loads(out)
    assert result["method"] == "pose" and result["residual_rms_mm"] <= 1.0
    assert Path(result["annotated"]).is_file() and Path(result["annotated"]).stat().st_size > 100_000
    assert load_calibration(output).rms_mm == pytest.approx(result["residual_rms_mm"], abs=1e-3)


def test_calibrate_synthetic_camera_without_intrinsics(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["calibrate", "--camera", "synthetic", "--frames", "1", "--max-rms-mm", "10", "--output", str(tmp_path / "h.yaml")]
    code, out, err = _run(argv, capsys)
    assert code == 0, err
    assert "pose (estimated focal length)" in out and "residual" in out  # estimated by default
    code, out, err = _run([*argv, "--homography-only"], capsys)
    assert code == 0, err
    assert "homography" in out and "residual" in out


def _layout_file(tmp_path: Path, data: dict) -> str:
    path = tmp_path / "layout.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_calibrate_refusals(scene: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    image = str(scene["image"])
    out = ["--output", str(tmp_path / "c.yaml")]
    markers = default_layout().to_dict()["markers"]
    _refused(["calibrate", "--image", str(tmp_path / "missing.png"), *out], capsys, "not found")
    (tmp_path / "bad.png").write_bytes(b"garbage")
    _refused(["calibrate", "--image", str(tmp_path / "bad.png"), *out], capsys, "cannot read image")
    _refused(["calibrate", "--camera", str(tmp_path / "nope"), *out], capsys, "not found")
    _refused(["calibrate", "--camera", "57", *out], capsys, "cannot open camera '57'")  # no such device here
    _refused(["calibrate", "--image", image, "--layout", _layout_file(tmp_path, {"markers": markers[:3]}), *out], capsys, "at least 4 markers")
    _refused(["calibrate", "--image", image, "--layout", _layout_file(tmp_path, {"markers": markers + [markers[0]]}), *out], capsys, "duplicate marker ID 0")
    far = [dict(m, id=100 + i) for i, m in enumerate(markers)]
    _refused(
        ["calibrate", "--image", image, "--layout", _layout_file(tmp_path, {"markers": far}), *out], capsys, "only 0 of the layout's 6 fit markers are visible"
    )
    _refused(["calibrate", "--image", image, "--intrinsics", str(INTRINSICS), "--max-rms-mm", "0.001", *out], capsys, "exceeds the threshold")
    other = tmp_path / "other.yaml"
    save_intrinsics(CameraIntrinsics.from_hfov((1280, 720), 78.0), other)
    _refused(["calibrate", "--image", image, "--intrinsics", str(other), *out], capsys, "intrinsics are for 1280x720")
    _refused(["calibrate", "--image", image, "--intrinsics", str(tmp_path / "none.yaml"), *out], capsys, "intrinsics file not found")
    _refused(["calibrate", "--image", image, "--frames", "0", *out], capsys, "--frames must be >= 1")
    _refused(["calibrate", "--image", image, "--max-rms-mm", "-1", *out], capsys, "--max-rms-mm must be positive")
    _refused(["calibrate", "--image", image, "--intrinsics", str(INTRINSICS), "--estimate-focal", *out], capsys, "exclude each other")


def test_track_writes_one_row_per_frame_and_foot(scene: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    output = scene["root"] / "track.csv"
    flags = ["--camera-stamps", "names", "--json", "--progress"]  # the names are stamps [ns], below auto's 1e15
    argv = ["track", str(scene["frames"]), "--calibration", str(scene["calibration"]), "--output", str(output), *flags]
    code, out, err = _run(argv, capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["frames"] == 4 and summary["method"] == "plane"
    assert "tracking" in err  # the progress bar
    rows = list(csv.DictReader(output.open()))
    assert len(rows) == 8
    assert list(rows[0])[:7] == ["frame", "stamp_ns", "foot", "detected", "x_m", "y_m", "yaw_rad"]
    assert [r["foot"] for r in rows[:2]] == ["left", "right"]
    assert rows[2]["stamp_ns"] == "100000000"  # stamps from the file names
    stance = [r for r in rows if r["detected"] == "1"]
    assert len(stance) == 8
    # Within the parallax of a swinging foot lifted up to 2 cm off its tag plane.
    assert all(abs(float(r["y_m"]) - (0.05 if r["foot"] == "left" else -0.05)) < 0.015 for r in stance)
    assert abs(float(rows[0]["y_m"]) - 0.05) < 0.002  # frame 0: both feet flat


def test_track_refusals(scene: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    frames, calibration = str(scene["frames"]), str(scene["calibration"])
    out = ["--output", str(tmp_path / "t.csv")]
    _refused(["track", str(scene["small"]), "--calibration", calibration, *out], capsys, "1280x720 differs from the calibrated 1920x1080")
    _refused(["track", str(tmp_path / "missing"), "--calibration", calibration, *out], capsys, "neither a video file nor an image folder")
    _refused(["track", frames, "--calibration", calibration, "--max-frames", "0", *out], capsys, "--max-frames must be >= 1")
    _refused(["track", frames, "--calibration", calibration, "--fps", "0", *out], capsys, "--fps must be positive")
    (tmp_path / "clip.avi").write_bytes(b"no video here" * 50)
    _refused(["track", str(tmp_path / "clip.avi"), "--calibration", calibration, *out], capsys, "clip.avi")
    _refused(["track", frames, "--calibration", str(tmp_path / "none.yaml"), *out], capsys, "not found")
    corrupt = tmp_path / "corrupt.yaml"
    corrupt.write_text("format_version: 1\nimage_size: [1920, 1080]\n")
    _refused(["track", frames, "--calibration", str(corrupt), *out], capsys, "corrupt calibration file")
    stale = tmp_path / "stale.yaml"
    data = yaml.safe_load(scene["calibration"].read_text())
    data["format_version"] = 0
    stale.write_text(yaml.safe_dump(data))
    _refused(["track", frames, "--calibration", str(stale), *out], capsys, "stale calibration file")
    moved = default_layout().to_dict()
    moved["markers"][0]["center_m"] = [-0.3, -0.4]
    _refused(["track", frames, "--calibration", calibration, "--layout", _layout_file(tmp_path, moved), *out], capsys, "another marker layout")
    feet = tmp_path / "feet.yaml"
    feet.write_text(
        yaml.safe_dump(
            {
                "feet": {
                    "left": {"id": 1, "size_m": 0.06, "offset_m": [0, 0], "height_m": 0.04},
                    "right": {"id": 11, "size_m": 0.06, "offset_m": [0, 0], "height_m": 0.04},
                }
            }
        )
    )
    _refused(["track", frames, "--calibration", calibration, "--feet", str(feet), *out], capsys, "also floor markers")
    homography = tmp_path / "homography.yaml"
    data = yaml.safe_load(scene["calibration"].read_text())
    data.update(camera_matrix=None, dist_coeffs=None, transform_world_to_camera=None)
    homography.write_text(yaml.safe_dump(data))
    _refused(["track", frames, "--calibration", str(homography), "--method", "plane", *out], capsys, "no camera pose")


def _chessboard_views(folder: Path, intrinsics: CameraIntrinsics, count: int = 7) -> None:
    import cv2

    rng = np.random.default_rng(0)
    for index in range(count):
        board = look_at(np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.06, 0.06), 0.0]), np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), 1.0]))
        board[:3, 3] = (rng.uniform(-0.05, 0.05), rng.uniform(-0.04, 0.04), rng.uniform(0.45, 0.6))
        camera = PinholeCamera(intrinsics, np.eye(4))
        image = np.full((intrinsics.image_size[1], intrinsics.image_size[0]), 120, np.uint8)
        PatchRenderer(camera).composite(image, chessboard_patch((9, 6), 0.03, board))
        cv2.imwrite(str(folder / f"view_{index}.png"), image)


def test_calibrate_intrinsics_recovers_the_lens(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    truth = CameraIntrinsics.from_hfov((640, 480), 70.0, [0.1, -0.2, 0.0, 0.0, 0.0])
    folder = tmp_path / "views"
    folder.mkdir()
    _chessboard_views(folder, truth)
    output = tmp_path / "intrinsics.yaml"
    code, out, err = _run(["calibrate-intrinsics", str(folder), "--board", "9x6", "--square-mm", "30", "--output", str(output), "--json"], capsys)
    assert code == 0, err
    result = json.loads(out)
    assert result["views"] == 7 and result["rms_reprojection_px"] < 0.3
    assert result["fx_px"] == pytest.approx(truth.camera_matrix[0, 0], rel=0.01)
    assert yaml.safe_load(output.read_text())["image_size"] == [640, 480]
    # A wrong board size finds nothing; a mixed-size folder is refused.
    _refused(["calibrate-intrinsics", str(folder), "--board", "7x5", "--output", str(output)], capsys, "found in 0 of 7 images")
    import cv2

    cv2.imwrite(str(folder / "z_other.png"), np.zeros((100, 100), np.uint8))
    _refused(["calibrate-intrinsics", str(folder), "--output", str(output)], capsys, "use one camera mode")
    _refused(["calibrate-intrinsics", str(tmp_path / "none"), "--output", str(output)], capsys, "not found")
    _refused(["calibrate-intrinsics", str(folder), "--board", "nine", "--output", str(output)], capsys, "--board must be COLSxROWS")


def test_default_camera_calibrate_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["calibrate", "--help"])
    assert info.value.code == 0
    assert "--intrinsics" in capsys.readouterr().out
    assert default_camera().image_size == (1920, 1080)
