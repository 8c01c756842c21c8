"""A kinematic NAO: joints follow their targets through first-order servos, the stance sole
rests on the floor, and the support switches when the swing sole reaches the floor.

It is a product feature (rehearse a trial without a robot) and the robot of the tests. A
simulated plant must not be the controller's own model, so by default the mock departs from
the nominal NAO the way a real one departs from its datasheet, every draw seeded:

- its link lengths are the table's within +-2 % (:func:`nao_lab.model.params.perturbed_params`):
  the mock walks on its own :class:`NaoModel`, the controller keeps the nominal one;
- each encoder reads its joint with a fixed offset plus white noise; the servos close on the
  encoders, so a joint settles at its target minus its offset;
- each joint's servo has its own first-order time constant (20-50 ms);
- each step falls short by a fraction drawn per step (15 % +- 5 %): the stance foot slides
  back, during the stance, by that fraction of the torso's forward motion over it;
- a foot lands as it comes down, a little tilted (the servos lag unequally): over its first
  moments on the floor it settles flat, the body turning with it, and slips a little (x, y,
  yaw). Nothing jumps at a landing.

``ideal=True`` gives the idealised robot: the nominal model, one servo time constant, exact
encoders apart from noise, and the whole shortfall as one jump of the landing foot.

Walking, one sole is pinned to the floor at a time (the stance), and a landing foot takes the
load at once (a walking gait's double support is an instant: the old stance foot lifts
straight away). Standing on both feet is another matter: once both soles rest on the floor
longer than a landing's touchdown (or from the start, in StandInit), or when a foot is set
down while the centre of mass stays over the other, the floor holds both where they are.
Neither slides, whatever the joints do within the leg's compliance (a sole held until, by the
joints, it would be off the floor by more than the lift height); the torso stands between
the poses each sole implies, weighted by the weight each bears (where the centre of mass lies
between the soles); the stance is the sole bearing clearly more. A foot that then lifts swings
off; the other bears the robot where it stood. So a robot that shifts its weight over one foot
and lifts the other never drags a loaded foot along the floor.

The mock reads its body sensors with its joints: the torso's roll and pitch in the world (an
inertial unit's AngleX, AngleY) and the weight on each foot (the FSR totals).
:meth:`KinematicMockRobot.tip_over` makes it topple, for tests of what watches for falls.

The mock publishes its true world state, which the controller never reads. It imports
nothing from the controller: the posture its ``stand()`` goes to comes from a stand planner
injected by whoever builds it (see :mod:`nao_lab.trial.mock_robot`).

Time: the mock integrates lazily up to its clock's ``now_ns()`` whenever it is read or
commanded, in substeps, so it works with a simulated clock (simulations, tests) and a
monotonic one (live rehearsal, the NAOqi emulator) alike.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nao_lab.clock import Clock
from nao_lab.errors import NaoLabError, UnknownJointError
from nao_lab.math.rotations import planar_pose, planar_transform, rigid_inverse, rpy_from_matrix
from nao_lab.model.joints import HIP_COUPLING, OTHER_SIDE, joint_index
from nao_lab.model.limits import TargetGuard
from nao_lab.model.nao_model import SOLE_FRAMES, NaoModel, se3_from_matrix
from nao_lab.model.params import RobotParams, perturbed_params
from nao_lab.model.pin import pin
from nao_lab.robot.mock_disturbances import MockDisturbances
from nao_lab.robot.robot import Capabilities, JointState, Robot, RobotEvent, RobotInfo
from nao_lab.robot.topple import Topple
from nao_lab.world import WorldState

#: A stand posture of a given body: (stance side, 4x4 stance sole pose in the world, true
#: joint angles in JOINT_NAMES order [rad]) -> true joint angles of a double-support stand
#: [rad], or None when that stand is out of reach.
StandPosture = Callable[[str, np.ndarray, np.ndarray], np.ndarray | None]
#: Makes the stand posture function of a body from that body's model.
StandPlanner = Callable[[NaoModel], StandPosture]


@dataclass(frozen=True)
class Landing:
    """A support switch: the ``side`` sole landed and now bears the robot.

    Attributes:
        stamp_ns: When it landed [ns].
        side: The foot that landed.
        x_m, y_m, yaw_rad: Its true pose on the floor at touchdown (the ideal robot's:
            after its shortfall and slip; otherwise those come during the stance).
        shortfall: Fraction of the torso's forward motion over this foot that the foot
            slides back during this stance [-] (0 for the ideal robot, whose shortfall is
            in the landing pose).
    """

    stamp_ns: int
    side: str
    x_m: float
    y_m: float
    yaw_rad: float
    shortfall: float = 0.0


class KinematicMockRobot(Robot):
    """The kinematic mock NAO (also a WorldStateProvider).

    Args:
        params: The nominal parameter table. The mock builds its own model from it: the
            table itself when ``disturbances.ideal``, else a perturbed copy.
        clock: The run's clock.
        initial_joints_rad: The posture the robot was last commanded to, JOINT_NAMES order
            [rad]: its encoders read it; the true angles are off by the encoder offsets.
        stance: Initial stance side.
        transform_stance_sole_to_world: Initial pose of the stance sole (on the floor).
        disturbances: The departures from the nominal NAO and the seeded disturbances.
        stand_planner: Makes the stand posture of the mock's own body (see
            :data:`StandPlanner`); without one, ``stand()`` holds the robot still.
        substep_s: Integration substep [s].
        contact_height_m: A descending swing sole this close to the floor lands; a sole this
            close to it rests on it (double support) [m].
        lift_height_m: A swing sole must rise this high before it can land again; a sole held
            on the floor is released when, by the joints, it would be this far off it [m].
        double_support: Both soles start on the floor, held there: the robot leans on the
            other sole (a roll about the stance sole's x axis) until it touches, as a robot
            as built, whose legs differ in length, stands in StandInit. Otherwise the robot
            stands on the stance sole only (on the other if the stance leg is the shorter one)
            until its first landing.
        support_switch_share: Standing on both feet, the other sole becomes the stance once
            it bears more than this share of the weight [-] (a hysteresis above one half).
        set_down_share: A foot that comes down bearing less than this share of the weight
            (the centre of mass stays over the other foot) is set down and held, not a
            landing that takes the load [-].

    Attributes:
        model: The mock's own (true) model.
        encoder_offsets_rad: Fixed offset of each encoder, reading minus truth [rad].
        servo_time_constants_s: Each joint's servo time constant [s].
        landings: Every landing so far (a support switch by a landing foot; a foot set down
            is none).
        mass_kg: The robot's mass [kg] (the sum of its links'), what the soles bear.
    """

    # its FSR totals are a model of the weight's share, no contact: landings by the kinematics
    capabilities = Capabilities(foot_contact=False, inertial_unit=True)

    def __init__(
        self,
        params: RobotParams,
        clock: Clock,
        initial_joints_rad: np.ndarray,
        stance: str,
        transform_stance_sole_to_world: np.ndarray,
        disturbances: MockDisturbances | None = None,
        stand_planner: StandPlanner | None = None,
        substep_s: float = 0.002,
        contact_height_m: float = 0.001,
        lift_height_m: float = 0.005,
        double_support: bool = False,
        support_switch_share: float = 0.6,
        set_down_share: float = 0.25,
    ):
        if not 0.5 <= support_switch_share < 1.0:
            raise NaoLabError(f"support_switch_share must be in [0.5, 1), got {support_switch_share}")
        if not 0.0 <= set_down_share < 0.5:
            raise NaoLabError(f"set_down_share must be in [0, 0.5), got {set_down_share}")
        self.clock = clock
        self.disturbances = d = disturbances or MockDisturbances()
        self.substep_s = substep_s
        self.contact_height_m = contact_height_m
        self.lift_height_m = lift_height_m
        self.support_switch_share = support_switch_share
        self.set_down_share = set_down_share
        self._rng = np.random.default_rng(d.seed)
        left, right = self._coupling = tuple(joint_index(n) for n in HIP_COUPLING)
        n_joints = len(initial_joints_rad)
        if d.ideal:
            self.model = NaoModel(params)
            self.encoder_offsets_rad = np.zeros(n_joints)
            self.servo_time_constants_s = np.full(n_joints, d.servo_time_constant_s)
        else:
            # the body is drawn first, so one seed is one robot whatever it is asked later
            self.model = NaoModel(perturbed_params(params, self._rng, d.link_scale_range))
            self.encoder_offsets_rad = self._rng.normal(0.0, d.encoder_offset_sigma_rad, n_joints)
            self.servo_time_constants_s = self._rng.uniform(*d.servo_time_constant_range_s, n_joints)
        # the two hip yaw-pitch joints are one motor with one encoder
        self.encoder_offsets_rad[right] = self.encoder_offsets_rad[left]
        self.servo_time_constants_s[right] = self.servo_time_constants_s[left]
        self._guard = TargetGuard(self.model.joint_names, self.model.lower_rad, self.model.upper_rad)
        self._targets = self._guard(np.array(initial_joints_rad, dtype=float)).positions_rad
        self._joints = self._targets - self.encoder_offsets_rad  # the servos had settled
        self._stance = stance
        # the stance sole's pose is where it rests flat on the floor composed with what is
        # left of its tilt at touchdown (identity once settled)
        self._stance_floor_pose = planar_transform(*planar_pose(transform_stance_sole_to_world))
        self._stance_tilt = np.eye(4)
        self._touchdown_tilt = pin.Motion.Zero()  # the tilt at touchdown, as a twist
        self._touchdown_slip = np.zeros(3)  # x, y, yaw still to slip [m, m, rad]
        self._touchdown_left_s = 0.0
        self._touchdown_s = max(d.touchdown_s, substep_s)  # 0: all in the first substep
        # toppling (tip_over): a rotation of the whole robot about an edge of the stance sole
        self._topple = Topple()
        self._servo_step_cache: tuple[float, np.ndarray, np.ndarray] | None = None
        # standing on both feet: the other sole's pose, held on the floor (None: it swings, or
        # merely touches the floor while walking)
        self._held_pose: np.ndarray | None = None
        self._stance_shortfall = self._draw_shortfall()
        _, transform_swing_sole_to_world = self._sole_transforms()
        if double_support:
            self._stance_tilt = self._lean_onto_other_sole(transform_swing_sole_to_world)
            self._held_pose = self._sole_transforms()[1]
        elif transform_swing_sole_to_world[2, 3] < 0.0 and not d.ideal:
            # legs not quite as long as the table says: the robot stands on the longer one
            self._stance = OTHER_SIDE[stance]
            self._stance_floor_pose = planar_transform(*planar_pose(transform_swing_sole_to_world))
        self._torso_x_over_stance_m = self._torso_x_over_stance()
        self.mass_kg = float(self.model.mass_kg)
        self._landed_ns: int | None = None
        self._lifted = False
        self._time_ns = clock.now_ns()
        self._stiffness = 1.0
        self._connected = False
        self._events: list[RobotEvent] = []
        self.landings: list[Landing] = []
        self._stand_planner = stand_planner
        self._stand_posture: StandPosture | None = None

    # ------------------------------------------------------------------ Robot
    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.model.joint_names

    def connect(self) -> None:
        self._connected = True

    def close(self) -> None:
        # a kinematic robot cannot fall; closing keeps its stiffness and posture as they are
        self._connected = False

    def read(self, stiffness: bool = False) -> JointState:
        """The encoders' readings, with the inertial unit's torso angles, the FSR totals and
        the stiffness (it costs nothing here, so it is always read)."""
        self._advance()
        noise = self._rng.normal(0.0, self.disturbances.encoder_noise_sigma_rad, self._joints.shape)
        torso_angles, foot_weights = self._body_sensors()
        return JointState(
            self._time_ns,
            self.joint_names,
            self._joints + self.encoder_offsets_rad + noise,
            torso_angles_rad=torso_angles,
            foot_weight_kg=foot_weights,
            stiffness=self._stiffness,
        )

    def command(self, names: tuple[str, ...] = (), positions_rad: np.ndarray | tuple = (), *, stiffness: float | None = None, ramp_s: float = 0.0) -> None:
        self._advance()
        if stiffness is not None:
            self._set_stiffness(stiffness)
        if not names:
            return
        targets = self._targets.copy()
        for name, value in zip(names, np.asarray(positions_rad, dtype=float)):
            if name not in self.model.joint_names:
                raise UnknownJointError(name, self.model.joint_names)
            targets[joint_index(name)] = value
        # one motor drives both hip yaw-pitch joints; LHipYawPitch wins, as on NAO
        left, right = self._coupling
        targets[right] = targets[left]
        self._targets = self._guard(targets).positions_rad

    def _set_stiffness(self, stiffness: float) -> None:
        # a kinematic robot's stiffness is on or off at once: no ramp
        self._stiffness = float(np.clip(stiffness, 0.0, 1.0))
        if self._stiffness == 0.0:
            self._events.append(RobotEvent(self._time_ns, "fallen", "stiffness dropped to 0 while standing"))

    def stand(self, start: bool = False) -> list[str]:
        """A stable stand in double support, like a safe stop on a real NAO.

        The posture comes from the stand planner, on the mock's own body (NAO's own posture
        controller puts it down stably, whatever the experiment's model believes); the
        servos then take the robot there. Without a planner, or if that posture is out of
        reach, the robot holds still. Its start is stiffness on: it stands where it was made.
        """
        self._advance()
        if start:
            self._set_stiffness(1.0)
            return ["stiffness on"]
        if self.tipping:
            # a toppled robot gets up first, onto its stance sole where it was
            self._topple.reset()
        if self._stand_posture is None and self._stand_planner is not None:
            self._stand_posture = self._stand_planner(self.model)
        # planned on the stance sole as it will rest: a foot still settling from its touchdown
        # rolls flat under the stand, and a posture planned on its tilt lifts the other foot
        stand = self._stand_posture(self._stance, self._settled_stance_pose(), self._joints) if self._stand_posture else None
        # the servos close on the encoders: a true angle is reached by aiming at its reading
        self._targets = self._guard((self._joints if stand is None else stand) + self.encoder_offsets_rad).positions_rad
        return ["servos to the stand posture" if stand is not None else "held still (no stand posture in reach)"]

    def info(self) -> RobotInfo:
        return RobotInfo(backend="kinematic", body_id="kinematic-mock", version=f"nao-lab kinematic mock ({self.model.params.version})", landing=self.landing)

    def events(self) -> list[RobotEvent]:
        events, self._events = self._events, []
        return events

    # ------------------------------------------------------------------ faults
    def tip_over(self, rate_rad_s: float, axis: str = "pitch") -> None:
        """From now on the robot topples: it turns about an edge of its stance sole at
        ``rate_rad_s`` until it lies on the floor (90 deg), the joints still following their
        targets. ``axis`` "pitch" turns it forward about the sole's front edge (backward
        about the heel for a negative rate); "roll" sideways about the sole's outer edge
        (inward, about the inner edge, for a negative rate). :meth:`stand` gets it up again.

        Raises:
            NaoLabError: ``axis`` is neither "pitch" nor "roll".
        """
        self._advance()
        # the toppling so far becomes part of the stance sole's pose; the new edge is its own
        tilt = self._stance_tilt @ self._topple.transform()
        self._topple.start(rate_rad_s, axis, self.model.sole_outline(self._stance), self._stance)  # (refuses a bad axis first)
        self._stance_tilt = tilt
        self._held_pose = None  # the other foot goes with the body

    @property
    def tipping(self) -> bool:
        """Whether the robot is toppling or lies toppled (see :meth:`tip_over`)."""
        return self._topple.active

    # ------------------------------------------------------------------ world
    @property
    def _stance_pose(self) -> np.ndarray:
        """4x4 true pose of the stance sole in the world."""
        pose = self._stance_floor_pose @ self._stance_tilt
        return pose if self._topple.angle_rad == 0.0 else pose @ self._topple.transform()

    @property
    def stance(self) -> str:
        """The foot bearing the robot (the pinned one) now."""
        self._advance()
        return self._stance

    @property
    def stance_shortfall(self) -> float:
        """Fraction of the torso's forward motion over the stance foot that it slides back
        during this stance [-] (0 for the ideal robot)."""
        return self._stance_shortfall

    def world_state(self) -> WorldState:
        """The true world state now."""
        self._advance()
        if self._held_pose is not None:
            torso, stance_sole, other_sole, _ = self._bodies()
            left, right = (stance_sole, other_sole) if self._stance == "left" else (other_sole, stance_sole)
            return WorldState(self._time_ns, torso, left, right, self._stance)
        q = self.model.configuration_from_stance(self._stance, self._stance_pose, self._joints)
        self.model.forward_kinematics(q)
        return WorldState(
            stamp_ns=self._time_ns,
            transform_torso_to_world=self.model.frame_transform("torso").copy(),
            transform_left_sole_to_world=self.model.frame_transform(SOLE_FRAMES["left"]).copy(),
            transform_right_sole_to_world=self.model.frame_transform(SOLE_FRAMES["right"]).copy(),
            stance=self._stance,
        )

    def torso_angles_rad(self) -> tuple[float, float]:
        """The true torso's (roll, pitch) in the world [rad]: what an inertial unit reports
        as AngleX and AngleY (Z-Y-X angles, whatever the yaw)."""
        self._advance()
        return self._body_sensors()[0]

    def foot_weights_kg(self) -> tuple[float, float]:
        """The weight each sole bears (left, right) [kg]: what the FSRs total."""
        self._advance()
        return self._body_sensors()[1]

    def true_joint_positions(self) -> np.ndarray:
        """Joint angles without encoder offset or noise [rad] (ground truth, for scoring)."""
        self._advance()
        return self._joints.copy()

    # ------------------------------------------------------------------ integration
    def _advance(self) -> None:
        now = self.clock.now_ns()
        advanced = self._time_ns < now
        while self._time_ns < now:
            dt_ns = min(int(self.substep_s * 1e9), now - self._time_ns)
            self._step(dt_ns * 1e-9)
            self._time_ns += dt_ns
        if advanced and self._held_pose is not None and not self.tipping:
            # standing on both feet, the stance is the foot bearing clearly more (which one
            # it is moves nothing, so it is looked at once per advance, not every substep)
            transform_stance_sole_to_torso, _ = self._sole_transforms()
            if self._other_share(transform_stance_sole_to_torso, self._held_pose) > self.support_switch_share:
                self._switch_stance(self._stance_pose)

    def _step(self, dt_s: float) -> None:
        if self._stiffness > 0.0:
            gain, max_step = self._servo_step(dt_s)
            # each servo drives its encoder's reading, not the true angle, to the target
            error = self._targets - self.encoder_offsets_rad - self._joints
            self._joints += np.clip(gain * error, -max_step, max_step)
        if self.tipping:
            # toppling about the stance sole's edge, or lying: nothing lands, switches or slips
            self._topple.advance(dt_s)
            return
        transform_stance_sole_to_torso, transform_swing_sole_to_world = self._sole_transforms()
        if self._held_pose is not None:
            self._stand_on_both(transform_swing_sole_to_world)
            return
        height = transform_swing_sole_to_world[2, 3]
        if height > self.lift_height_m:
            self._lifted = True
        elif (self._lifted and height <= self.contact_height_m) or (height < -self.contact_height_m and not self.disturbances.ideal):
            # a swing foot lands when it reaches the floor; legs not as long as the model says
            # can push one through it unlifted, and then it bears the robot at once; a foot
            # put down with the weight kept over the other is only set down
            if self._lifted and self._other_share(transform_stance_sole_to_torso, transform_swing_sole_to_world) < self.set_down_share:
                self._finish_touchdown()
                self._held_pose = planar_transform(*planar_pose(transform_swing_sole_to_world))
                self._lifted = False
            else:
                self._land(OTHER_SIDE[self._stance], transform_swing_sole_to_world)
            return
        if abs(height) <= self.contact_height_m:
            if self._landed_ns is not None and self._touchdown_left_s == 0.0 and self._time_ns - self._landed_ns >= self._touchdown_s * 1e9:
                # both feet on the floor past a landing's touchdown: the robot stands on both,
                # the other sole flat on the floor where it rests
                self._held_pose = planar_transform(*planar_pose(transform_swing_sole_to_world))
                return
        elif self._touchdown_left_s == 0.0 and not _is_identity(self._stance_tilt):
            # the other foot is off the floor: the stance sole the robot leaned on rolls flat
            self._settle_stance_tilt()
        if not self.disturbances.ideal:
            self._slip(dt_s, transform_stance_sole_to_torso)

    def _servo_step(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(each servo's first-order gain, each joint's largest move [rad]) over ``dt_s``:
        kept for the last step length, since nearly every substep has the same one."""
        if self._servo_step_cache is None or self._servo_step_cache[0] != dt_s:
            gain = 1.0 - np.exp(-dt_s / self.servo_time_constants_s)
            self._servo_step_cache = (dt_s, gain, self.model.velocity_limit_rad_s * dt_s)
        return self._servo_step_cache[1], self._servo_step_cache[2]

    def _stand_on_both(self, transform_other_sole_to_world: np.ndarray) -> None:
        """A substep standing on both feet: both soles held (nothing slips), until one lifts.

        ``transform_other_sole_to_world`` is where the joints put the other sole, seen from
        the stance sole; its height tells which foot lifts.
        """
        height = transform_other_sole_to_world[2, 3] - self._held_pose[2, 3]
        if height > self.lift_height_m:
            # the other foot lifts off and swings; the stance foot bears the robot
            self._held_pose = None
            self._lifted = True
        elif height < -self.lift_height_m:
            # seen from the stance foot the other sinks: the stance foot lifts off
            self._switch_stance(None)
            self._lifted = True

    def _finish_touchdown(self) -> None:
        """Settle what is left of the stance sole's touchdown (or lean) at once: standing on
        both feet, the soles stay as they are."""
        if self._touchdown_left_s == 0.0:
            return
        x, y, yaw = planar_pose(self._stance_floor_pose)
        dx, dy, dyaw = self._touchdown_slip
        self._stance_floor_pose = planar_transform(x + dx, y + dy, yaw + dyaw)
        self._stance_tilt = np.eye(4)
        self._touchdown_slip = np.zeros(3)
        self._touchdown_left_s = 0.0

    def _settled_stance_pose(self) -> np.ndarray:
        """4x4 pose of the stance sole in the world once its touchdown has settled (its slip
        done, rolled flat); the pose now when it is not settling."""
        if self._touchdown_left_s == 0.0 or self.tipping:
            return self._stance_pose
        x, y, yaw = planar_pose(self._stance_floor_pose)
        dx, dy, dyaw = self._touchdown_slip
        return planar_transform(x + dx, y + dy, yaw + dyaw)

    def _switch_stance(self, hold: np.ndarray | None) -> None:
        """The held sole becomes the stance where it is held; the old stance sole is held at
        ``hold``, or swings (None)."""
        held = self._held_pose
        self._stance = OTHER_SIDE[self._stance]
        self._stance_floor_pose = planar_transform(*planar_pose(held))
        self._stance_tilt = rigid_inverse(self._stance_floor_pose) @ held
        self._touchdown_slip = np.zeros(3)
        self._touchdown_left_s = 0.0
        self._held_pose = None if hold is None else hold.copy()
        self._torso_x_over_stance_m = self._torso_x_over_stance()

    def _other_share(self, transform_stance_sole_to_torso: np.ndarray, transform_other_sole_to_world: np.ndarray) -> float:
        """The share of the weight the other sole bears in double support [-]: where the
        centre of mass projects on the floor between the two soles, 0 over the stance sole,
        1 over the other. Call it right after :meth:`_sole_transforms`, whose kinematics
        (the torso at the origin) it reuses."""
        com_in_torso = pin.centerOfMass(self.model.model, self.model.data, pin.KinematicLevel.POSITION, False)
        stance_pose = self._stance_pose
        transform_torso_to_world = stance_pose @ rigid_inverse(transform_stance_sole_to_torso)
        com = transform_torso_to_world[:3, :3] @ com_in_torso + transform_torso_to_world[:3, 3]
        stance_xy, other_xy = stance_pose[:2, 3], transform_other_sole_to_world[:2, 3]
        between = other_xy - stance_xy
        length2 = float(between @ between)
        if length2 < 1e-12:
            return 0.5
        return float(np.clip((com[:2] - stance_xy) @ between / length2, 0.0, 1.0))

    def _settle_stance_tilt(self) -> None:
        """Roll the stance sole flat over the touchdown time, as a landing foot settles."""
        if self.disturbances.ideal:
            self._stance_tilt = np.eye(4)
            return
        self._touchdown_tilt = pin.log6(se3_from_matrix(self._stance_tilt))
        self._touchdown_slip = np.zeros(3)
        self._touchdown_left_s = self._touchdown_s

    def _lean_onto_other_sole(self, transform_other_sole_to_world: np.ndarray) -> np.ndarray:
        """The stance sole's tilt that brings the other sole's origin onto the floor: a roll
        about the stance sole's x axis, the body leaning toward its shorter leg."""
        other = np.linalg.inv(self._stance_floor_pose) @ transform_other_sole_to_world
        lateral_m, height_m = other[1, 3], other[2, 3]
        tilt = np.eye(4)
        if abs(lateral_m) > 1e-6:
            tilt[:3, :3] = pin.utils.rotate("x", math.atan(-height_m / lateral_m))
        return tilt

    def _bodies(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(torso, stance sole, other sole) world poses at the true joints, and the share of
        the weight the other sole bears [-].

        Standing on both feet, the torso stands between the poses each held sole implies,
        weighted by the weight each bears.
        """
        transform_stance_sole_to_torso, other_pose = self._sole_transforms()
        stance_pose = self._stance_pose
        torso = stance_pose @ rigid_inverse(transform_stance_sole_to_torso)
        if self.tipping:
            return torso, stance_pose, other_pose, 0.0
        if self._held_pose is None:
            on_floor = abs(other_pose[2, 3]) <= self.contact_height_m
            share = self._other_share(transform_stance_sole_to_torso, other_pose) if on_floor else 0.0
            return torso, stance_pose, other_pose, share
        held = self._held_pose
        share = self._other_share(transform_stance_sole_to_torso, held)
        transform_other_sole_to_torso = rigid_inverse(torso) @ other_pose
        torso_from_other = held @ rigid_inverse(transform_other_sole_to_torso)
        between = pin.log6(se3_from_matrix(rigid_inverse(torso) @ torso_from_other))
        return torso @ pin.exp6(between * share).homogeneous, stance_pose, held.copy(), share

    def _body_sensors(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((roll, pitch) of the torso [rad], (left, right) weight on the soles [kg]) now."""
        torso, _, _, share = self._bodies()
        roll, pitch, _ = rpy_from_matrix(torso[:3, :3])
        if self.tipping:
            # toppling on the stance sole's edge; lying on the floor, the feet bear nothing
            stance_kg = 0.0 if self._topple.lying else self.mass_kg
            other_kg = 0.0
        else:
            stance_kg, other_kg = (1.0 - share) * self.mass_kg, share * self.mass_kg
        left_kg, right_kg = (stance_kg, other_kg) if self._stance == "left" else (other_kg, stance_kg)
        return (float(roll), float(pitch)), (float(left_kg), float(right_kg))

    def _sole_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """(4x4 stance sole pose in the torso frame, 4x4 swing sole pose in the world) at the
        true joints."""
        swing_sole = self.model.transform_sole_to_torso(OTHER_SIDE[self._stance], self._joints)
        stance_sole = self.model.frame_transform(SOLE_FRAMES[self._stance])  # same FK pass
        return stance_sole, self._stance_pose @ rigid_inverse(stance_sole) @ swing_sole

    def _slip(self, dt_s: float, transform_stance_sole_to_torso: np.ndarray) -> None:
        """Move the stance sole: back by its shortfall of the torso's forward motion over it,
        and, just after touchdown, by its share of the landing slip and of settling flat."""
        torso_x_m = _torso_x_in_sole(transform_stance_sole_to_torso)
        # friction gives way as the torso pushes forward over the foot; moving back does not pull it
        forward_m = max(torso_x_m - self._torso_x_over_stance_m, 0.0)
        self._torso_x_over_stance_m = torso_x_m
        self._stance_floor_pose = self._stance_floor_pose @ planar_transform(-self._stance_shortfall * forward_m, 0.0, 0.0)
        if self._touchdown_left_s > 0.0:
            share = min(dt_s / self._touchdown_left_s, 1.0)
            dx, dy, dyaw = share * self._touchdown_slip
            self._touchdown_slip -= (dx, dy, dyaw)
            self._touchdown_left_s = max(self._touchdown_left_s - dt_s, 0.0)
            x, y, yaw = planar_pose(self._stance_floor_pose)
            self._stance_floor_pose = planar_transform(x + dx, y + dy, yaw + dyaw)
            # the foot rolls flat at a steady rate, turning the body with it about the sole
            self._stance_tilt = pin.exp6(self._touchdown_tilt * (self._touchdown_left_s / self._touchdown_s)).homogeneous

    def _torso_x_over_stance(self) -> float:
        """Forward position of the torso in the stance sole frame [m], at the true joints."""
        return _torso_x_in_sole(self.model.transform_sole_to_torso(self._stance, self._joints))

    def _draw_shortfall(self) -> float:
        d = self.disturbances
        if d.ideal:
            return 0.0
        return float(np.clip(self._rng.normal(d.step_shortfall, d.step_shortfall_sigma), 0.0, 0.95))

    def _land(self, side: str, transform_swing_sole_to_world: np.ndarray) -> None:
        x, y, yaw = planar_pose(transform_swing_sole_to_world)
        d = self.disturbances
        self._stance = side
        self._lifted = False
        self._landed_ns = self._time_ns
        if d.ideal:
            # the whole shortfall and slip at once: the robot jumps back with the landing foot
            x -= d.step_shortfall * (x - self._stance_pose[0, 3])
            x += self._rng.normal(0.0, d.landing_slip_sigma_m)
            y += self._rng.normal(0.0, d.landing_slip_sigma_m)
            yaw += self._rng.normal(0.0, d.landing_slip_yaw_sigma_rad)
            self._stance_floor_pose = planar_transform(x, y, yaw)
            self.landings.append(Landing(self._time_ns, side, x, y, yaw))
            return
        # the foot touches down as it is, tilted and just above the floor; it settles and
        # slips during the touchdown, and its shortfall accrues during the stance
        self._stance_floor_pose = planar_transform(x, y, yaw)
        tilt = np.linalg.inv(self._stance_floor_pose) @ transform_swing_sole_to_world
        self._touchdown_tilt = pin.log6(se3_from_matrix(tilt))
        self._stance_tilt = tilt
        self._stance_shortfall = self._draw_shortfall()
        sigma = (d.landing_slip_sigma_m, d.landing_slip_sigma_m, d.landing_slip_yaw_sigma_rad)
        self._touchdown_slip = self._rng.normal(0.0, sigma)
        self._touchdown_left_s = self._touchdown_s
        self._torso_x_over_stance_m = self._torso_x_over_stance()
        self.landings.append(Landing(self._time_ns, side, x, y, yaw, self._stance_shortfall))


_IDENTITY = np.eye(4)
_IDENTITY.flags.writeable = False


def _is_identity(transform: np.ndarray) -> bool:
    """Whether a 4x4 transform is the identity (to rounding)."""
    return bool(np.abs(transform - _IDENTITY).max() < 1e-12)


def _torso_x_in_sole(transform_sole_to_torso: np.ndarray) -> float:
    """Forward (x) position of the torso origin in a sole frame [m], from that sole's pose
    in the torso frame."""
    rotation, translation = transform_sole_to_torso[:3, :3], transform_sole_to_torso[:3, 3]
    return float(-(rotation.T @ translation)[0])
