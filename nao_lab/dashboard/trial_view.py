"""One recorded trial's log as its page on the dashboard shows it.

A log's read model (:func:`nao_lab.log.trial_log.read_trial_log`) becomes the page's series
(``t_s`` from the trial's start, x_b, x_d and their error in metres, the estimate p_b),
its footholds and events, and its detections sorted by stamp; the calibration the trial
logged puts the path x_d and the base p_b into the camera image, in pixels, and a logged
detections message takes the layout of the live one, so a page draws both alike. Camera
frames are not decoded here: the page asks for them one at a time, by stamp.

Which trials there are, their caching and the API's answers are :mod:`.trials`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nao_lab.errors import NaoLabError
from nao_lab.log.trial_log import Detection, Frame, TrialLog, read_trial_log


@dataclass
class ParsedLog:
    """What the trial page shows of a log, from its read model; frames are read by stamp."""

    log: TrialLog
    start_ns: int | None
    series: dict[str, np.ndarray]
    source: str
    footholds: list[dict[str, Any]]
    events: list[dict[str, Any]]
    detections: list[Detection]  # by log stamp
    calibration: Any = None  # the trial's FloorCalibration (from its attachment), for the overlays

    @property
    def truncated(self) -> bool:
        return self.log.truncated

    @property
    def frames(self) -> list[Frame]:
        return self.log.frames

    @property
    def detection_stamps_ns(self) -> np.ndarray:
        return np.array([detection.stamp_ns for detection in self.detections], dtype=np.int64)


def nearest_index(source_ns: np.ndarray, target_ns: np.ndarray) -> np.ndarray:
    """Index into sorted, non-empty ``source_ns`` of the stamp nearest to each of ``target_ns``."""
    if len(source_ns) == 1:
        return np.zeros(len(target_ns), dtype=int)
    right = np.clip(np.searchsorted(source_ns, target_ns), 1, len(source_ns) - 1)
    left = right - 1
    return np.where(np.abs(source_ns[left] - target_ns) <= np.abs(source_ns[right] - target_ns), left, right)


def parse_log(path: Path) -> ParsedLog:
    """The plotted series of a log (through its read model: the images are not decoded)."""
    log = read_trial_log(path)
    ticks, truth = log.ticks, log.truth
    start_ns = log.start_ns if log.start_ns is not None else log.first_stamp_ns
    series: dict[str, np.ndarray] = {}
    source = "estimate"
    if len(ticks) and start_ns is not None:
        series["t_s"] = (ticks.deadline_ns - start_ns) / 1e9
        series["x_d_m"] = ticks.desired_component("x_b")
        series["y_d_m"] = ticks.desired_component("y_b")
        series["x_estimate_m"] = ticks.base_estimate_m[:, 0]
        series["y_estimate_m"] = ticks.base_estimate_m[:, 1]
        if truth is not None:
            source = "ground_truth"
            series["x_b_m"], series["y_b_m"] = truth.torso_xy_m[:, 0], truth.torso_xy_m[:, 1]
        else:
            series["x_b_m"], series["y_b_m"] = series["x_estimate_m"], series["y_estimate_m"]
        series["error_m"] = series["x_b_m"] - series["x_d_m"]

    def since_start(stamp_ns: int) -> float | None:
        return None if start_ns is None else (stamp_ns - start_ns) / 1e9

    return ParsedLog(
        log=log,
        start_ns=start_ns,
        series=series,
        source=source,
        footholds=[
            {"step": step, "side": f.side, "x_m": f.x_m, "y_m": f.y_m, "planned_y_m": None, "t_s": f.t_s} for step, f in enumerate(log.footholds, start=1)
        ],
        events=[
            {"t_s": since_start(event.stamp_ns), "stamp_ns": event.stamp_ns, "level": event.level, "name": event.name, "message": event.text}
            for event in log.events
        ],
        detections=sorted(log.detections, key=lambda detection: detection.stamp_ns),
        calibration=_logged_calibration(log),
    )


def _logged_calibration(log: TrialLog) -> Any:
    """The calibration the trial used (its ``calibration.yaml`` attachment), or None."""
    from nao_lab.vision.calibration import calibration_from_dict

    try:
        raw = log.yaml_attachment("calibration.yaml")
        return None if raw is None else calibration_from_dict(raw, f"{log.path.name}: calibration.yaml")
    except (NaoLabError, ValueError):
        return None  # the overlays go without the base and the path


def path_px(parsed: ParsedLog) -> list[list[float]] | None:
    """x_d's line on the floor (along X_W, from its first to its last value), in the image."""
    x_d = parsed.series.get("x_d_m")
    if parsed.calibration is None or x_d is None or not len(x_d):
        return None
    xs = np.linspace(float(np.nanmin(x_d)), float(np.nanmax(x_d)), 31)
    points = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    return [[float(u), float(v)] for u, v in parsed.calibration.world_to_image(points)]


def base_px(parsed: ParsedLog, stamp_ns: int) -> list[float] | None:
    """The estimated base p_b at the tick nearest ``stamp_ns``, on the floor, in the image (as live)."""
    t_s, x, y = (parsed.series.get(key) for key in ("t_s", "x_estimate_m", "y_estimate_m"))
    if parsed.calibration is None or t_s is None or not len(t_s) or parsed.start_ns is None:
        return None
    tick = int(nearest_index(parsed.start_ns + np.round(t_s * 1e9).astype(np.int64), np.array([stamp_ns], dtype=np.int64))[0])
    if not (np.isfinite(x[tick]) and np.isfinite(y[tick])):
        return None
    u, v = parsed.calibration.world_to_image(np.array([[x[tick], y[tick], 0.0]]))[0]
    return [float(u), float(v)]


def overlay_of(detections: dict[str, Any]) -> dict[str, Any]:
    """A logged nao_lab.TagDetections in the layout of the live ``detections`` message, so a
    page draws recorded and live overlays alike: foot tags apart from the floor's markers."""
    foot_sides = {int(f["tag_id"]): f["side"] for f in detections.get("feet", []) if "tag_id" in f}

    def corners(entry: dict[str, Any]) -> list[list[float]]:
        return [[float(c["x"]), float(c["y"])] for c in entry.get("corners_px", [])]

    markers, feet = [], []
    for entry in detections.get("detections", []):
        tag_id = int(entry["tag_id"])
        if tag_id in foot_sides:
            feet.append({"side": foot_sides[tag_id], "id": tag_id, "corners_px": corners(entry)})
        else:
            markers.append({"id": tag_id, "corners_px": corners(entry)})
    stamp = detections.get("timestamp", {})
    return {
        "type": "detections",
        "stamp_ns": int(stamp.get("sec", 0)) * 1_000_000_000 + int(stamp.get("nsec", 0)),
        "markers": markers,
        "feet": feet,
        "base_px": None,
    }
