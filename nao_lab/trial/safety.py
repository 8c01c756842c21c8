"""The safety envelope of a trial: every reason to stop, checked each tick.

Each check returns an :class:`Abort` with a machine-readable reason and a message a person
can act on; the runner then makes a safe stop (the robot stands, stiffness stays on) and
logs the event.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_lab.math.rotations import rpy_from_matrix, tilt_from_roll_pitch

#: Every abort reason a trial can end with.
ABORT_REASONS = (
    "tracking_error",
    "tags_lost",
    "ik_failures",
    "joint_limit",
    "fell",
    "robot_link_lost",
    "camera_failed",
    "interrupted",
    "e-stop",
    "internal_error",
    "log_failed",
    "disk_low",
    "stalled",
    "dashboard_lost",
    "vision_starved",
    "camera_moved",
    "weight_not_moved",
)


@dataclass(frozen=True)
class Abort:
    """Why a trial stops early.

    Attributes:
        reason: One of :data:`ABORT_REASONS`.
        message: What happened and what to do.
        stamp_ns: When it was decided [ns].
    """

    reason: str
    message: str
    stamp_ns: int


@dataclass(frozen=True)
class SafetyLimits:
    """Bounds of the safety envelope.

    Attributes:
        max_abs_x_error_m: Largest |x_b - x_d| [m].
        tag_lost_timeout_s: Longest time without a stance-foot sighting [s].
        max_consecutive_ik_failures: IK failures in a row before aborting.
        min_base_height_m: Lowest torso height before the robot counts as fallen [m].
        max_base_tilt_rad: Largest torso roll or pitch [rad].
        joint_limit_margin_rad: A measured joint closer than this to a limit aborts [rad].
    """

    max_abs_x_error_m: float = 0.10
    tag_lost_timeout_s: float = 2.0
    max_consecutive_ik_failures: int = 5
    min_base_height_m: float = 0.20
    max_base_tilt_rad: float = math.radians(30.0)
    joint_limit_margin_rad: float = math.radians(0.5)


#: What a lost tag asks the lab to look at, by default.
VIEW_HINT = "check the camera's view of the feet and the lighting"
#: ... and where the camera renders the physics NAO's own body: the crouched walk's knees and
#: shins lie over tags on top of the feet, and from a camera behind or beside the robot its
#: head, torso and hands lie over the toes (measured: the synthetic camera's pose and feet lose
#: the stance tag within 2 s; the shipped rendered lab, none in 30 s).
RENDERED_BODY_VIEW_HINT = (
    "the rendered robot's own body hides the foot tags from this camera's pose: put the tags where the camera sees them "
    "and the camera ahead of the robot (as the shipped rendered lab does: configs/feet_toe_plates.yaml, "
    "configs/calibration/rendered_overhead.yaml), or draw the feet alone (camera.rendered_body: false)"
)


class SafetyEnvelope:
    """Checks one tick's state against :class:`SafetyLimits`.

    Args:
        limits: The bounds.
        joint_names: Names of the measured joints, for messages.
        lower_rad: Lower joint limits [rad].
        upper_rad: Upper joint limits [rad].
        view_hint: What the abort for lost tags asks the lab to look at.
    """

    def __init__(self, limits: SafetyLimits, joint_names: tuple[str, ...], lower_rad: np.ndarray, upper_rad: np.ndarray, view_hint: str = VIEW_HINT):
        self.limits = limits
        self.view_hint = view_hint
        self.joint_names = joint_names
        self.lower_rad = np.asarray(lower_rad)
        self.upper_rad = np.asarray(upper_rad)
        self._ik_failures = 0

    def check_tilt(self, stamp_ns: int, torso_angles_rad: tuple[float, float] | None) -> Abort | None:
        """A fall, seen by the robot's inertial unit (AngleX, AngleY) [rad]; None when it is
        upright within the limit or has no inertial unit."""
        if torso_angles_rad is None:
            return None
        roll, pitch = torso_angles_rad
        tilt = tilt_from_roll_pitch(roll, pitch)
        if tilt <= self.limits.max_base_tilt_rad:
            return None
        return Abort(
            "fell",
            f"the inertial unit reads a torso tilt of {math.degrees(tilt):.0f} deg (roll {math.degrees(roll):.0f}, "
            f"pitch {math.degrees(pitch):.0f} deg; limit {math.degrees(self.limits.max_base_tilt_rad):.0f} deg): the robot is falling",
            stamp_ns,
        )

    def check_state(
        self,
        stamp_ns: int,
        x_error_m: float,
        vision_age_s: float,
        joint_positions_rad: np.ndarray,
        transform_torso_to_world: np.ndarray,
        torso_angles_rad: tuple[float, float] | None = None,
    ) -> Abort | None:
        """The first limit the tick's state breaks, or None: checked before the tick's
        command is computed, so that a broken limit never gets one more command.

        ``x_error_m`` is x_b - x_d(t). ``torso_angles_rad`` is the robot's own inertial unit
        (AngleX, AngleY), when it has one: unlike the estimated torso, which stands on a
        stance sole assumed flat, it sees the robot tip over its sole's edge.
        """
        limits = self.limits
        tipped = self.check_tilt(stamp_ns, torso_angles_rad)
        if tipped is not None:
            return tipped
        if vision_age_s > limits.tag_lost_timeout_s:
            return Abort(
                "tags_lost",
                f"the stance foot's tag has not been seen for {vision_age_s:.2f} s (timeout {limits.tag_lost_timeout_s} s): {self.view_hint}",
                stamp_ns,
            )
        if math.isnan(x_error_m) or abs(x_error_m) > limits.max_abs_x_error_m:
            return Abort("tracking_error", f"|x_b - x_d| = {abs(x_error_m) * 1000:.0f} mm exceeds {limits.max_abs_x_error_m * 1000:.0f} mm", stamp_ns)
        height = float(transform_torso_to_world[2, 3])
        roll, pitch, _ = rpy_from_matrix(transform_torso_to_world[:3, :3])
        if height < limits.min_base_height_m or max(abs(roll), abs(pitch)) > limits.max_base_tilt_rad:
            return Abort(
                "fell",
                f"the torso is at {height * 100:.1f} cm, roll {math.degrees(roll):.0f} deg, pitch {math.degrees(pitch):.0f} deg: the robot is falling",
                stamp_ns,
            )
        gap = np.minimum(joint_positions_rad - self.lower_rad, self.upper_rad - joint_positions_rad)
        worst = int(np.argmin(gap))
        if gap[worst] < limits.joint_limit_margin_rad:
            return Abort("joint_limit", f"{self.joint_names[worst]} is at its limit ({math.degrees(joint_positions_rad[worst]):.1f} deg)", stamp_ns)
        return None

    def check_command(self, stamp_ns: int, ik_failed: bool) -> Abort | None:
        """The computed command, before it is sent: too many IK failures in a row abort."""
        self._ik_failures = self._ik_failures + 1 if ik_failed else 0
        if self._ik_failures >= self.limits.max_consecutive_ik_failures:
            return Abort("ik_failures", f"the IK failed {self._ik_failures} ticks in a row: the desired outputs are out of reach", stamp_ns)
        return None


#: A kinematic landing the foot pressure has not confirmed for this long is reported [s]
#: (the physics NAO's confirm it one control period later in a normal walk).
LANDING_DISAGREEMENT_S = 0.06


class StallWatchdog:
    """A walk that stopped walking: no landing for ``max_gap_s``. On a robot whose servos
    cannot deliver what the gait asks for, the walk stands still with every other limit kept;
    this makes that a failure. (A phase s that stops advancing is covered by the same gap: s
    starts again at each landing, so an s stuck for the gap is a landing missing for it.)

    Args:
        max_gap_s: Longest time without a landing [s].
    """

    def __init__(self, max_gap_s: float):
        if not max_gap_s > 0:
            raise ValueError(f"max_gap_s must be positive, got {max_gap_s}")
        self.max_gap_s = float(max_gap_s)
        self._step: int | None = None
        self._landed_s = 0.0

    def check(self, t_s: float, step_index: int, s: float, stamp_ns: int) -> Abort | None:
        """Abort("stalled") when no landing came for too long, else None."""
        if step_index != self._step:
            self._step, self._landed_s = step_index, t_s
        gap_s = t_s - self._landed_s
        if gap_s <= self.max_gap_s:
            return None
        return Abort(
            "stalled",
            f"no landing for {gap_s:.1f} s (limit {self.max_gap_s:.1f} s), the phase s stays at {s:.2f}: "
            "the walk has stopped; the servos may not deliver what the gait asks for",
            stamp_ns,
        )


class UnmovedLandingWatch:
    """Landings the kinematics saw that moved no weight (see
    :mod:`nao_lab.estimation.weight_shift`). A swing foot comes within the kinematics'
    contact height a control period before its sole touches (the physics NAO's FSR confirm it
    one tick later, every step), so a refusal is reported once it has lasted
    :data:`LANDING_DISAGREEMENT_S`, at most once a step; one that lasts ``max_unmoved_s``
    stops the trial. A robot whose roll servos cannot shift its weight (a NAO held to its
    rated torques, a weak motor) otherwise stands at the end of a step with its phase stuck
    until the stall watchdog's longer gap, and the reason named here says what is wrong.

    Args:
        max_unmoved_s: Longest refusal [s].
    """

    def __init__(self, max_unmoved_s: float):
        if not max_unmoved_s > 0:
            raise ValueError(f"max_unmoved_s must be positive, got {max_unmoved_s}")
        self.max_unmoved_s = float(max_unmoved_s)
        #: Steps whose landing was refused for longer than :data:`LANDING_DISAGREEMENT_S`.
        self.refused_steps = 0
        self._since_s: float | None = None  # the current refusal's start
        self._unmoved_s = 0.0  # ... and how long it has lasted
        self._reported_step: int | None = None
        self._swing, self._weights = "", ""  # the refused foot, its readings in words

    def check(
        self, t_s: float, step_index: int, stance: str, refused: bool, foot_weight_kg: tuple[float, float] | None, stamp_ns: int
    ) -> tuple[str | None, Abort | None]:
        """(a report of the step's refusal or None, Abort("weight_not_moved") or None) for one tick.

        Args:
            t_s: Time since the start [s].
            step_index, stance: The controller's step and stance after the tick.
            refused: Whether the tick's landing was refused.
            foot_weight_kg: The (left, right) FSR totals of the tick [kg], for the report.
            stamp_ns: The reading's stamp [ns].
        """
        if not refused:
            self._since_s = None
            return None, None
        if self._since_s is None:
            self._since_s = t_s
        self._swing = "right" if stance == "left" else "left"
        self._weights = "" if foot_weight_kg is None else f" (FSR: left {foot_weight_kg[0]:.2f} kg, right {foot_weight_kg[1]:.2f} kg)"
        self._unmoved_s = t_s - self._since_s
        report = None
        if self._unmoved_s >= LANDING_DISAGREEMENT_S - 1e-9 and self._reported_step != step_index:
            self._reported_step = step_index
            self.refused_steps += 1
            report = (
                f"landing refused: step {step_index + 1}: the kinematics have put the {self._swing} foot down for "
                f"{1e3 * self._unmoved_s:.0f} ms, but the foot pressure disagrees{self._weights}: the weight has not moved onto it"
            )
        if self._unmoved_s < self.max_unmoved_s:
            return report, None
        return report, self._abort(f"for {self._unmoved_s:.1f} s (limit {self.max_unmoved_s:.1f} s)", stamp_ns)

    def explain(self, abort: Abort) -> Abort:
        """``abort`` as the stall it comes from, when it comes while a landing is refused: with
        its phase stuck at the step's end, the walk's outputs run out of the IK's reach."""
        if self._since_s is None or self._unmoved_s < LANDING_DISAGREEMENT_S - 1e-9:
            return abort
        return self._abort(f"for {self._unmoved_s:.1f} s, and then {abort.reason}: {abort.message}", abort.stamp_ns)

    def _abort(self, how_long: str, stamp_ns: int) -> Abort:
        return Abort(
            "weight_not_moved",
            f"the weight has not moved onto the {self._swing} foot {how_long}; the kinematics put it down{self._weights}: "
            "the hip and ankle roll servos may not deliver the weight shift (their torque limit, a hot joint)",
            stamp_ns,
        )
