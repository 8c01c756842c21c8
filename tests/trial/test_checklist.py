"""The pre-trial checklist: each item against what it was given, and the survey of a real frame."""

from __future__ import annotations

import dataclasses
import datetime as dt
import json

import cv2
import numpy as np
import pytest

from nao_lab.cli import main
from nao_lab.log.reader import read_log
from nao_lab.robot.robot import RobotInfo
from nao_lab.trial.checklist import ChecklistContext, calibration_item, format_item, robot_items, visibility_items
from nao_lab.vision.calibration import DEFAULT_MAX_RMS_MM, default_calibration
from nao_lab.vision.feet import default_feet
from nao_lab.vision.file_camera import ImageFolderCamera
from nao_lab.vision.layout import default_layout
from nao_lab.vision.pipeline import InlineVision, trial_tracker
from nao_lab.vision.synthetic_camera import SyntheticCamera

NOW = dt.datetime(2026, 12, 16, 12, 0, tzinfo=dt.timezone.utc)


def _context(**changes) -> ChecklistContext:
    layout, feet = default_layout(), default_feet()
    context = ChecklistContext(
        default_calibration(), "cal.yaml", False, [m.tag_id for m in layout.all_markers], {f.side: f.tag_id for f in feet.feet}, DEFAULT_MAX_RMS_MM
    )
    return dataclasses.replace(context, **changes)


def _calibrated(created: str, rms_mm: float = 0.4):
    return dataclasses.replace(default_calibration(), created=created, rms_mm=rms_mm)


def test_a_fresh_calibration_with_a_small_residual_passes_and_says_its_age():
    item = calibration_item(_context(calibration=_calibrated("2026-12-16T09:00:00+00:00")), NOW)
    assert item.ok and item.name == "calibration"
    assert "cal.yaml" in item.detail and "0.40 mm RMS" in item.detail and "3 h old" in item.detail


@pytest.mark.parametrize(
    ("created", "rms_mm", "why"),
    [
        ("2026-10-01T00:00:00+00:00", 0.4, "older than 30 days"),
        ("2026-12-16T09:00:00+00:00", 3.5, "above 2.0 mm"),
        ("2026-12-16T09:00:00+00:00", float("nan"), "no residual"),
    ],
)
def test_an_old_calibration_or_one_with_a_large_or_no_residual_is_flagged(created, rms_mm, why):
    item = calibration_item(_context(calibration=_calibrated(created, rms_mm)), NOW)
    assert not item.ok and why in item.detail


def test_the_shipped_calibration_passes_only_for_the_synthetic_camera():
    assert calibration_item(_context(calibration_source="shipped default", synthetic_camera=True), NOW).ok
    item = calibration_item(_context(calibration_source="shipped default", synthetic_camera=False), NOW)
    assert not item.ok and "nao-lab calibrate" in item.detail


def test_missing_markers_and_foot_tags_are_named():
    context = _context()
    markers = sorted(context.marker_ids)
    all_seen = [*markers, 10, 11]
    assert all(item.ok for item in visibility_items(context, all_seen))
    marker_item, feet_item = visibility_items(context, [*markers[1:], 11])
    assert not marker_item.ok and f"not seen: {markers[0]}" in marker_item.detail
    assert marker_item.detail.startswith(f"{len(markers) - 1} of {len(markers)} visible")
    assert not feet_item.ok and "left (tag 10)" in feet_item.detail and "right" not in feet_item.detail


def test_the_robot_items_report_what_the_robot_says():
    hot = RobotInfo(
        "naoqi",
        "NAO1",
        "2.8",
        battery_percent=15.0,
        temperatures_c={"LKneePitch": 71.0, "HeadYaw": 40.0},
        temperature_states={"LKneePitch": 1, "HeadYaw": 0},
        fall_manager_on=False,
    )
    temperatures, battery, fall = robot_items(hot, 20.0)
    assert not temperatures.ok and "LKneePitch hot" in temperatures.detail and "71 °C" in temperatures.detail
    assert not battery.ok and "15 %" in battery.detail and "below 20 %" in battery.detail
    assert not fall.ok and fall.detail.startswith("off")
    fine = dataclasses.replace(hot, battery_percent=80.0, temperature_states={"LKneePitch": 0, "HeadYaw": 0}, fall_manager_on=True)
    assert all(item.ok for item in robot_items(fine, 20.0))
    assert [format_item(item) for item in robot_items(RobotInfo("kinematic", "mock", "1"), 20.0)] == [
        "[ok] joint temperatures: n/a (simulated robot)",
        "[ok] battery: n/a (simulated robot)",
        "[ok] fall manager: n/a (simulated robot)",
    ]


@pytest.fixture(scope="module")
def first_frames(tmp_path_factory):
    """Two frames of the default scene, the first with one floor marker covered."""
    from nao_lab.config import load_config
    from nao_lab.trial.factory import build_trial

    parts = build_trial(load_config(), duration_s=1.0, realtime=False)
    with parts.robot:
        state = parts.ground_truth.provider().world_state()
    camera = SyntheticCamera(world=None, feet=default_feet(), seed=0)
    calibration = parts.calibration
    covered = default_layout().all_markers[0]
    folder = tmp_path_factory.mktemp("frames")
    for index in range(2):
        image, _ = camera.render(state, index)
        if index == 0:
            corners = calibration.world_to_image(covered.corners_in_world()).astype(np.int32)
            cv2.fillConvexPoly(image, corners, (128, 128, 128))
        cv2.imwrite(str(folder / f"{index:04d}.png"), image)
    return folder, calibration, covered.tag_id


def test_the_survey_finds_every_tag_but_a_covered_one_and_keeps_a_recordings_first_frame(first_frames):
    folder, calibration, covered_id = first_frames
    with InlineVision(ImageFolderCamera(folder), trial_tracker(calibration, default_feet())) as vision:
        survey = vision.survey()
        items = visibility_items(_context(), survey.tag_ids)
        assert covered_id not in survey.tag_ids and {10, 11} <= set(survey.tag_ids)
        assert not items[0].ok and f"not seen: {covered_id}" in items[0].detail and items[1].ok
        # the frame looked at is still the trial's first
        vision.capture(123)
        vision.capture(456)
        assert [r.frame_index for r in vision.poll().results] == [0, 1]


def test_run_trial_prints_the_checklist_before_it_starts_and_logs_it(tmp_path, capsys):
    code = main(["run-trial", "--fast", "--duration", "1", "--output", str(tmp_path), "--json", "--no-dashboard"])
    captured = capsys.readouterr()
    assert code == 0
    lines = captured.err.splitlines()
    first = lines.index("nao-lab run-trial: pre-trial checklist (all ok):")
    assert [line.split(":")[0].strip() for line in lines[first + 1 : first + 7]] == [
        "[ok] calibration",
        "[ok] markers",
        "[ok] foot tags",
        "[ok] joint temperatures",
        "[ok] battery",
        "[ok] fall manager",
    ]
    assert "6 of 6 visible" in lines[first + 2]  # the markers the shipped calibration was fitted to
    log = read_log(json.loads(captured.out)["log_path"])
    events = [m.message for m in log.messages if m.topic == "/trial/events"]
    checklist = [e["message"] for e in events if e["message"].startswith("checklist: ")]
    assert len(checklist) == 6 and all(e["name"] == "nao_lab.trial.start" for e in events if e["message"].startswith("checklist"))
    started = next(i for i, e in enumerate(events) if e["message"].startswith("trial started"))
    assert max(i for i, e in enumerate(events) if e["message"].startswith("checklist")) < started
