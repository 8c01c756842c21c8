"""What a running trial tells its live views: the message types and their fields, declared once.

This module sits below both the trial and the dashboard, so that the trial builds these
messages and the dashboard reads them without either importing the other's code (the
dashboard imports nothing of the trial). The trial (in its own process) publishes plain
JSON-able dicts through a
:class:`nao_lab.dashboard.feed.DashboardFeed`; the dashboard server keeps the latest state
and the history of a trial from them and forwards them to the browsers over WebSocket. Every
message has a ``type``; the builders below are the only place their layout is written.
Lengths are metres, angles radians, times seconds unless a name says otherwise.

=============  =====================================================================================
type           fields
=============  =====================================================================================
trial          robot {backend, kind: mock|simulation|emulator|real, body_id}, camera {source, width, height},
               duration_s, rate_hz, path_px [[u, v], ...] (x_d's line on the floor, in the image),
               config (name)
checklist      items [{name, ok, detail}] (calibration, markers, foot tags, temperatures, battery,
               fall manager)
state          state: one of TRIAL_STATES (the trial's phase), reason (abort reason or null),
               message (or null), standing (true: the stop was confirmed, both soles down and flat,
               stiffness on; false: it failed; null: not known or not ended), log (the log's file
               name, set once the trial has ended; the page links to its record), exit_code (the
               command's exit code once ended, else null)
tick           t_s, duration_s, x_b_m, x_d_m, y_b_m, y_d_m, error_m (x_b - x_d), s, stance, step,
               theta_source, estimate_mode, lost_ticks, overruns, lateness_ms, frame_share (0..1
               or null), degraded (bool), degraded_reasons [text] (why the trial runs degraded:
               too few frames processed, too many ticks lost), link {state: ok|lost|n/a,
               latency_ms or null}, safety {state, estop}, refused_landings (steps whose landing the
               kinematics saw but the foot sensors did not: the weight did not move), hottest [{joint, temperature_c, state}]
               (the hottest joint motors, hottest first, with NAOqi's temperature state 0 regular ..
               3 critically hot; empty for a robot that reports no temperatures)
foothold       side, x_m, y_m, planned_y_m, t_s
detections     stamp_ns, markers [{id, corners_px}], feet [{side, id, corners_px}], base_px [u, v]
               or null (the estimated base projected into the image)
=============  =====================================================================================

Camera images travel beside these as JPEG bytes (``DashboardFeed.publish_image``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

#: The trial's phases, in the order a trial goes through them (see
#: :mod:`nao_lab.trial.phases`): idle (no trial), preflight (checks, wake-up, the plan),
#: move_to_start, walk, stop (the command that ends the walk), stand (waiting for and
#: confirming the stand), and how it ended: done, refused (nothing moved), aborted.
TRIAL_STATES = ("idle", "preflight", "move_to_start", "walk", "stop", "stand", "done", "refused", "aborted")
#: The states a trial ends in.
FINAL_STATES = ("done", "refused", "aborted")

#: What kind of robot a backend is: the page makes it unmistakable.
ROBOT_KINDS = {"kinematic": "mock", "mujoco": "simulation", "naoqi": "real"}
#: The kind of a NAOqi peer that reports itself emulated (``nao-lab fake-naoqi``): no NAO moves.
EMULATOR_KIND = "emulator"


def robot_kind(robot_backend: str, emulated: bool = False) -> str:
    """What kind of robot the page names: ``emulated`` (what the robot reports, see
    :attr:`nao_lab.robot.robot.RobotInfo.emulated`) makes a NAOqi peer an emulator; an unknown
    backend counts as real, the kind that warns most."""
    return EMULATOR_KIND if emulated else ROBOT_KINDS.get(robot_backend, "real")


def trial(
    robot_backend: str,
    body_id: str,
    camera_source: str,
    image_size: tuple[int, int],
    duration_s: float,
    rate_hz: float,
    path_px: Sequence[Sequence[float]],
    config_name: str,
    emulated: bool = False,
) -> dict[str, Any]:
    """The trial's description, sent once at its start. ``emulated``: a NAOqi emulator, not a NAO."""
    kind = robot_kind(robot_backend, emulated)
    return {
        "type": "trial",
        "robot": {"backend": robot_backend, "kind": kind, "body_id": body_id},
        "camera": {"source": camera_source, "width": int(image_size[0]), "height": int(image_size[1])},
        "duration_s": float(duration_s),
        "rate_hz": float(rate_hz),
        "path_px": [[float(u), float(v)] for u, v in path_px],
        "config": config_name,
    }


