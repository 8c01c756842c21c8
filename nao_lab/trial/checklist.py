"""The pre-trial checklist: what a lab looks at before the robot walks, one line per item.

It is made once, after the robot's own start (its checks, stiffness on, standing) and before
the move into the start posture: the calibration (present, its age and residual), what the
camera sees now (the floor markers the calibration was fitted to and both foot tags, from a
full-frame search of a frame of now) and the robot (joint temperatures, battery, fall
manager). ``run-trial`` prints it, the log records it as start events, and the dashboard
shows it.

An item that fails warns; it does not refuse the start. The refusals (a hot joint, a low
battery, the fall manager off) are the robot's own start checks, made before this list.
"""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from nao_lab.robot.robot import RobotInfo
from nao_lab.vision.calibration import FloorCalibration

#: A calibration older than this is flagged: a camera knocked or refocused since is likely [days].
CALIBRATION_MAX_AGE_DAYS = 30.0
#: Joint temperature states of NAOqi, by level (ALMemory's Temperature/Sensor/Status).
TEMPERATURE_STATES = ("regular", "hot", "very hot", "critically hot")


@dataclass(frozen=True)
class CheckItem:
    """One line of the checklist.

    Attributes:
        name: What is checked ("calibration", "markers", ...).
        ok: Whether it is as a trial needs it.
        detail: What was found, for a person.
    """

    name: str
    ok: bool
    detail: str


@dataclass(frozen=True)
class ChecklistContext:
    """What the checklist compares with, from the trial's configuration.

    Attributes:
        calibration: The floor calibration the trial uses.
        calibration_source: Its file, or "shipped default".
        synthetic_camera: Whether the camera is the synthetic one (the shipped calibration is its own).
        marker_ids: The floor markers to look for: those the calibration was fitted to (its
            ``markers_used``), of the layout it was made from.
        foot_tag_ids: The foot tags' ids by side.
        max_residual_mm: The calibration's acceptable RMS residual [mm].
    """

    calibration: FloorCalibration
    calibration_source: str
    synthetic_camera: bool
    marker_ids: Sequence[int]
    foot_tag_ids: Mapping[str, int]
    max_residual_mm: float


def calibration_item(context: ChecklistContext, now: _dt.datetime | None = None) -> CheckItem:
    """Present, with its age and residual; the shipped one is only the synthetic camera's."""
    calibration = context.calibration
    rms_mm = float(getattr(calibration, "rms_mm", math.nan))
    parts = [f"{context.calibration_source}", f"residual {rms_mm:.2f} mm RMS" if math.isfinite(rms_mm) else "no residual recorded"]
    ok = math.isfinite(rms_mm) and rms_mm <= context.max_residual_mm
    if math.isfinite(rms_mm) and rms_mm > context.max_residual_mm:
        parts.append(f"above {context.max_residual_mm:.1f} mm: recalibrate")
    age_days = _age_days(str(getattr(calibration, "created", "")), now)
    if age_days is None:
        parts.append("date unknown")
    else:
        parts.append(f"{_age_text(age_days)} old")
        if age_days > CALIBRATION_MAX_AGE_DAYS:
            ok = False
            parts.append(f"older than {CALIBRATION_MAX_AGE_DAYS:.0f} days: recalibrate if the camera moved")
    if context.calibration_source == "shipped default" and not context.synthetic_camera:
        ok = False
        parts.append("the shipped calibration is the synthetic camera's: run nao-lab calibrate for this camera")
    return CheckItem("calibration", ok, ", ".join(parts))


def visibility_items(context: ChecklistContext, seen_ids: Sequence[int]) -> list[CheckItem]:
    """The calibration's floor markers and both foot tags in the frame of now.

    A foot tag with a marker's ID fails: a sighting of that ID may be the marker (``run-trial``
    refuses such feet before the checklist)."""
    seen = {int(i) for i in seen_ids}
    markers = sorted(int(i) for i in context.marker_ids)
    missing = [i for i in markers if i not in seen]
    marker_detail = f"{len(markers) - len(missing)} of {len(markers)} visible"
    if missing:
        marker_detail += f"; not seen: {', '.join(str(i) for i in missing)} (occluded, or the camera moved)"
    feet_missing = [f"{side} (tag {tag_id})" for side, tag_id in sorted(context.foot_tag_ids.items()) if tag_id not in seen]
    feet_detail = ", ".join(f"{side} {tag_id}" for side, tag_id in sorted(context.foot_tag_ids.items())) + " visible"
    if feet_missing:
        feet_detail = f"not seen: {', '.join(feet_missing)}; the estimate starts from the start pose and waits for them"
    feet_as_markers = [f"{side} (tag {tag_id})" for side, tag_id in sorted(context.foot_tag_ids.items()) if tag_id in markers]
    if feet_as_markers:
        feet_detail = f"{', '.join(feet_as_markers)}: a floor marker's ID, the marker may be seen as the foot; give each foot its own ID"
    return [CheckItem("markers", not missing, marker_detail), CheckItem("foot tags", not feet_missing and not feet_as_markers, feet_detail)]


def robot_items(info: RobotInfo, min_battery_percent: float) -> list[CheckItem]:
    """Joint temperatures, battery and fall manager, as the robot reports them."""
    simulated = info.backend == "kinematic"
    if info.temperature_states:
        worst_joint = max(info.temperature_states, key=lambda name: info.temperature_states[name])
        worst = int(info.temperature_states[worst_joint])
        hottest_c = max(info.temperatures_c.values()) if info.temperatures_c else math.nan
        detail = "all regular" if worst == 0 else f"{worst_joint} {TEMPERATURE_STATES[min(worst, 3)]}"
        if math.isfinite(hottest_c):
            detail += f", hottest {hottest_c:.0f} °C"
        temperatures = CheckItem("joint temperatures", worst == 0, detail)
    else:
        temperatures = CheckItem("joint temperatures", True, "n/a (simulated robot)" if simulated else "not published by this robot")
    if info.battery_percent is None:
        battery = CheckItem("battery", True, "n/a (simulated robot)" if simulated else "not published by this robot")
    else:
        low = info.battery_percent < min_battery_percent
        battery = CheckItem("battery", not low, f"{info.battery_percent:.0f} %" + (f", below {min_battery_percent:.0f} %: charge it" if low else ""))
    if info.fall_manager_on is None:
        fall = CheckItem("fall manager", True, "n/a (simulated robot)" if simulated else "unknown (the robot cannot tell)")
    else:
        fall = CheckItem("fall manager", info.fall_manager_on, "on" if info.fall_manager_on else "off: a falling robot would not protect itself")
    return [temperatures, battery, fall]


def format_item(item: CheckItem) -> str:
    """One printed line: ``[ok] name: detail`` or ``[!!] name: detail``."""
    return f"[{'ok' if item.ok else '!!'}] {item.name}: {item.detail}"


def _age_days(created: str, now: _dt.datetime | None) -> float | None:
    try:
        stamp = _dt.datetime.fromisoformat(created)
    except ValueError:
        return None
    if stamp.tzinfo is None:
        stamp = stamp.replace(tzinfo=_dt.timezone.utc)
    now = now or _dt.datetime.now(_dt.timezone.utc)
    return max(0.0, (now - stamp).total_seconds() / 86400.0)


def _age_text(days: float) -> str:
    if days < 1.0 / 24:
        return f"{days * 1440:.0f} min"
    if days < 2.0:
        return f"{days * 24:.0f} h"
    return f"{days:.0f} days"
