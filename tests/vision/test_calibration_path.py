"""A lab's way to its first trial: the tag sheet, a calibration without intrinsics that run-trial
and replay accept, the annotated image refused as a calibration image, and hints that name
flags the command printing them has."""

from __future__ import annotations

import argparse
import ast
import json
import re
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from nao_lab.cli import COMMANDS, build_parser, main
from nao_lab.errors import CalibrationError
from nao_lab.vision.camera import Frame
from nao_lab.vision.camera_model import default_camera
from nao_lab.vision.detector import TagDetector

ROOT = Path(__file__).resolve().parents[2]
SHEET = ROOT / "tools" / "make_tag_sheet.py"
#: A flag in a message: two dashes and a word, not inside another word.
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
#: A command named in a message ("re-run nao-lab calibrate ... --intrinsics FILE").
NAMED_COMMAND = re.compile(r"nao-lab ([a-z][a-z-]*)")


def _flags_of_commands() -> dict[str, set[str]]:
    """Each subcommand's option strings, from its argparse parser."""
    subparsers = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return {name: {option for action in parser._actions for option in action.option_strings} for name, parser in subparsers.choices.items()}


FLAGS = _flags_of_commands()


def _misnamed_flags(message: str, command: str | None) -> list[str]:
    """The flags in ``message`` that the command they are said of lacks.

    A flag is said of the last ``nao-lab X`` before it in its clause (clauses end at ";" and
    ": "), else of ``command``, the one printing the message; with no command (a message of a
    module that several commands print) it must be some command's.
    """
    wrong = []
    for clause in re.split(r";|: ", message):
        for flag in FLAG.finditer(clause):
            named = [m.group(1) for m in NAMED_COMMAND.finditer(clause[: flag.start()]) if m.group(1) in FLAGS]
            owner = named[-1] if named else command
            known = FLAGS[owner] if owner is not None else set().union(*FLAGS.values())
            if flag.group() not in known:
                wrong.append(f"{flag.group()} (said of {owner or 'any command'})")
    return wrong


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str], message: str) -> str:
    """The one-line error of a refused command, checked: exit 2, no traceback, its flags its own."""
    code, _, err = _run(argv, capsys)
    assert code == 2, err
    assert message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert _misnamed_flags(err, argv[0]) == [], err
    return err


