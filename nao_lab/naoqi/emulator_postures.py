"""ALRobotPosture's side of the emulator: what posture the body stands in, and when StandInit
is reached."""

from __future__ import annotations

import math
import time

import numpy as np

from nao_lab.naoqi import names as names_
from nao_lab.naoqi.emulator_body import EmulatedBody

#: A robot tilted more than this from vertical does not stand (ALRobotPosture) [rad].
STANDING_TILT_RAD = math.radians(25.0)

#: ALRobotPosture recognises StandInit while every joint is this close to it [rad].
POSTURE_TOLERANCE_RAD = math.radians(8.0)

#: A posture is reached when every joint is this close to it [rad] ...
POSTURE_REACHED_RAD = 0.01
#: ... or within this of it and at rest (moving less than POSTURE_AT_REST_RAD a cycle for
#: POSTURE_REST_CYCLES cycles): a servo under load settles a little off its target.
POSTURE_NEAR_RAD = 0.05
POSTURE_AT_REST_RAD = 2e-4
POSTURE_REST_CYCLES = 5

#: How long a posture change may take before the emulator reports it done anyway [s].
POSTURE_TIMEOUT_S = 10.0


def posture_of(body: EmulatedBody) -> tuple[str, str]:
    """What ALRobotPosture reports: (posture, family)."""
    with body.lock:
        upright = not body.fallen and (body.tilt_rad is None or body.tilt_rad <= STANDING_TILT_RAD)
        if body.foot_weight_kg is not None and sum(body.foot_weight_kg) <= 0.0:
            upright = False  # nothing on the feet: the robot lies, or is held up
        if not upright:
            return "Unknown", "Unknown"
        error_rad = float(np.abs(body.measured_rad - body.stand_rad).max())
    posture = names_.STAND_POSTURE if error_rad <= POSTURE_TOLERANCE_RAD else "Unknown"
    return posture, names_.STANDING_FAMILY


def is_down(body: EmulatedBody) -> bool:
    """Whether the body has fallen or is tilted beyond standing (it must get up first)."""
    with body.lock:
        return body.fallen or (body.tilt_rad is not None and body.tilt_rad > STANDING_TILT_RAD)


def command_stand_init(body: EmulatedBody, speed_fraction: float) -> None:
    """Make StandInit the target of every joint, at ``speed_fraction`` of its speed."""
    with body.lock:
        body.target_rad = body.stand_rad.copy()
        body.fraction[:] = min(1.0, max(0.05, float(speed_fraction)))
        body.dcm_segments = [None] * len(body.joint_names)


def wait_for_stand_init(body: EmulatedBody, cycle_s: float) -> None:
    """Block until the measured joints reach StandInit (see POSTURE_REACHED_RAD), or
    POSTURE_TIMEOUT_S passed."""
    deadline_s = time.monotonic() + POSTURE_TIMEOUT_S
    previous_rad, still_cycles = None, 0
    while time.monotonic() < deadline_s:
        with body.lock:
            measured_rad = body.measured_rad.copy()
        error_rad = float(np.abs(measured_rad - body.stand_rad).max())
        if error_rad < POSTURE_REACHED_RAD:
            break
        # a physics robot's servos hold the posture a little off under gravity: it is
        # reached when the joints have come to rest near it
        moving = previous_rad is None or float(np.abs(measured_rad - previous_rad).max()) > POSTURE_AT_REST_RAD
        still_cycles = 0 if moving else still_cycles + 1
        if error_rad < POSTURE_NEAR_RAD and still_cycles >= POSTURE_REST_CYCLES:
            break
        previous_rad = measured_rad
        time.sleep(cycle_s)
