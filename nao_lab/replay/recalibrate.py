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
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nao_lab.errors import LogReadError
from nao_lab.estimation.base_estimator import PlanarPose
from nao_lab.log.reader import read_attachment, read_log
from nao_lab.replay.rerun import RerunResult, Sightings, rerun_log
from nao_lab.vision.calibration import FloorCalibration, load_calibration
from nao_lab.vision.feet import FeetConfig, feet_from_dict
from nao_lab.vision.foot_pose import foot_pose_from_corners


def logged_feet(path: str | Path) -> FeetConfig:
    """The foot tags as the trial used them (the log's feet.yaml).

    Raises:
        LogReadError: The log has none (written before log format 2).
    """
    data = read_attachment(path, "feet.yaml")
    if data is None:
        raise LogReadError("the log has no attached feet.yaml (it predates log format 2): the soles cannot be recomputed", Path(path))
    return feet_from_dict(yaml.safe_load(data), f"{Path(path).name}: feet.yaml")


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


def recalibrated_rerun(path: str | Path, calibration_path: str | Path) -> tuple[RerunResult, dict[str, Any]]:
    """Re-run the trial's estimator (and controller) on its soles seen through another calibration.

    Returns:
        The re-run, and a report: how p_b would have changed (max and RMS of its x and y
        shifts, and at the end), next to the calibrations' residuals.

    Raises:
        CalibrationError: The new calibration cannot be read, or is for another image size.
        LogReadError: The log cannot be re-run (see :func:`nao_lab.replay.rerun.rerun_log`).
    """
    log = read_log(path, topics=())
    new = load_calibration(calibration_path)
    old_size = json.loads(log.metadata.get("calibration", {}).get("summary", "{}")).get("image_size")
    if old_size is not None:
        new.check_image_size(tuple(old_size))
    method = json.loads(log.metadata["config"]["resolved_json"]).get("vision", {}).get("method", "plane")
    # the walk as it was: the estimator's stance changes where the trial's did
    result = rerun_log(path, sightings_of=sightings_through(new, logged_feet(path), method), stance_from_log=True)
    shift_m = result.rerun_base_m[:, :2] - result.logged_base_m[:, :2]
    report = {
        "calibration": str(calibration_path),
        "calibration_rms_mm": new.rms_mm,
        "ticks": result.ticks,
        "p_b_shift_max_abs_m": {"x": float(np.max(np.abs(shift_m[:, 0]))), "y": float(np.max(np.abs(shift_m[:, 1])))},
        "p_b_shift_rms_m": {"x": float(np.sqrt(np.mean(shift_m[:, 0] ** 2))), "y": float(np.sqrt(np.mean(shift_m[:, 1] ** 2)))},
        "p_b_shift_final_m": {"x": float(shift_m[-1, 0]), "y": float(shift_m[-1, 1])},
        "joint_targets_max_abs_diff_rad": result.diffs["joint_targets"].max_abs,
    }
    return result, report