def checklist(items: Sequence[tuple[str, bool, str]]) -> dict[str, Any]:
    """The pre-trial checklist: (name, ok, detail) per item."""
    return {"type": "checklist", "items": [{"name": name, "ok": bool(ok), "detail": detail} for name, ok, detail in items]}


def state(
    name: str, reason: str | None = None, message: str | None = None, standing: bool | None = None, log: str | None = None, exit_code: int | None = None
) -> dict[str, Any]:
    """The trial's phase changed (``standing``, ``log`` and ``exit_code`` tell how it ended)."""
    if name not in TRIAL_STATES:
        raise ValueError(f"unknown trial state '{name}'; one of {', '.join(TRIAL_STATES)}")
    return {"type": "state", "state": name, "reason": reason, "message": message, "standing": standing, "log": log, "exit_code": exit_code}


def tick(status: Any, y_desired_m: float, link_state: str, link_latency_ms: float | None, safety_state: str, estop: bool) -> dict[str, Any]:
    """One control tick, from the runner's :class:`nao_lab.trial.outcome.TickStatus`."""
    return {
        "type": "tick",
        "t_s": float(status.t_s),
        "duration_s": float(status.duration_s),
        "x_b_m": float(status.x_base_m),
        "x_d_m": float(status.x_desired_m),
        "y_b_m": float(status.y_base_m),
        "y_d_m": float(y_desired_m),
        "error_m": float(status.x_base_m - status.x_desired_m),
        "s": float(status.s),
        "stance": status.stance,
        "step": int(status.step_index),
        "theta_source": status.theta_source,
        "estimate_mode": status.estimate_mode,
        "lost_ticks": int(status.lost_ticks),
        "overruns": int(status.overruns),
        "lateness_ms": float(status.lateness_ms),
        "frame_share": None if status.frame_share is None else float(status.frame_share),
        "degraded": bool(status.degraded),
        "degraded_reasons": [str(reason) for reason in status.degraded],
        "link": {"state": link_state, "latency_ms": link_latency_ms},
        "safety": {"state": safety_state, "estop": bool(estop)},
        "refused_landings": int(status.refused_landings),
        "hottest": [{"joint": str(joint), "temperature_c": float(temperature_c), "state": int(state)} for joint, temperature_c, state in status.hottest_joints],
    }


def foothold(side: str, x_m: float, y_m: float, planned_y_m: float, t_s: float) -> dict[str, Any]:
    """A foot landed."""
    return {"type": "foothold", "side": side, "x_m": float(x_m), "y_m": float(y_m), "planned_y_m": float(planned_y_m), "t_s": float(t_s)}


def detections(stamp_ns: int, markers: Sequence[tuple[int, Any]], feet: Sequence[tuple[str, int, Any]], base_px: Sequence[float] | None) -> dict[str, Any]:
    """What vision saw in one frame: (id, 4x2 corners) per marker, (side, id, corners) per foot tag."""

    def corners(values: Any) -> list[list[float]]:
        return [[float(u), float(v)] for u, v in values]

    return {
        "type": "detections",
        "stamp_ns": int(stamp_ns),
        "markers": [{"id": int(tag_id), "corners_px": corners(c)} for tag_id, c in markers],
        "feet": [{"side": side, "id": int(tag_id), "corners_px": corners(c)} for side, tag_id, c in feet],
        "base_px": None if base_px is None else [float(base_px[0]), float(base_px[1])],
    }