@pytest.fixture(scope="module")
def floor_image(still_frame: Frame, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The default synthetic camera's view of the floor markers, as a lab's image file."""
    import cv2

    path = tmp_path_factory.mktemp("floor") / "floor.png"
    cv2.imwrite(str(path), still_frame.image)
    return path


@pytest.fixture(scope="module")
def trial_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A one-second trial of the embedded default, to replay through other calibrations."""
    directory = tmp_path_factory.mktemp("trial")
    assert main(["run-trial", "--fast", "--duration", "1", "--no-dashboard", "--json", "--output", str(directory)]) == 0
    return next(directory.glob("*.mcap"))


@pytest.mark.slow
def test_calibrate_without_intrinsics_estimates_them_and_run_trial_and_replay_accept_it(
    floor_image: Path, trial_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    calibration = tmp_path / "lab.yaml"
    code, out, err = _run(["calibrate", "--image", str(floor_image), "--output", str(calibration)], capsys)
    assert code == 0, err
    assert "pose (estimated focal length)" in out and "none given: estimated from the markers" in out  # the report says so
    assert _misnamed_flags(out, "calibrate") == [], out
    code, out, err = _run(["calibrate", "--image", str(floor_image), "--output", str(tmp_path / "again.yaml"), "--json"], capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["method"] == "pose (estimated focal length)" and summary["intrinsics"] == "estimated"
    # the camera found where the synthetic camera is
    np.testing.assert_allclose(summary["camera_position_m"], default_camera().position_in_world_m, atol=0.05)

    code, out, err = _run(
        ["run-trial", "--fast", "--duration", "1", "--calibration", str(calibration), "--no-dashboard", "--json", "--output", str(tmp_path)], capsys
    )
    assert code == 0, err
    assert f"[ok] calibration: {calibration}" in err  # the checklist took it
    result = json.loads(out)
    assert result["abort_reason"] is None and result["rms_estimate_error_m"] < 0.01

    code, out, err = _run(["replay", str(trial_log), "--calibration", str(calibration), "--json"], capsys)
    assert code == 0, err
    report = json.loads(out)
    assert report["p_b_shift_max_abs_m"]["x"] < 0.01  # the estimated focal length moves p_b by mm, not cm


@pytest.mark.slow
def test_a_floor_homography_alone_is_refused_where_the_pose_is_needed_with_hints_of_each_command(
    floor_image: Path, trial_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    homography = tmp_path / "homography.yaml"
    code, out, err = _run(["calibrate", "--image", str(floor_image), "--homography-only", "--output", str(homography), "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["method"] == "homography" and json.loads(out)["intrinsics"] is None
    run = ["run-trial", "--fast", "--duration", "1", "--calibration", str(homography), "--no-dashboard", "--output", str(tmp_path)]
    err = _refused(run, capsys, "no camera pose")
    assert "--method" not in err  # track's flag; a trial's method is vision.method in its config
    _refused(["replay", str(trial_log), "--calibration", str(homography)], capsys, "no camera pose")
    frames = tmp_path / "frames"
    frames.mkdir()
    (frames / "0.png").write_bytes(floor_image.read_bytes())
    _refused(["track", str(frames), "--calibration", str(homography), "--method", "plane", "--output", str(tmp_path / "t.csv")], capsys, "no camera pose")
    # the floor method takes it: a trial whose config says so
    config = tmp_path / "floor.yaml"
    config.write_text("name: floor\nvision:\n  method: floor\n")
    code, _, err = _run([*run, "--config", str(config)], capsys)
    assert code == 0, err
    _refused(["calibrate", "--image", str(floor_image), "--homography-only", "--estimate-focal"], capsys, "exclude each other")


def test_an_unobservable_focal_length_is_refused_naming_both_ways_to_intrinsics() -> None:
    from nao_lab.vision.calibration import INTRINSICS_SOURCES, estimate_intrinsics_from_homography

    # A camera square to the floor: the markers' homography carries no focal length.
    camera_matrix = np.array([[1000.0, 0.0, 959.5], [0.0, 1000.0, 539.5], [0.0, 0.0, 1.0]])
    looking_down = np.diag([1.0, -1.0, -1.0])
    homography = camera_matrix @ np.column_stack([looking_down[:, 0], looking_down[:, 1], [0.0, 0.0, 1.5]])
    with pytest.raises(CalibrationError) as refused:
        estimate_intrinsics_from_homography(homography / homography[2, 2], (1920, 1080))
    message = str(refused.value)
    assert "--intrinsics FILE" in message and "logitech_4k_pro_1080p_intrinsics.yaml" in message and "nao-lab calibrate-intrinsics" in message
    assert INTRINSICS_SOURCES in message
    assert _misnamed_flags(message, "calibrate") == []


def test_the_annotated_image_is_refused_as_a_calibration_image(floor_image: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    output = tmp_path / "cal.yaml"
    code, out, err = _run(["calibrate", "--image", str(floor_image), "--output", str(output), "--json"], capsys)
    assert code == 0, err
    annotated = Path(json.loads(out)["annotated"])
    again = tmp_path / "again.yaml"
    err = _refused(["calibrate", "--image", str(annotated), "--output", str(again)], capsys, "is the annotated image nao-lab calibrate writes")
    assert f"made with --image {floor_image}" in err  # which image to give instead
    assert not again.exists() and not again.with_suffix(".png").exists()
    # the shipped one too (made from the synthetic camera)
    err = _refused(["calibrate", "--image", str(ROOT / "calibration" / "default_synthetic.png"), "--output", str(again)], capsys, "annotated image")
    assert "made with --camera synthetic" in err
    # a camera's own image is no annotated one
    code, _, err = _run(["calibrate", "--image", str(floor_image), "--output", str(again)], capsys)
    assert code == 0, err


def test_every_flag_a_message_names_is_one_of_the_command_that_prints_it() -> None:
    # Messages of nao_lab/commands/X.py are printed by X; the others' by the commands that use
    # them (the refusals above check those of the calibration path as printed).
    command_of_module = {module: name for name, (module, _) in COMMANDS.items()}
    wrong = []
    for path in sorted((ROOT / "nao_lab").rglob("*.py")):
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Raise) and node.exc is not None:
                exc = node.exc
                # each argument apart: a field="--flag" is printed before the message, not after it
                arguments = [*exc.args, *(k.value for k in exc.keywords)] if isinstance(exc, ast.Call) else [exc]
                for argument in arguments:
                    text = " ".join(n.value for n in ast.walk(argument) if isinstance(n, ast.Constant) and isinstance(n.value, str))
                    wrong += [f"{path.relative_to(ROOT)}:{node.lineno}: {flag}" for flag in _misnamed_flags(text, command_of_module.get(module))]
    assert wrong == []


def _pdf_pages(pdf: bytes) -> list[tuple[np.ndarray, float]]:
    """The sheet's pages: each one's gray image and its printed pixel pitch [mm]."""
    pages = []
    for match in re.finditer(rb"/Width (\d+) /Height (\d+) .*?/Length (\d+) >>\nstream\n", pdf):
        width, height, length = (int(v) for v in match.groups())
        data = pdf[match.end() : match.end() + length]
        pages.append(np.frombuffer(zlib.decompress(data), np.uint8).reshape(height, width))
    scales = [float(v) for v in re.findall(rb"q ([\d.]+) 0 0 [\d.]+ 0 -?[\d.]+ cm /Im0 Do Q", pdf)]
    return [(image, scale / image.shape[1] / 72.0 * 25.4) for image, scale in zip(pages, scales)]


def test_the_tag_sheet_as_the_readme_writes_it(tmp_path: Path) -> None:
    started = time.perf_counter()
    done = subprocess.run([sys.executable, str(SHEET)], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    elapsed_s = time.perf_counter() - started
    assert done.returncode == 0, done.stderr
    sheet = tmp_path / "tags" / "tag_sheet.pdf"
    assert str(Path("tags") / "tag_sheet.pdf") in done.stdout and "600 dpi" in done.stdout
    assert sheet.read_bytes().startswith(b"%PDF-") and sheet.read_bytes().count(b"/Type /Page ") == 5
    assert b"/MediaBox [0 0 595.2756 841.8898]" in sheet.read_bytes()  # A4
    assert elapsed_s < 30.0, f"the default sheet took {elapsed_s:.1f} s"  # about 2 s on an idle 2-core machine; it took a minute


def test_the_sheets_tags_decode_at_true_size(detector: TagDetector, tmp_path: Path) -> None:
    sys.path.insert(0, str(SHEET.parent))
    try:
        import make_tag_sheet
    finally:
        sys.path.remove(str(SHEET.parent))
    tags = {tag.tag_id: tag for tag in make_tag_sheet.tags_to_print(None, None)}
    done = subprocess.run([sys.executable, str(SHEET), "--output", "small.pdf", "--dpi", "150"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    seen = {}
    for image, pitch_mm in _pdf_pages((tmp_path / "small.pdf").read_bytes()):
        assert pitch_mm == pytest.approx(25.4 / 150, rel=1e-5)  # a pixel prints at 1/dpi inch
        for detection in detector.detect(image):
            edges_px = np.linalg.norm(np.roll(detection.corners_px, -1, axis=0) - detection.corners_px, axis=1)
            seen[detection.tag_id] = edges_px * pitch_mm
    assert set(seen) == set(tags)
    for tag_id, edges_mm in seen.items():
        np.testing.assert_allclose(edges_mm, tags[tag_id].size_m * 1000.0, rtol=0.01)
    done = subprocess.run([sys.executable, str(SHEET), "--output", "png/sheet.png", "--dpi", "100"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    from PIL import Image

    with Image.open(tmp_path / "png" / "sheet_1.png") as page:
        assert page.mode == "L" and page.info["dpi"] == pytest.approx((100, 100), abs=0.01)


def test_the_annotated_image_never_overwrites_the_cameras_image(floor_image: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    image = tmp_path / "floor.png"
    image.write_bytes(floor_image.read_bytes())
    before = image.read_bytes()
    _refused(["calibrate", "--image", str(image), "--output", str(tmp_path / "floor.yaml")], capsys, "would overwrite the camera's image")
    assert image.read_bytes() == before and not (tmp_path / "floor.yaml").exists()
    code, _, err = _run(["calibrate", "--image", str(image), "--output", str(tmp_path / "floor.yaml"), "--annotated", str(tmp_path / "seen.png")], capsys)
    assert code == 0, err
    assert image.read_bytes() == before
