"""The IK-adapted position controller of the paper's Section IV.C.

NAO takes joint positions, not torques, so the paper's Eq. (15) cannot run on it. Each tick
instead:

1. θ = x_b(t) - x_st from the base estimate;
2. s = (θ - θ_start) / (θ_end - θ_start);
3. h_d(t, θ) = [x_d(t); f(s)];
4. IK: h_c(q_d) = h_d with the stance sole at its estimated pose and the hip coupling;
5. q_d clamped to the joint limits and speeds;
6. q_d is sent (by the caller).

Until |x_b - x_d| first falls inside ``startup_band_m`` the start-up substitution
θ_d = x_d(t) - x_st applies, which avoids a violent first step under a large initial error.
The open-loop baseline always uses θ_d and the planned footholds: what a lab has without
global feedback.

A step ends when the swing sole lands: s near 1 and its height, by the kinematics from the
stance sole, at the floor, after it has been lifted (above ``lift_height_m``) in this step.
Without that last condition a shove that throws θ forward, or a stance foot that slides,
ends a step whose swing foot never left the floor, and the next one at once: a cascade of
steps a few ticks long, seen on the physics NAO after a 0.5 N s push. The stance foot and x_st switch at that moment. The new swing
foot lifts off from wherever it actually is: its forward, lateral and yaw targets start
from its real pose and blend into f(s) by ``swing_blend_phase``, instead of dragging the
foot along the floor to f(0).

The phase restarts at each landing. On the physics NAO the swing foot lands short of f(1)
(it touches down early and stops on the floor), so θ = x_b - x_st of the new step starts
past θ_start, at s = 0.15-0.3: every output of f(s) jumped at the switch, the lateral sway by
1.5-3 cm toward the new stance foot, at the moment the weight moves onto it. A sideways shove
at that moment tipped the robot over its stance sole, and the next short step jumped further
(11 of 20 such pushes fell or stopped). With ``restart_phase`` the new step's phase runs from
θ at the landing, θ_0, to the same θ_end: s = (θ - θ_0) / (θ_end - θ_0) starts at 0 and the
step still ends with the base θ_end ahead of the stance foot. A step that lands long keeps
θ_0 = θ_start (its s waits at 0 until θ reaches θ_start, as in the paper). The IK holds the
stance sole flat, as the camera sees it; a landing is judged from the estimate's stance sole,
tipped by the tilt the inertial unit sees when the estimator is given a dead band.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nao_lab.control.desired import desired_outputs
from nao_lab.control.ik import StanceIK, bent_knee_joints
from nao_lab.gait.gait import Gait
from nao_lab.gait.trajectory import XdProfile
from nao_lab.math.rotations import planar_pose, planar_transform, wrap_angle
from nao_lab.model.joints import OTHER_SIDE
from nao_lab.model.limits import TargetGuard
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.output_names import OUTPUT_NAMES

#: The phase's x_b may move at least this fast, whatever x_d(t)'s speed [m/s].
_MIN_PHASE_SPEED_M_S = 0.01
#: A restarted phase starts at most this fraction of a step past θ_start: a step shorter than
#: half a step is a stumble, whose next step must not be squeezed into what is left.
_MAX_RESTART_FRACTION = 0.5
_SWING_BLEND_OUTPUTS = np.array([OUTPUT_NAMES.index(n) for n in ("x_sw", "y_sw", "yaw_sw")])


@dataclass(frozen=True)
class ControllerConfig:
    """Settings of the IK-adapted controller.

    Attributes:
        rate_hz: Control rate [Hz] (ALMotion runs at 50 Hz).
        open_loop: Run the open-loop baseline (θ_d and planned footholds, no feedback).
        startup_band_m: |x_b - x_d| under which feedback θ replaces θ_d [m].
        switch_min_phase: Smallest s at which a landing ends the step.
        contact_height_m: Swing sole height (by kinematics) that counts as landed [m].
        loaded_contact_height_m: With foot pressure sensors, a swing foot they report loaded
            lands when its kinematic height is below this [m]: a bound against a false
            reading while the foot is plainly in the air.
        lift_height_m: Swing sole height (by kinematics) it must have risen above in a step
            before a landing can end it [m].
        theta_rate_factor: The x_b that θ is made of moves at most this many times x_d(t)'s
            speed per tick (None: as estimated). A shove throws the base forward faster than
            a walk moves it, and θ with it: s jumped by 0.4 in one tick after a 0.5 N s push
            on the physics NAO, and the swing foot and the lateral sway jumped to mid-step.
        swing_blend_phase: Phase by which the lift-off offset of the swing foot is gone.
        ik_tolerance: IK output tolerance [m or rad].
        ik_max_iterations: IK iterations per tick.
        ik_failure_residual: A residual above this marks the IK failed: the last good target
            is held [m or rad].
        servo_lead_s: Look-ahead of the command [s]. NAO's joint servos lag their targets;
            aiming at h_d(t + lead, θ + x_d'(t) lead) cancels a first-order lag of this time
            constant. 0 sends h_d(t, θ) as the paper does.
        restart_phase: After a landing, the new step's phase starts at 0 from θ at the
            landing, s = (θ - θ_0) / (θ_end - θ_0), where a step that landed short would
            start it past 0 (False: the paper's s = (θ - θ_start) / (θ_end - θ_start)).
    """

    rate_hz: float = 50.0
    open_loop: bool = False
    startup_band_m: float = 0.005
    switch_min_phase: float = 0.9
    contact_height_m: float = 0.002
    loaded_contact_height_m: float = 0.010
    lift_height_m: float = 0.005
    theta_rate_factor: float | None = 3.0
    swing_blend_phase: float = 0.4
    ik_tolerance: float = 1e-6
    ik_max_iterations: int = 30
    ik_failure_residual: float = 1e-3
    servo_lead_s: float = 0.03
    restart_phase: bool = True


@dataclass
class StepState:
    """Where the walk is: stance foot, its planned and estimated poses, step count."""

    stance: str
    step_index: int
    planned_stance_pose: np.ndarray
    swing_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    swing_lifted: bool = False
    theta_origin_m: float | None = None


@dataclass(frozen=True)
class ControlOutput:
    """One tick of the controller.

    Attributes:
        t_s: Time since the trial start [s].
        joint_targets_rad: q_d, clamped and finite, JOINT_NAMES order.
        h_desired: h_d(t, θ) in R^23 (with the lift-off blend).
        h_actual: h_c of the measured state (estimated stance pose, measured joints).
        theta_m: The θ used (feedback or θ_d).
        s: Normalised phase.
        stance: Stance side after this tick.
        step_index: Steps completed.
        switched: Whether a step ended this tick.
        startup: Whether the start-up substitution θ_d was used.
        theta_source: "feedback", "startup", "open_loop" or "fallback".
        ik_converged: IK met its tolerance.
        ik_iterations: IK iterations.
        ik_residual: IK residual [m or rad].
        ik_failed: The IK failed and the last good target was held.
        clamped: Joints whose target hit a limit.
        transform_stance_sole_to_world: Stance sole pose the IK held (4x4).
        landing_refused: The kinematics put the swing foot down at the step's end, but the
            pressure sensors say the step moved no weight (``weight_moved``: the foot never
            gave up its weight, or bears none now): no landing.
    """

    t_s: float
    joint_targets_rad: np.ndarray
    h_desired: np.ndarray
    h_actual: np.ndarray
    theta_m: float
    s: float
    stance: str
    step_index: int
    switched: bool
    startup: bool
    theta_source: str
    ik_converged: bool
    ik_iterations: int
    ik_residual: float
    ik_failed: bool
    clamped: tuple[str, ...]
    transform_stance_sole_to_world: np.ndarray
    landing_refused: bool = False


class PositionController:
    """The IK-adapted position controller.

    Args:
        model: Robot model (the controller uses its own pinocchio data).
        gait: The gait.
        xd: Desired trajectory x_d(t).
        config: Settings.
        stance: Initial stance side.
        initial_stance_pose: Initial stance sole pose (4x4), the planned first foothold.
        initial_joints_rad: Joint angles at the start (warm start and rate-limit reference).
    """

    def __init__(
        self,
        model: NaoModel,
        gait: Gait,
        xd: XdProfile,
        config: ControllerConfig,
        stance: str,
        initial_stance_pose: np.ndarray,
        initial_joints_rad: np.ndarray,
    ):
        self.model = model
        self.gait = gait
        self.xd = xd
        self.config = config
        self.ik = StanceIK(model, tolerance=config.ik_tolerance, max_iterations=config.ik_max_iterations)
        self.state = StepState(stance, 0, np.array(initial_stance_pose, dtype=float))
        self._startup = not config.open_loop
        #: The posture the controller starts from (the robot must stand in it at the start).
        self.initial_joints_rad = np.array(initial_joints_rad, dtype=float)
        self._last_targets = self.initial_joints_rad.copy()
        self._guard = TargetGuard(model.joint_names, model.lower_rad, model.upper_rad, model.velocity_limit_rad_s)
        self._guard.reset(self._last_targets)
        self._dt_s = 1.0 / config.rate_hz
        self._phase_x_m: float | None = None  # the x_b of the last tick's θ

    @property
    def stance(self) -> str:
        """Stance side of the current step."""
        return self.state.stance

    def step(
        self,
        t_s: float,
        joint_positions_rad: np.ndarray,
        transform_stance_sole_to_world: np.ndarray,
        base_x_m: float | None,
        swing_loaded: bool | None = None,
        tipped_stance_pose: np.ndarray | None = None,
        weight_moved: bool | None = None,
    ) -> ControlOutput:
        """One control tick.

        Args:
            t_s: Time since the trial start [s].
            joint_positions_rad: Measured joint angles, JOINT_NAMES order.
            transform_stance_sole_to_world: Estimated stance sole pose (ignored in open loop,
                which uses the planned footholds).
            base_x_m: Estimated x_b [m]; None when no estimate is available (θ_d is used).
            swing_loaded: Whether the swing foot's pressure sensors report it bearing weight;
                None without them: the kinematic height alone then decides the landing.
            tipped_stance_pose: The estimated stance sole pose, tipped over its edge (4x4; the
                estimate's ``transform_tipped_sole_to_world``); None: not known, the sole is
                taken flat. The IK holds the flat sole; the landing is judged from the
                tipped one.
            weight_moved: Whether the pressure sensors saw the swing foot bear no weight in
                the step and bearing weight now (:mod:`nao_lab.estimation.weight_shift`);
                False refuses the kinematics' landing; None, without sensors: the landing as
                the kinematics judge it.
        """
        config, gait, state = self.config, self.gait, self.state
        stance_pose = state.planned_stance_pose if config.open_loop else np.asarray(transform_stance_sole_to_world)
        x_d = self.xd.position(t_s)
        if self._startup and base_x_m is not None and abs(base_x_m - x_d) <= config.startup_band_m:
            self._startup = False
        base_x_m = self._phase_base_x(t_s, base_x_m)
        theta, source = self._theta(t_s, stance_pose, base_x_m)
        s = gait.phase(self._gait_theta(theta))

        # landing: s near 1 and the swing sole at the floor, by kinematics from the stance sole
        # (or, with foot pressure sensors, loaded and near the floor by kinematics)
        switched = False
        swing = OTHER_SIDE[state.stance]
        sole_in_torso = self.model.transform_sole_to_torso(state.stance, joint_positions_rad)
        swing_in_torso = self.model.transform_sole_to_torso(swing, joint_positions_rad)
        tipped = stance_pose if tipped_stance_pose is None or config.open_loop else np.asarray(tipped_stance_pose)
        swing_pose = tipped @ np.linalg.inv(sole_in_torso) @ swing_in_torso
        if swing_loaded is None:
            landed = swing_pose[2, 3] <= config.contact_height_m
        else:
            landed = swing_loaded and swing_pose[2, 3] <= config.loaded_contact_height_m
        state.swing_lifted = state.swing_lifted or swing_pose[2, 3] > config.lift_height_m
        kinematic_landing = s >= config.switch_min_phase and landed and state.swing_lifted
        # a foot that never gave up its weight did not step, wherever the kinematics put it
        landing_refused = kinematic_landing and weight_moved is False
        if kinematic_landing and not landing_refused:
            switched = True
            old_stance_pose = stance_pose
            self._switch(swing, swing_pose)
            stance_pose = self.state.planned_stance_pose if config.open_loop else planar_transform(*planar_pose(swing_pose))
            theta, source = self._theta(t_s, stance_pose, base_x_m)
            if config.restart_phase and not config.open_loop:
                self.state.theta_origin_m = min(max(theta, gait.theta_start_m), gait.theta_start_m + _MAX_RESTART_FRACTION * gait.step_length_m)
            s = gait.phase(self._gait_theta(theta))
            self._capture_swing_offset(t_s, theta, stance_pose, old_stance_pose)

        self._phase_x_m = theta + float(stance_pose[0, 3])
        h_desired, _ = desired_outputs(gait, self.xd, self.state.stance, t_s, self._gait_theta(theta))
        h_desired[_SWING_BLEND_OUTPUTS] += self._blend_weight(s) * self.state.swing_offset

        # the command aims one servo lag ahead, along the nominal progress of θ
        lead = config.servo_lead_s
        t_command, theta_command = t_s + lead, theta + self.xd.velocity(t_s) * lead
        h_command, s_command = desired_outputs(gait, self.xd, self.state.stance, t_command, self._gait_theta(theta_command))
        h_command[_SWING_BLEND_OUTPUTS] += self._blend_weight(s_command) * self.state.swing_offset

        result = self.ik.solve(h_command, self.state.stance, stance_pose, self._last_targets)
        ik_failed = (not result.converged) and result.residual > config.ik_failure_residual
        targets = self._last_targets if ik_failed else result.joint_positions_rad
        safe = self._guard(targets, self._dt_s)
        self._last_targets = safe.positions_rad

        q_measured = self.model.configuration_from_stance(self.state.stance, stance_pose, joint_positions_rad)
        h_actual = self.ik.outputs.values(q_measured, self.state.stance)
        return ControlOutput(
            t_s=t_s,
            joint_targets_rad=safe.positions_rad.copy(),
            h_desired=h_desired,
            h_actual=h_actual,
            theta_m=theta,
            s=s,
            stance=self.state.stance,
            step_index=self.state.step_index,
            switched=switched,
            startup=source == "startup",
            theta_source=source,
            ik_converged=result.converged,
            ik_iterations=result.iterations,
            ik_residual=result.residual,
            ik_failed=ik_failed,
            clamped=safe.clamped,
            transform_stance_sole_to_world=stance_pose,
            landing_refused=landing_refused,
        )

    # ------------------------------------------------------------------ internals
    def _phase_base_x(self, t_s: float, base_x_m: float | None) -> float | None:
        """x_b as the phase sees it: the estimate, moving at most ``theta_rate_factor`` times
        the speed of x_d(t) from the x_b of the last tick's θ (x_d(t) itself while θ_d is
        used)."""
        factor = self.config.theta_rate_factor
        if base_x_m is None or factor is None or self._phase_x_m is None:
            return base_x_m
        step_m = factor * max(abs(self.xd.velocity(t_s)), _MIN_PHASE_SPEED_M_S) * self._dt_s
        return min(max(base_x_m, self._phase_x_m - step_m), self._phase_x_m + step_m)

    def _gait_theta(self, theta: float) -> float:
        """θ as the gait sees it: the step's θ range from its origin onto [θ_start, θ_end]."""
        gait, origin = self.gait, self.state.theta_origin_m
        if origin is None:
            return theta
        return gait.theta_start_m + (theta - origin) * gait.step_length_m / (gait.theta_end_m - origin)

    def _theta(self, t_s: float, stance_pose: np.ndarray, base_x_m: float | None) -> tuple[float, str]:
        x_st = float(stance_pose[0, 3])
        theta_d = self.xd.position(t_s) - x_st
        if self.config.open_loop:
            return theta_d, "open_loop"
        if base_x_m is None:
            return theta_d, "fallback"
        if self._startup:
            return theta_d, "startup"
        return base_x_m - x_st, "feedback"

    def _switch(self, new_stance: str, measured_landing_pose: np.ndarray) -> None:
        state = self.state
        planned = state.planned_stance_pose.copy()
        planned[0, 3] += self.gait.step_length_m
        planned[1, 3] = self.gait.nominal_foot_y_m(new_stance)
        planned[:3, :3] = np.eye(3)
        self.state = StepState(new_stance, state.step_index + 1, planned)

    def _capture_swing_offset(self, t_s: float, theta: float, stance_pose: np.ndarray, old_stance_pose: np.ndarray) -> None:
        """Offset of the lifting foot's real pose from f at the new step's start."""
        h_start, _ = desired_outputs(self.gait, self.xd, self.state.stance, t_s, self._gait_theta(theta))
        x, y, yaw = planar_pose(old_stance_pose)
        actual = np.array([x - stance_pose[0, 3], y, yaw])
        offset = actual - h_start[_SWING_BLEND_OUTPUTS]
        offset[2] = wrap_angle(offset[2])
        self.state.swing_offset = offset

    def _blend_weight(self, s: float) -> float:
        """1 at lift-off, 0 from ``swing_blend_phase`` on, smooth (C1) in between."""
        if self.config.swing_blend_phase <= 0.0:
            return 0.0
        r = min(max(s / self.config.swing_blend_phase, 0.0), 1.0)
        return 1.0 - r * r * (3.0 - 2.0 * r)


def start_posture(model: NaoModel, gait: Gait, xd: XdProfile, initial_error_m: float, stance: str = "left") -> tuple[np.ndarray, np.ndarray]:
    """Where a trial starts: the gait's start-of-step posture with x_b(0) = x_d(0) + error.

    The stance sole sits at x_st = x_b(0) - θ_start on its nominal lateral line, the swing
    sole one step behind.

    Returns:
        (joint angles in JOINT_NAMES order, 4x4 pose of the stance sole).
    """
    x_base = xd.position(0.0) + initial_error_m
    stance_pose = planar_transform(x_base - gait.theta_start_m, gait.nominal_foot_y_m(stance), 0.0)
    h_desired, _ = desired_outputs(gait, xd, stance, 0.0, gait.theta_start_m)
    h_desired[0] = x_base
    ik = StanceIK(model, tolerance=1e-9, max_iterations=60)
    result = ik.solve(h_desired, stance, stance_pose, bent_knee_joints(model))
    return result.joint_positions_rad, stance_pose
