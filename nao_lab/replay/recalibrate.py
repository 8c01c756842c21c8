"""A logged trial seen through another floor calibration: the soles recomputed from the logged
tag corners, and the estimate p_b the trial would have had.

The log holds every detection's four corners in image pixels, the foot tags' mountings
(its attached feet.yaml) and the foot-pose method: with a new calibration (a camera
recalibrated after the trial, say), each frame's sole poses are computed again exactly as
the trial's vision did (:func:`nao_lab.vision.foot_pose.foot_pose_from_corners`), and the
estimator re-runs on them with the logged joint readings and the logged steps
(:mod:`nao_lab.replay.rerun`): the walk as it was, seen otherwise. The controller's targets
from that estimate are a counterfactual (the robot never got them).
Under the trial's own calibration this reproduces the logged poses and p_b exactly.

The new calibration's marker layout is the one it was made from (given, carried, or the
trial's logged one or the shipped one when its hash is the calibration's): the report names it
and says whether it is the trial's (another layout may define another world frame).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from nao_lab.errors import LogReadError
from nao_lab.estimation.base_estimator import PlanarPose
from nao_lab.log.trial_log import TrialLog, read_trial_log
from nao_lab.replay.rerun import RerunResult, Sightings, rerun_log
from nao_lab.vision.calibration import FloorCalibration, calibration_layout, load_calibration
from nao_lab.vision.feet import FeetConfig, feet_from_dict
from nao_lab.vision.foot_pose import foot_pose_from_corners
from nao_lab.vision.layout import MarkerLayout, layout_from_dict, load_layout


def logged_feet(log: TrialLog) -> FeetConfig:
    """The foot tags as the trial used them (the log's feet.yaml).

    Raises:
        LogReadError: The log has none (written before log format 2).
    """
    raw = log.yaml_attachment("feet.yaml")
    if raw is None:
        raise LogReadError("the log has no attached feet.yaml (it predates log format 2): the soles cannot be recomputed", log.path)
    return feet_from_dict(raw, f"{log.path.name}: feet.yaml")


def logged_layout(log: TrialLog) -> MarkerLayout | None:
    """The floor markers as the trial used them (the log's layout.yaml), or None in a log without one."""
    raw = log.yaml_attachment("layout.yaml")
    return None if raw is None else layout_from_dict(raw, f"{log.path.name}: layout.yaml")


def sightings_through(calibration: FloorCalibration, feet: FeetConfig, method: str) -> Callable[[dict[str, Any]], Sightings]:
    """A frame's sole sightings computed from its logged corners through ``calibration``."""
    by_tag = {foot.tag_id: foot for foot in feet.feet}

    def sightings(frame: dict[str, Any]) -> Sightings:
        found: Sightings = {}
        for detection in frame["detections"]:
            foot = by_tag.get(int(detection["tag_id"]))
            if foot is None:
                continue
            corners_px = np.array([[c["x"], c["y"]] for c in detection["corners_px"]], dtype=float)
            pose = foot_pose_from_corners(corners_px, foot, calibration, method)
            if np.isfinite(pose.x_m):
                found[foot.side] = PlanarPose(pose.x_m, pose.y_m, pose.yaw_rad)
        return found

    return sightings


def recalibrated_rerun(path: str | Path, calibration_path: str | Path, layout_path: str | Path | None = None) -> tuple[RerunResult, dict[str, Any]]:
    """Re-run the trial's estimator (and controller) on its soles seen through another calibration.

    Args:
        layout_path: The marker layout the new calibration was made from (default: see
            :func:`nao_lab.vision.calibration.calibration_layout`, the trial's layout known).

    Returns:
        The re-run, and a report: how p_b would have changed (max and RMS of its x and y
        shifts, and at the end), next to the calibrations' residuals, and the new
        calibration's marker layout.

    Raises:
        CalibrationError: The new calibration cannot be read, is for another image size, or
            its layout is not found or not the given one.
        ConfigError: A foot tag of the trial carries a marker's ID of that layout.
        LogReadError: The log cannot be re-run (see :func:`nao_lab.replay.rerun.rerun_log`).
    """
    log = read_trial_log(path, joints=True)
    new = load_calibration(calibration_path)
    trial_layout = logged_layout(log)
    layout = calibration_layout(
        new, str(calibration_path), load_layout(layout_path) if layout_path else None, known=() if trial_layout is None else (trial_layout,)
    )
    feet = logged_feet(log)
    feet.check_apart_from_markers(layout)
    old_size = json.loads(log.metadata.get("calibration", {}).get("summary", "{}")).get("image_size")
    if old_size is not None:
        new.check_image_size(tuple(old_size))
    method = (log.resolved_config or {}).get("vision", {}).get("method", "plane")
    # the walk as it was: the estimator's stance changes where the trial's did
    result = rerun_log(log, sightings_of=sightings_through(new, feet, method), stance_from_log=True)
    shift_m = result.rerun_base_m[:, :2] - result.logged_base_m[:, :2]
    report = {
        "calibration": str(calibration_path),
        "calibration_rms_mm": new.rms_mm,
        "layout": layout.source,
        "layout_sha256": layout.sha256(),
        # None: the log holds no layout to compare with
        "same_layout_as_trial": None if trial_layout is None else trial_layout.sha256() == layout.sha256(),
        "ticks": result.ticks,
        "p_b_shift_max_abs_m": {"x": float(np.max(np.abs(shift_m[:, 0]))), "y": float(np.max(np.abs(shift_m[:, 1])))},
        "p_b_shift_rms_m": {"x": float(np.sqrt(np.mean(shift_m[:, 0] ** 2))), "y": float(np.sqrt(np.mean(shift_m[:, 1] ** 2)))},
        "p_b_shift_final_m": {"x": float(shift_m[-1, 0]), "y": float(shift_m[-1, 1])},
        "joint_targets_max_abs_diff_rad": result.diffs["joint_targets"].max_abs,
    }
    return result, report
