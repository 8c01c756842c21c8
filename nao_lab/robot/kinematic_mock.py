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

This module is the Robot seam (connect, read, command, stand, info, events), the servos and
the stiffness; each of the other concepts has its own module: the support (stance, landings,
both feet held, slip) :mod:`nao_lab.robot.mock_support`, the body sensors
:mod:`nao_lab.robot.mock_sensors`, the fall :mod:`nao_lab.robot.topple` and the departures
from the nominal NAO :mod:`nao_lab.robot.mock_disturbances`.

The mock publishes its true world state, which the controller never reads. It imports
nothing from the controller: the posture its ``stand()`` goes to comes from a stand planner
injected by whoever builds it (see :mod:`nao_lab.trial.mock_robot`).

Time: the mock integrates lazily up to its clock's ``now_ns()`` whenever it is read or
commanded, in substeps, so it works with a simulated clock (simulations, tests) and a
monotonic one (live rehearsal, the NAOqi emulator) alike.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from nao_lab.clock import Clock
from nao_lab.errors import UnknownJointError
from nao_lab.model.joints import HIP_COUPLING, joint_index
from nao_lab.model.limits import TargetGuard
from nao_lab.model.nao_model import SOLE_FRAMES, NaoModel
from nao_lab.model.params import RobotParams, perturbed_params
from nao_lab.robot.mock_disturbances import MockDisturbances
from nao_lab.robot.mock_sensors import fsr_foot_weights_kg, inertial_torso_angles_rad
from nao_lab.robot.mock_support import Landing, MockSupport
from nao_lab.robot.robot import Capabilities, JointState, Robot, RobotEvent, RobotInfo
from nao_lab.world import WorldState

#: A stand posture of a given body: (stance side, 4x4 stance sole pose in the world, true
#: joint angles in JOINT_NAMES order [rad]) -> true joint angles of a double-support stand
#: [rad], or None when that stand is out of reach.
StandPosture = Callable[[str, np.ndarray, np.ndarray], np.ndarray | None]
#: Makes the stand posture function of a body from that body's model.
StandPlanner = Callable[[NaoModel], StandPosture]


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
        self.clock = clock
        self.disturbances = d = disturbances or MockDisturbances()
        self.substep_s = substep_s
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
        self._servo_step_cache: tuple[float, np.ndarray, np.ndarray] | None = None
        # which sole bears the robot and where the soles rest: it draws from the same
        # generator, after the body
        self._support = MockSupport(
            self.model,
            d,
            self._rng,
            self._joints,
            stance,
            transform_stance_sole_to_world,
            substep_s=substep_s,
            contact_height_m=contact_height_m,
            lift_height_m=lift_height_m,
            double_support=double_support,
            support_switch_share=support_switch_share,
            set_down_share=set_down_share,
        )
        self.mass_kg = float(self.model.mass_kg)
        self._time_ns = clock.now_ns()
        self._stiffness = 1.0
        self._connected = False
        self._events: list[RobotEvent] = []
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
            self._support.get_up()
        if self._stand_posture is None and self._stand_planner is not None:
            self._stand_posture = self._stand_planner(self.model)
        # planned on the stance sole as it will rest: a foot still settling from its touchdown
        # rolls flat under the stand, and a posture planned on its tilt lifts the other foot
        stand = self._stand_posture(self._support.stance, self._support.settled_stance_pose(), self._joints) if self._stand_posture else None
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
        self._support.tip_over(rate_rad_s, axis)

    @property
    def tipping(self) -> bool:
        """Whether the robot is toppling or lies toppled (see :meth:`tip_over`)."""
        return self._support.tipping

    # ------------------------------------------------------------------ world
    @property
    def stance(self) -> str:
        """The foot bearing the robot (the pinned one) now."""
        self._advance()
        return self._support.stance

    @property
    def stance_shortfall(self) -> float:
        """Fraction of the torso's forward motion over the stance foot that it slides back
        during this stance [-] (0 for the ideal robot)."""
        return self._support.stance_shortfall

    @property
    def landings(self) -> list[Landing]:
        """Every landing so far (a support switch by a landing foot; a foot set down is none)."""
        return self._support.landings

    def world_state(self) -> WorldState:
        """The true world state now."""
        self._advance()
        support = self._support
        if support.on_both_feet:
            torso, stance_sole, other_sole, _ = support.bodies(self._joints)
            left, right = (stance_sole, other_sole) if support.stance == "left" else (other_sole, stance_sole)
            return WorldState(self._time_ns, torso, left, right, support.stance)
        q = self.model.configuration_from_stance(support.stance, support.stance_pose, self._joints)
        self.model.forward_kinematics(q)
        return WorldState(
            stamp_ns=self._time_ns,
            transform_torso_to_world=self.model.frame_transform("torso").copy(),
            transform_left_sole_to_world=self.model.frame_transform(SOLE_FRAMES["left"]).copy(),
            transform_right_sole_to_world=self.model.frame_transform(SOLE_FRAMES["right"]).copy(),
            stance=support.stance,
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

    def _body_sensors(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((roll, pitch) of the torso [rad], (left, right) weight on the soles [kg]) now."""
        torso, _, _, share = self._support.bodies(self._joints)
        # toppling, the stance sole's edge bears the robot (the share is 0); lying on the
        # floor, the feet bear nothing
        borne_kg = 0.0 if self._support.topple.lying else self.mass_kg
        return inertial_torso_angles_rad(torso), fsr_foot_weights_kg(self._support.stance, share, borne_kg)

    # ------------------------------------------------------------------ integration
    def _advance(self) -> None:
        now = self.clock.now_ns()
        advanced = self._time_ns < now
        while self._time_ns < now:
            dt_ns = min(int(self.substep_s * 1e9), now - self._time_ns)
            self._step(dt_ns * 1e-9)
            self._time_ns += dt_ns
        if advanced:
            self._support.choose_stance(self._joints)

    def _step(self, dt_s: float) -> None:
        if self._stiffness > 0.0:
            gain, max_step = self._servo_step(dt_s)
            # each servo drives its encoder's reading, not the true angle, to the target
            error = self._targets - self.encoder_offsets_rad - self._joints
            self._joints += np.clip(gain * error, -max_step, max_step)
        self._support.step(dt_s, self._joints, self._time_ns)

    def _servo_step(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(each servo's first-order gain, each joint's largest move [rad]) over ``dt_s``:
        kept for the last step length, since nearly every substep has the same one."""
        if self._servo_step_cache is None or self._servo_step_cache[0] != dt_s:
            gain = 1.0 - np.exp(-dt_s / self.servo_time_constants_s)
            self._servo_step_cache = (dt_s, gain, self.model.velocity_limit_rad_s * dt_s)
        return self._servo_step_cache[1], self._servo_step_cache[2]
