"""From a double-support stand to a gait's start posture without sliding a loaded sole.

A NAO wakes up in StandInit, both soles flat on the floor; a trial starts in the gait's start
posture, the swing sole one step behind the stance sole. Blending the joint angles from one
to the other drags a sole along the floor. The planner here instead moves in three phases:

1. ``shift_over_stance``: both soles stay where they are while the torso moves so that the
   centre of mass (CoM) comes over the stance sole; the head and arms blend to the target.
2. ``lift_step``: the other foot lifts straight up, moves to its place in the target
   posture and is put down flat, the torso still over the stance sole.
3. ``shift_back``: both soles stay again while the torso moves to the target posture.

When the target's feet already stand as the start's do (within 2 mm and 1 deg) there is no
step: one double-support move, ``shift``, goes straight to the target and takes up what
difference there is.

Every phase is a straight line in the controlled outputs h_c (:mod:`nao_lab.control.outputs`)
solved by the stance IK, so the soles the outputs hold stay exactly put. The planner works in
a world frame at the stance sole (``transform_stance_sole_to_world`` is the identity): the
world outputs are then stance-sole relative, and the plan holds wherever the robot stands.
It is pure kinematics on the nominal model; the motion is slow enough to be quasi-static only
in so far as ``speed_fraction`` makes it so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_lab.control.ik import StanceIK
from nao_lab.control.outputs import YAW_SW_INDEX
from nao_lab.errors import ConfigError, NaoLabError
from nao_lab.math.rotations import wrap_angle
from nao_lab.model.joints import JOINT_NAMES, OTHER_SIDE
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.output_names import N_LEG_OUTPUTS, OUTPUT_NAMES

#: Phase names.
SHIFT_OVER_STANCE = "shift_over_stance"
LIFT_STEP = "lift_step"
SHIFT_BACK = "shift_back"
SHIFT = "shift"

#: The swing sole must clear the floor by at least this much [m].
MIN_LIFT_HEIGHT_M = 0.01
#: Shortest start-to-stop motion [s]: even a tiny move gets time for the servos to follow.
MIN_SEGMENT_DURATION_S = 0.3
#: Feet configurations closer than this count as equal: no step is needed [m, rad].
SAME_FEET_POSITION_M = 0.002
SAME_FEET_ANGLE_RAD = math.radians(1.0)
#: Distance the CoM is placed inside the stance sole outline [m].
COM_TARGET_MARGIN_M = 0.025
#: Smallest distance of the CoM inside the stance sole outline while the other foot is up [m].
MIN_COM_MARGIN_M = 0.015
#: How far snapping onto the exact start and target joints may move a sole [m, rad].
SOLE_SNAP_TOLERANCE_M = 1e-4
SOLE_SNAP_TOLERANCE_RAD = 1e-3
#: The CoM placement iterates until the CoM is this close to its target [m].
COM_TOLERANCE_M = 1e-6
COM_MAX_ITERATIONS = 30
#: Points on each segment's path from which its largest dq/du is estimated.
PATH_GRID_POINTS = 41
#: The grid's chords underestimate the largest dq/du slightly: stretch the duration by this.
DURATION_SAFETY_FACTOR = 1.1
#: Largest du/dτ of the minimum-jerk time law u(τ) = 10τ³ - 15τ⁴ + 6τ⁵ (at τ = 1/2).
MINIMUM_JERK_PEAK_RATE = 1.875

_X_B, _Y_B, _Z_B, _ROLL_B, _PITCH_B = (OUTPUT_NAMES.index(n) for n in ("x_b", "y_b", "z_b", "roll_b", "pitch_b"))
_Z_SW = OUTPUT_NAMES.index("z_sw")
#: Outputs of the swing sole pose.
_SWING_SOLE_OUTPUTS = np.arange(_PITCH_B + 1, N_LEG_OUTPUTS)
#: Everything the torso does in the first phase except where it goes over the floor.
_TORSO_HEIGHT_AND_TILT = np.array([_Z_B, _ROLL_B, _PITCH_B])
_UPPER_BODY_OUTPUTS = np.arange(N_LEG_OUTPUTS, len(OUTPUT_NAMES))

#: The planner's world: the stance sole at the origin, flat.
_TRANSFORM_STANCE_SOLE_TO_WORLD = np.eye(4)


@dataclass(frozen=True)
class StartTransition:
    """A planned start transition: joint targets to stream at the control rate.

    Attributes:
        times_s: Sample times (K,) from 0, at 1/rate_hz spacing [s].
        joints_rad: Joint targets (K, 24) in JOINT_NAMES order [rad]; the first row is the start
            joints, the last the target joints.
        phases: (name, begin_s, end_s) of each phase, in order: "shift_over_stance",
            "lift_step", "shift_back", or only "shift" when no step is needed.
        stance: The foot that stays put, "left" or "right" (the trial's stance side).
    """

    times_s: np.ndarray
    joints_rad: np.ndarray
    phases: tuple[tuple[str, float, float], ...]
    stance: str

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample [s]."""
        return float(self.times_s[-1])

    def phase_at(self, t_s: float) -> str:
        """Name of the phase running at ``t_s``; a boundary belongs to the later phase.

        Times before the start give the first phase, times after the end the last.
        """
        for name, _begin_s, end_s in self.phases:
            if t_s < end_s:
                return name
        return self.phases[-1][0]


@dataclass(frozen=True)
class _Segment:
    """One start-to-stop motion: a straight line in the outputs, with the stance sole held.

    Attributes:
        phase: Name of the phase the segment belongs to.
        description: What the segment does, for messages.
        outputs_begin: h_c where the segment starts (R^23).
        outputs_end: h_c where it ends (R^23).
    """

    phase: str
    description: str
    outputs_begin: np.ndarray
    outputs_end: np.ndarray

    def outputs_at(self, u: float) -> np.ndarray:
        """h_c at path parameter ``u`` in [0, 1]; the swing yaw takes the short way round."""
        change = self.outputs_end - self.outputs_begin
        change[YAW_SW_INDEX] = wrap_angle(change[YAW_SW_INDEX])
        return self.outputs_begin + u * change


def plan_start_transition(
    model: NaoModel,
    start_joints_rad: np.ndarray,
    target_joints_rad: np.ndarray,
    stance: str,
    speed_fraction: float = 0.3,
    rate_hz: float = 50.0,
    lift_height_m: float = 0.015,
) -> StartTransition:
    """Plan the move from a double-support stand to a start posture, no loaded sole sliding.

    Args:
        model: The nominal robot model (its pinocchio data is used).
        start_joints_rad: Where the robot stands, both soles on the floor (e.g. StandInit),
            JOINT_NAMES order [rad].
        target_joints_rad: The gait's start posture (e.g. from
            :func:`nao_lab.control.position_controller.start_posture`), both soles on the
            floor, JOINT_NAMES order [rad].
        stance: The foot that stays put, "left" or "right": the trial's first stance foot.
        speed_fraction: Every joint stays under this fraction of its speed limit, in (0, 1].
        rate_hz: Control rate the joint targets are sampled at [Hz].
        lift_height_m: How high the other foot lifts before it moves [m], at least 1 cm.

    Returns:
        The joint targets over time and the phases.

    Raises:
        ConfigError: An argument is out of range.
        NaoLabError: A posture along the way is out of reach, or the CoM would leave the
            stance sole while the other foot is up.
    """
    start_joints_rad, target_joints_rad = _checked_arguments(start_joints_rad, target_joints_rad, stance, speed_fraction, rate_hz, lift_height_m)
    ik = StanceIK(model, tolerance=1e-9, max_iterations=60)
    outputs_start = _outputs_of(ik, stance, start_joints_rad)
    outputs_target = _outputs_of(ik, stance, target_joints_rad)
    if _same_feet(model, stance, start_joints_rad, target_joints_rad):
        segments = [_Segment(SHIFT, "moving the torso in double support", outputs_start, outputs_target)]
    else:
        outputs_over_stance = _outputs_with_com_over_stance_sole(ik, stance, outputs_start, outputs_target, start_joints_rad, target_joints_rad)
        segments = _segments_with_step(stance, outputs_start, outputs_over_stance, outputs_target, lift_height_m)

    velocity_limit_rad_s = speed_fraction * model.velocity_limit_rad_s
    sample_period_s = 1.0 / rate_hz
    # first on a fixed grid in u, whose dq/du sets each segment's duration ...
    grid_u = [np.linspace(0.0, 1.0, PATH_GRID_POINTS)] * len(segments)
    grid_joints = _solve_segment_paths(ik, stance, segments, grid_u, start_joints_rad)
    grid_joints = _with_exact_ends(model, stance, grid_joints, grid_u, start_joints_rad, target_joints_rad)
    sample_intervals = [_segment_sample_intervals(joints, u, velocity_limit_rad_s, sample_period_s) for joints, u in zip(grid_joints, grid_u)]
    # ... then at the control rate, on the minimum-jerk time law
    sample_u = [_minimum_jerk(np.linspace(0.0, 1.0, intervals + 1)) for intervals in sample_intervals]
    sample_joints = _solve_segment_paths(ik, stance, segments, sample_u, start_joints_rad)
    sample_joints = _with_exact_ends(model, stance, sample_joints, sample_u, start_joints_rad, target_joints_rad)
    for segment, joints in zip(segments, sample_joints):
        if segment.phase == LIFT_STEP:
            _check_com_over_stance_sole(model, stance, joints)
    return _assembled(segments, sample_joints, sample_intervals, stance, sample_period_s)


# ---------------------------------------------------------------------- arguments
def _checked_arguments(
    start_joints_rad: np.ndarray,
    target_joints_rad: np.ndarray,
    stance: str,
    speed_fraction: float,
    rate_hz: float,
    lift_height_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The joint vectors as float arrays, once every argument is known to be in range."""
    if stance not in OTHER_SIDE:
        raise ConfigError(f"stance must be 'left' or 'right', got {stance!r}", field="stance")
    if not 0.0 < speed_fraction <= 1.0:
        raise ConfigError(f"speed_fraction must be in (0, 1], got {speed_fraction}", field="speed_fraction")
    if not rate_hz > 0.0:
        raise ConfigError(f"rate_hz must be positive, got {rate_hz}", field="rate_hz")
    if not lift_height_m >= MIN_LIFT_HEIGHT_M:
        raise ConfigError(
            f"lift_height_m must be at least {MIN_LIFT_HEIGHT_M} m for the foot to clear the floor, got {lift_height_m}",
            field="lift_height_m",
        )
    joints = []
    for name, value in (("start_joints_rad", start_joints_rad), ("target_joints_rad", target_joints_rad)):
        array = np.array(value, dtype=float)
        if array.shape != (len(JOINT_NAMES),) or not np.all(np.isfinite(array)):
            raise ConfigError(f"{name} must be {len(JOINT_NAMES)} finite joint angles, got shape {array.shape}", field=name)
        joints.append(array)
    return joints[0], joints[1]


# ---------------------------------------------------------------------- kinematics
def _outputs_of(ik: StanceIK, stance: str, joints_rad: np.ndarray) -> np.ndarray:
    """h_c of a posture with the stance sole at the planner's world origin."""
    q = ik.model.configuration_from_stance(stance, _TRANSFORM_STANCE_SOLE_TO_WORLD, joints_rad)
    return ik.outputs.values(q, stance)


def transform_swing_sole_to_stance_sole(model: NaoModel, stance: str, joints_rad: np.ndarray) -> np.ndarray:
    """4x4 pose of the other sole in the stance sole frame, by forward kinematics."""
    transform_stance_sole_to_torso = model.transform_sole_to_torso(stance, joints_rad)
    transform_swing_sole_to_torso = model.transform_sole_to_torso(OTHER_SIDE[stance], joints_rad)
    return np.linalg.solve(transform_stance_sole_to_torso, transform_swing_sole_to_torso)


def _pose_difference(transform_a: np.ndarray, transform_b: np.ndarray) -> tuple[float, float]:
    """(distance [m], rotation angle [rad]) between two 4x4 poses."""
    distance_m = float(np.linalg.norm(transform_a[:3, 3] - transform_b[:3, 3]))
    cosine = 0.5 * (np.trace(transform_a[:3, :3].T @ transform_b[:3, :3]) - 1.0)
    return distance_m, float(np.arccos(np.clip(cosine, -1.0, 1.0)))


def _same_feet(model: NaoModel, stance: str, start_joints_rad: np.ndarray, target_joints_rad: np.ndarray) -> bool:
    """Whether the target's soles already stand relative to each other as the start's do.

    The double-support move then takes up the difference, at most the tolerance.
    """
    distance_m, angle_rad = _pose_difference(
        transform_swing_sole_to_stance_sole(model, stance, start_joints_rad),
        transform_swing_sole_to_stance_sole(model, stance, target_joints_rad),
    )
    return distance_m <= SAME_FEET_POSITION_M and angle_rad <= SAME_FEET_ANGLE_RAD


def _solve(ik: StanceIK, stance: str, outputs: np.ndarray, warm_joints_rad: np.ndarray, what: str) -> np.ndarray:
    """Joint angles reaching ``outputs``; NaoLabError naming ``what`` when out of reach."""
    result = ik.solve(outputs, stance, _TRANSFORM_STANCE_SOLE_TO_WORLD, warm_joints_rad)
    if not result.converged:
        raise NaoLabError(
            f"start transition: the posture {what} is out of reach (IK residual {result.residual:.3g} after "
            f"{result.iterations} iterations); the target's feet may be too far apart for the torso to stand over "
            f"the {stance} foot, or outside the joint limits"
        )
    return result.joint_positions_rad


# ---------------------------------------------------------------------- the CoM over the stance sole
def _polygon_margin_m(point_xy: np.ndarray, polygon_xy: np.ndarray) -> float:
    """Distance of ``point_xy`` inside a convex polygon to its nearest edge line (< 0 outside) [m]."""
    edges = np.roll(polygon_xy, -1, axis=0) - polygon_xy
    offsets = point_xy - polygon_xy
    cross = edges[:, 0] * offsets[:, 1] - edges[:, 1] * offsets[:, 0]
    # the mirrored (right) outline runs clockwise: orient by the sign of the enclosed area
    orientation = np.sign(np.sum(polygon_xy[:, 0] * edges[:, 1] - polygon_xy[:, 1] * edges[:, 0]))
    return float(np.min(orientation * cross / np.linalg.norm(edges, axis=1)))


def _com_target_in_stance_sole(model: NaoModel, stance: str, com_target_posture_m: np.ndarray) -> np.ndarray:
    """Where the CoM goes over the stance sole (x, y) in the stance sole frame [m].

    The point on the way from where the target posture has its CoM to the middle of the
    sole (its bounding box's centre) that first lies ``COM_TARGET_MARGIN_M`` inside the
    outline: as much margin as asked for, and no more torso travel than that needs (the
    hip roll limits how far the torso can lean over one foot).
    """
    outline = model.sole_outline(stance)
    middle = 0.5 * (outline.min(axis=0) + outline.max(axis=0))
    start = np.asarray(com_target_posture_m[:2], dtype=float)
    if _polygon_margin_m(start, outline) >= COM_TARGET_MARGIN_M:
        return start
    # the margin is concave along a line in a convex polygon: bisect for where it reaches the target
    low, high = 0.0, 1.0
    for _ in range(40):
        mid = 0.5 * (low + high)
        if _polygon_margin_m(start + mid * (middle - start), outline) >= COM_TARGET_MARGIN_M:
            high = mid
        else:
            low = mid
    return start + high * (middle - start)


def _outputs_with_com_over_stance_sole(
    ik: StanceIK,
    stance: str,
    outputs_start: np.ndarray,
    outputs_target: np.ndarray,
    start_joints_rad: np.ndarray,
    target_joints_rad: np.ndarray,
) -> np.ndarray:
    """h_c of the first phase's end: both soles as at the start, the CoM over the stance sole.

    The torso takes the target's height and tilt and the upper body the target's joints, so
    that the lifted step happens in the posture the trial will start from; its position over
    the floor (x_b, y_b) is iterated until the CoM is over its target point. The CoM follows
    the torso at a gain a little under one (the legs move less), so the plain fixed-point
    update converges.
    """
    model = ik.model
    q_target = model.configuration_from_stance(stance, _TRANSFORM_STANCE_SOLE_TO_WORLD, target_joints_rad)
    com_target_m = _com_target_in_stance_sole(model, stance, model.center_of_mass(q_target))
    outputs = outputs_start.copy()
    outputs[_TORSO_HEIGHT_AND_TILT] = outputs_target[_TORSO_HEIGHT_AND_TILT]
    outputs[_UPPER_BODY_OUTPUTS] = outputs_target[_UPPER_BODY_OUTPUTS]
    # the first guess can be far from the start: reach it along the way, as the plan will
    first_guess = _Segment(SHIFT_OVER_STANCE, f"shifting the torso over the {stance} sole", outputs_start, outputs.copy())
    joints = _solve_path(ik, stance, first_guess, np.linspace(0.0, 1.0, 5), start_joints_rad)[-1]
    for _ in range(COM_MAX_ITERATIONS):
        joints = _solve(ik, stance, outputs, joints, f"with the CoM over the {stance} sole and both feet down")
        q = model.configuration_from_stance(stance, _TRANSFORM_STANCE_SOLE_TO_WORLD, joints)
        # the world is the stance sole frame: the CoM's world x, y are its place on the sole
        com_error_m = com_target_m - model.center_of_mass(q)[:2]
        if np.max(np.abs(com_error_m)) <= COM_TOLERANCE_M:
            return outputs
        outputs[[_X_B, _Y_B]] += com_error_m
    raise NaoLabError(
        f"start transition: the CoM could not be placed over the {stance} sole "
        f"(still {1e3 * float(np.max(np.abs(com_error_m))):.2f} mm off after {COM_MAX_ITERATIONS} iterations)"
    )


def _check_com_over_stance_sole(model: NaoModel, stance: str, joints_rad: np.ndarray) -> None:
    """NaoLabError unless the CoM stays ``MIN_COM_MARGIN_M`` inside the stance sole at every sample."""
    outline = model.sole_outline(stance)
    for joints in joints_rad:
        q = model.configuration_from_stance(stance, _TRANSFORM_STANCE_SOLE_TO_WORLD, joints)
        margin_m = _polygon_margin_m(model.center_of_mass(q)[:2], outline)
        if margin_m < MIN_COM_MARGIN_M:
            raise NaoLabError(
                f"start transition: with the other foot up the CoM comes {1e3 * margin_m:.1f} mm inside the {stance} "
                f"sole's outline, less than the {1e3 * MIN_COM_MARGIN_M:.0f} mm required; the step is too long or "
                "the swing leg too heavy for the torso to stay put"
            )


# ---------------------------------------------------------------------- segments
def _segments_with_step(
    stance: str,
    outputs_start: np.ndarray,
    outputs_over_stance: np.ndarray,
    outputs_target: np.ndarray,
    lift_height_m: float,
) -> list[_Segment]:
    """Shift over the stance sole; lift, carry and lower the other foot; shift back.

    The lifted step is three start-to-stop motions so that the foot goes straight up and
    straight down: only the carry moves it over the floor, and only once it is clear.
    """
    foot_up_at_start = outputs_over_stance.copy()
    foot_up_at_start[_Z_SW] += lift_height_m
    foot_down_at_target = outputs_over_stance.copy()
    foot_down_at_target[_SWING_SOLE_OUTPUTS] = outputs_target[_SWING_SOLE_OUTPUTS]
    foot_up_at_target = foot_down_at_target.copy()
    foot_up_at_target[_Z_SW] += lift_height_m
    foot = f"the {OTHER_SIDE[stance]} foot"
    return [
        _Segment(SHIFT_OVER_STANCE, f"shifting the torso over the {stance} sole", outputs_start, outputs_over_stance),
        _Segment(LIFT_STEP, f"lifting {foot}", outputs_over_stance, foot_up_at_start),
        _Segment(LIFT_STEP, f"carrying {foot} to its place", foot_up_at_start, foot_up_at_target),
        _Segment(LIFT_STEP, f"putting {foot} down", foot_up_at_target, foot_down_at_target),
        _Segment(SHIFT_BACK, "shifting the torso back to the target posture", foot_down_at_target, outputs_target),
    ]


def _solve_path(ik: StanceIK, stance: str, segment: _Segment, u_values: np.ndarray, warm_joints_rad: np.ndarray) -> np.ndarray:
    """Joint angles (len(u_values), 24) along a segment, each IK warm-started from the last."""
    joints = np.empty((len(u_values), len(JOINT_NAMES)))
    for i, u in enumerate(u_values):
        what = f"{u:.0%} of the way through {segment.description} (phase {segment.phase})"
        joints[i] = _solve(ik, stance, segment.outputs_at(u), warm_joints_rad, what)
        warm_joints_rad = joints[i]
    return joints


def _solve_segment_paths(
    ik: StanceIK, stance: str, segments: list[_Segment], u_per_segment: list[np.ndarray], start_joints_rad: np.ndarray
) -> list[np.ndarray]:
    """Every segment's joints at its path parameters, chained from the start joints."""
    paths, warm_joints = [], start_joints_rad
    for segment, u_values in zip(segments, u_per_segment):
        paths.append(_solve_path(ik, stance, segment, u_values, warm_joints))
        warm_joints = paths[-1][-1]
    return paths


# ---------------------------------------------------------------------- exact ends
def _snap_offset_rad(model: NaoModel, stance: str, given_joints_rad: np.ndarray, path_end_rad: np.ndarray) -> np.ndarray:
    """The joint offset from a path end to the given joints; NaoLabError if it would move a sole.

    The IK's ends differ from the given joints by its tolerance, by its margin inside the
    joint limits, and by the hip coupling it enforces; none of that may move a sole.
    """
    distance_m, angle_rad = _pose_difference(
        transform_swing_sole_to_stance_sole(model, stance, given_joints_rad),
        transform_swing_sole_to_stance_sole(model, stance, path_end_rad),
    )
    if distance_m > SOLE_SNAP_TOLERANCE_M or angle_rad > SOLE_SNAP_TOLERANCE_RAD:
        raise NaoLabError(
            f"start transition: the IK's posture and the given joints differ by {1e3 * distance_m:.2f} mm / "
            f"{angle_rad:.2g} rad at the soles (allowed {1e3 * SOLE_SNAP_TOLERANCE_M:.1f} mm / "
            f"{SOLE_SNAP_TOLERANCE_RAD:g} rad); are the joints within their limits, the hip yaw-pitch joints equal?"
        )
    return given_joints_rad - path_end_rad


def _with_exact_ends(
    model: NaoModel,
    stance: str,
    joints_per_segment: list[np.ndarray],
    u_per_segment: list[np.ndarray],
    start_joints_rad: np.ndarray,
    target_joints_rad: np.ndarray,
) -> list[np.ndarray]:
    """The segments' joints with the path starting exactly on the start and ending exactly on the target joints.

    The start's offset fades out linearly in u along the first segment, the target's fades
    in along the last (one segment carries both when there is no step).
    """
    start_offset_rad = _snap_offset_rad(model, stance, start_joints_rad, joints_per_segment[0][0])
    target_offset_rad = _snap_offset_rad(model, stance, target_joints_rad, joints_per_segment[-1][-1])
    joints_per_segment = list(joints_per_segment)
    u_first, u_last = u_per_segment[0][:, None], u_per_segment[-1][:, None]
    joints_per_segment[0] = joints_per_segment[0] + (1.0 - u_first) * start_offset_rad
    joints_per_segment[-1] = joints_per_segment[-1] + u_last * target_offset_rad
    return joints_per_segment


# ---------------------------------------------------------------------- timing
def _minimum_jerk(tau: np.ndarray) -> np.ndarray:
    """u(τ) = 10τ³ - 15τ⁴ + 6τ⁵: zero speed and acceleration at both ends."""
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def _segment_sample_intervals(joints_on_path: np.ndarray, path_u: np.ndarray, velocity_limit_rad_s: np.ndarray, sample_period_s: float) -> int:
    """The segment's duration in sample periods: the shortest keeping every joint under its speed limit.

    Joint speed = dq/du du/dt, and the minimum-jerk law peaks at du/dt = 1.875 / T, so
    T = 1.875 max_j(max |dq_j/du| / limit_j), stretched by the grid's safety factor.
    """
    dq_du = np.abs(np.diff(joints_on_path, axis=0)) / np.diff(path_u)[:, None]
    duration_s = DURATION_SAFETY_FACTOR * MINIMUM_JERK_PEAK_RATE * float(np.max(dq_du / velocity_limit_rad_s))
    duration_s = max(duration_s, MIN_SEGMENT_DURATION_S)
    # a whole number of periods up to rounding (0.3 s / 0.02 s = 15.000000000000002) gains no sample
    return math.ceil(duration_s / sample_period_s - 1e-9)


def _assembled(
    segments: list[_Segment],
    joints_per_segment: list[np.ndarray],
    sample_intervals: list[int],
    stance: str,
    sample_period_s: float,
) -> StartTransition:
    """The segments' samples end to end (each boundary once) and the phases they make up."""
    joints = np.concatenate([joints_per_segment[0]] + [j[1:] for j in joints_per_segment[1:]])
    times_s = np.arange(len(joints)) * sample_period_s
    # phase boundaries are sample times, computed as such so that they compare equal
    boundaries = np.concatenate([[0], np.cumsum(sample_intervals)]) * sample_period_s
    phases: list[tuple[str, float, float]] = []
    for segment, begin_s, end_s in zip(segments, boundaries[:-1], boundaries[1:]):
        if phases and phases[-1][0] == segment.phase:
            phases[-1] = (segment.phase, phases[-1][1], float(end_s))
        else:
            phases.append((segment.phase, float(begin_s), float(end_s)))
    return StartTransition(times_s=times_s, joints_rad=joints, phases=tuple(phases), stance=stance)
