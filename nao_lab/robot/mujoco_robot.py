"""A physics NAO: the MuJoCo model of :mod:`nao_lab.model.mjcf` behind the Robot interface.

It stands, walks, slips and falls by rigid-body dynamics and contact, and it is not the
controller's model: the controller plans with pinocchio kinematics and never sees torques,
contact or the servos' lag. As on NAO, what it accepts is joint position targets at the
control rate (over NAOqi, 50 Hz) and a stiffness; between two targets the physics runs at
its own step (1 ms), the targets held. Each joint's servo is a MuJoCo position actuator
on the motor's torque-speed line, its torque limited by the motor's current limit times the
stiffness (see :mod:`nao_lab.model.mjcf` for the gains and their rationale); at stiffness 0
the motor's driver is off and the joint swings free.

Each motor heats with its current and cools to the room
(:class:`nao_lab.model.motor_model.MotorThermals`); the robot reads the temperatures as
NAO's motor boards report them. A motor past its 'hot' temperature keeps a falling share of
its current limit, as NAOqi lowers a hot joint's stiffness, and each joint turning hot is
reported once through :meth:`events` as "hot_joint"; ``stand(start=True)`` refuses a trial
while a joint is hot, as over NAOqi.

The robot reads what NAO's sensors read: joint angles at the encoders' resolution (12 bits
a turn), the torso's roll and pitch (the inertial unit's AngleX, AngleY) and the weight each
foot's pressure sensors total (the sole's contact normal force over g). It publishes its
true world state (torso and sole poses, the stance foot) and its contact forces and ZMP
(:meth:`MujocoRobot.sole_contacts`), which the controller never reads.

The true stance is the foot the robot stands on, and it changes once a step: the other foot
becomes the stance when, after it has been clear of the floor (its lowest sole corner above
``lift_off_height_m``), it comes to bear ``stance_load_share`` of the robot's weight (about
0.1 s after it touches down). Not simply the foot bearing more weight: in double support, in
a landing's bounce, when the robot rocks back onto the foot it was leaving and when a swing
foot brushes the floor, the heavier foot changes back and forth within tens of milliseconds,
and the trial counts each change of the true stance as a step (a walk of 14 steps counted
43).

Pushes (:class:`Push`) are a constant force on the torso's centre of mass for a short
while, at a time counted from the robot's placement (a trial starts then), each reported
once through :meth:`events` as "push" so that the log shows when it came.

A fall is seen in the simulated state, a torso tilted past ``fall_tilt_rad`` or lower than
``fall_height_m``, and reported once through :meth:`events` as "fallen", as NAOqi's
fall manager reports it.

Time: the physics integrates lazily up to its clock's ``now_ns()`` whenever the robot is
read or commanded, so it runs with a simulated clock (``--fast``) and a monotonic one alike.
``import mujoco`` happens in the constructor; without it, a MissingDependencyError names
the extra to install.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from nao_lab.clock import Clock
from nao_lab.errors import ConfigError, MissingDependencyError, UnknownJointError
from nao_lab.math.rotations import planar_pose, planar_transform, rpy_from_matrix
from nao_lab.model.joints import HIP_COUPLING, JOINT_NAMES, joint_index
from nao_lab.model.limits import TargetGuard
from nao_lab.model.mjcf import DAMPER_SUFFIX, FLOOR_GEOM, SOLE_GEOMS, SOLE_SITES, TORSO_BODY, MjcfOptions, mjcf_from_params
from nao_lab.model.motor_model import MotorThermals
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.params import AMBIENT_TEMPERATURE_C, RobotParams, joint_motor
from nao_lab.robot.kinematic_mock import StandPlanner, StandPosture
from nao_lab.robot.robot import Capabilities, JointState, Robot, RobotEvent, RobotInfo
from nao_lab.robot.temperatures import HOT_TEMPERATURE_STATE, refuse_hot_joints, temperature_state_name
from nao_lab.world import SoleContacts, WorldState

#: The command that installs MuJoCo for this backend.
MUJOCO_INSTALL_HINT = "pip install 'nao-lab[mujoco]'"
#: NAO's magnetic rotary encoders: 12 bits a turn [rad].
ENCODER_RESOLUTION_RAD = 2.0 * math.pi / 4096
GRAVITY_M_S2 = 9.81
SIDES = ("left", "right")


def import_mujoco():
    """The ``mujoco`` module. Raises MissingDependencyError, with the install command."""
    try:
        import mujoco
    except ImportError:
        raise MissingDependencyError("mujoco", MUJOCO_INSTALL_HINT) from None
    except RuntimeError as error:  # e.g. MUJOCO_GL names no OpenGL backend MuJoCo knows
        raise ConfigError(f"MuJoCo cannot start: {error}", field="MUJOCO_GL" if "MUJOCO_GL" in str(error) else None) from None
    return mujoco


@dataclass(frozen=True)
class Push:
    """A shove on the torso: ``impulse_n_s`` spread evenly over ``duration_s``.

    Attributes:
        at_s: When it begins, after the robot was placed [s].
        impulse_n_s: Its impulse [N s] (0.5 N s changes a 5.4 kg NAO's speed by 9 cm/s).
        direction_rad: Its direction in the floor plane from X_W (0: forward, pi/2: to the
            robot's left at the start) [rad].
        duration_s: How long the force lasts [s].
    """

    at_s: float
    impulse_n_s: float
    direction_rad: float = 0.0
    duration_s: float = 0.1

    def __post_init__(self) -> None:
        if not (self.at_s >= 0.0 and self.duration_s > 0.0 and self.impulse_n_s >= 0.0):
            raise ConfigError(f"a push needs at_s >= 0, duration_s > 0 and impulse_n_s >= 0, got {self}", field="mujoco.push")

    def force_n(self) -> np.ndarray:
        """The force while it lasts, in the world frame [N]."""
        magnitude = self.impulse_n_s / self.duration_s
        return magnitude * np.array([math.cos(self.direction_rad), math.sin(self.direction_rad), 0.0])


@dataclass(frozen=True)
class InertialError:
    """How the inertial unit's AngleX and AngleY depart from the true torso's roll and pitch.

    Attributes:
        bias_rad: Fixed offset of (AngleX, AngleY) [rad].
        noise_sigma_rad: White noise on each reading [rad].
        seed: Seed of the noise.
    """

    bias_rad: tuple[float, float] = (0.0, 0.0)
    noise_sigma_rad: float = 0.0
    seed: int = 0


class MujocoRobot(Robot):
    """The MuJoCo NAO (also a WorldStateProvider).

    Args:
        params: The parameter table the model is generated from.
        clock: The run's clock.
        initial_joints_rad: The posture it starts in, JOINT_NAMES order [rad]: commanded,
            and held while the robot settles.
        stance: The side whose sole is placed at ``transform_stance_sole_to_world``.
        transform_stance_sole_to_world: Where that sole starts; only its floor position and
            yaw are used: the robot is lowered onto the floor.
        options: Timestep, floor friction and servos of the model.
        stand_planner: Makes the stand posture of this body (see
            :data:`nao_lab.robot.kinematic_mock.StandPlanner`); without one, ``stand()``
            holds the current posture.
        settle_s: The robot stands this long, its posture held, before its clock starts [s].
        fall_tilt_rad: A torso tilted more than this from vertical has fallen [rad].
        fall_height_m: A torso origin lower than this above the floor has fallen [m].
        stand_move_s: ``stand()`` moves the targets to the stand over this long [s].
        stand_timeout_s: ``stand()`` then waits at most this long for the robot to rest [s].
        rest_speed_rad_s: The robot rests when no joint nor the base moves faster [rad/s, m/s].
        lift_off_height_m: A swing sole whose lowest corner has risen higher than this above
            the floor has stepped: once it bears ``stance_load_share`` of the weight it is
            the true stance [m]. Above a foot's rocking on an edge and its bounce at a
            landing (a few mm), well under a step's clearance (2-2.5 cm).
        stance_load_share: Share of the floor's normal push on the soles that makes a foot
            which has stepped the true stance [-].
        pushes: Shoves on the torso during the run.
        inertial_error: The inertial unit's bias and noise (None: it reads the truth).
        ambient_temperature_c: The room the motors cool to [deg C].
        initial_temperature_c: The motors' temperature at the start [deg C] (None: the
            room's; a robot that has just walked is warmer).
    """

    #: the FSR totals are the soles' contact normal forces over g
    capabilities = Capabilities(foot_contact=True, inertial_unit=True, temperatures=True)

    def __init__(
        self,
        params: RobotParams,
        clock: Clock,
        initial_joints_rad: np.ndarray,
        stance: str,
        transform_stance_sole_to_world: np.ndarray,
        options: MjcfOptions | None = None,
        stand_planner: StandPlanner | None = None,
        settle_s: float = 1.0,
        fall_tilt_rad: float = math.radians(45.0),
        fall_height_m: float = 0.18,
        stand_move_s: float = 0.5,
        stand_timeout_s: float = 2.0,
        rest_speed_rad_s: float = 0.01,
        lift_off_height_m: float = 0.005,
        stance_load_share: float = 0.9,
        pushes: tuple[Push, ...] = (),
        inertial_error: InertialError | None = None,
        ambient_temperature_c: float = AMBIENT_TEMPERATURE_C,
        initial_temperature_c: float | None = None,
    ):
        mujoco = self._mujoco = import_mujoco()
        self.params = params
        self.clock = clock
        self.options = options or MjcfOptions()
        self.fall_tilt_rad = fall_tilt_rad
        self.fall_height_m = fall_height_m
        self.stand_move_s = stand_move_s
        self.stand_timeout_s = stand_timeout_s
        self.rest_speed_rad_s = rest_speed_rad_s
        self.lift_off_height_m = lift_off_height_m
        self.stance_load_share = stance_load_share
        self.inertial_error = inertial_error or InertialError()
        self._inertial_rng = np.random.default_rng(self.inertial_error.seed)
        self.mj_model = mujoco.MjModel.from_xml_string(mjcf_from_params(params, self.options))
        self.mj_data = mujoco.MjData(self.mj_model)
        m = self.mj_model
        self._qpos_index = np.array([m.joint(name).qposadr[0] for name in JOINT_NAMES])
        self._dof_index = np.array([m.joint(name).dofadr[0] for name in JOINT_NAMES])
        # the actuators: a position servo per motor, then each motor's back-EMF damper
        self._servos = np.array([i for i in range(m.nu) if not m.actuator(i).name.endswith(DAMPER_SUFFIX)])
        self._dampers = np.array([i for i in range(m.nu) if m.actuator(i).name.endswith(DAMPER_SUFFIX)])
        #: For each servo (one a motor), the index of its joint in JOINT_NAMES.
        self._actuated = np.array([joint_index(m.actuator(i).name) for i in self._servos])
        self._actuated_joint_ids = np.array([m.joint(JOINT_NAMES[j]).id for j in self._actuated])
        self._actuated_dofs = self._dof_index[self._actuated]
        #: Each motor's current limit at stiffness 1, as a joint torque [N m].
        self._torque_limit_nm = m.jnt_actfrcrange[self._actuated_joint_ids, 1].copy()
        self.thermals = MotorThermals(
            [joint_motor(JOINT_NAMES[j]) for j in self._actuated],
            efficiency=self.options.servo.gearbox_efficiency,
            ambient_c=ambient_temperature_c,
            initial_c=initial_temperature_c,
        )
        self._current_shares = self.thermals.current_shares()
        self._hot_reported: set[int] = set()
        self._torso_body = m.body(TORSO_BODY).id
        self._floor_geom = m.geom(FLOOR_GEOM).id
        self._sole_geoms = {m.geom(SOLE_GEOMS[side]).id: side for side in SIDES}
        self._sole_geom_of = {side: geom for geom, side in self._sole_geoms.items()}
        self._sole_sites = {side: m.site(SOLE_SITES[side]).id for side in SIDES}
        self.mass_kg = float(m.body_subtreemass[self._torso_body])
        self._coupling = tuple(joint_index(n) for n in HIP_COUPLING)
        model = NaoModel(params)
        self._placement_model = model
        self._guard = TargetGuard(model.joint_names, model.lower_rad, model.upper_rad)
        self._stand_posture: StandPosture | None = stand_planner(model) if stand_planner is not None else None
        self._initial = (np.array(initial_joints_rad, dtype=float), stance, planar_transform(*planar_pose(transform_stance_sole_to_world)))
        self._stiffness_ramp = (1.0, 1.0, 0, 0)  # (from, to, start [ns], end [ns])
        self._stiffness = 1.0
        self._events: list[RobotEvent] = []
        self._fallen = False
        self._stance = stance
        self._swing_stepped = False  # the other foot has been clear of the floor since the stance changed
        self._connected = False
        self._wall_s = 0.0
        self._steps = 0
        self._place(*self._initial)
        self._apply_stiffness(0)
        mujoco.mj_step(m, self.mj_data, nstep=max(int(round(settle_s / m.opt.timestep)), 0))
        self._time_ns = clock.now_ns()
        self._update_thermals(0.0)  # a robot placed hot is weaker, and says so
        # each push's (start, end) on the clock [ns], and whether it was reported
        self._pushes = [(p, self._time_ns + int(p.at_s * 1e9), self._time_ns + int((p.at_s + p.duration_s) * 1e9)) for p in pushes]
        self._pushes_reported: set[int] = set()

    # ------------------------------------------------------------------ Robot
    @property
    def joint_names(self) -> tuple[str, ...]:
        return JOINT_NAMES

    def connect(self) -> None:
        self._connected = True

    def close(self) -> None:
        # closing leaves the simulated robot as it is: stiffness on, standing or not
        self._connected = False

    def read(self, stiffness: bool = False) -> JointState:
        """The encoders' readings, with the inertial unit's torso angles, the FSR totals, the
        motors' temperatures and the stiffness (it costs nothing here, so it is always read)."""
        self._advance()
        encoders = np.round(self._joints() / ENCODER_RESOLUTION_RAD) * ENCODER_RESOLUTION_RAD
        roll, pitch, _ = rpy_from_matrix(self._torso_rotation())
        error = self.inertial_error
        roll, pitch = (
            np.array([roll, pitch]) + error.bias_rad + (self._inertial_rng.normal(0.0, error.noise_sigma_rad, 2) if error.noise_sigma_rad > 0.0 else 0.0)
        )
        contacts = self.sole_contacts()
        weights = tuple(max(contacts.normal_force_n(side), 0.0) / GRAVITY_M_S2 for side in SIDES)
        return JointState(
            self._time_ns,
            JOINT_NAMES,
            encoders,
            torso_angles_rad=(float(roll), float(pitch)),
            foot_weight_kg=weights,
            temperatures_c=tuple(self._temperatures_c().tolist()),
            stiffness=float(self._stiffness),
        )

    def command(self, names: tuple[str, ...] = (), positions_rad: np.ndarray | tuple = (), *, stiffness: float | None = None, ramp_s: float = 0.0) -> None:
        self._advance()
        if stiffness is not None:
            self._ramp_stiffness(stiffness, ramp_s)
        if not names:
            return
        targets = self._targets.copy()
        for name, value in zip(names, np.asarray(positions_rad, dtype=float)):
            if name not in JOINT_NAMES:
                raise UnknownJointError(name, JOINT_NAMES)
            targets[joint_index(name)] = value
        self._set_targets(targets)

    def _ramp_stiffness(self, stiffness: float, duration_s: float) -> None:
        now = self._time_ns
        self._stiffness_ramp = (self._stiffness, float(np.clip(stiffness, 0.0, 1.0)), now, now + max(int(duration_s * 1e9), 0))
        self._apply_stiffness(now)

    def stand(self, start: bool = False) -> list[str]:
        """A stable stand in double support, as NAO's posture manager brings it to.

        Standing, the servos take it to the stand planner's posture of its own body, over
        the foot bearing more weight where it is. Fallen, it is set back on its feet in the
        posture it started in, where its stance sole lies (as an operator would), with
        stiffness on.

        Its start is a NAO's: refused while a joint is hot, then stiffness on over a second.

        Raises:
            HotJointError: (``start``) A joint is 'hot' or worse.
        """
        if start:
            return self._start()
        self._advance()
        if self._fallen:
            joints, _, _ = self._initial
            stance = self._loaded_side()
            self._place(joints, stance, planar_transform(*planar_pose(self._sole_transform(stance))))
            self._fallen = False
        if self._stiffness_ramp[1] < 1.0:
            self._ramp_stiffness(1.0, 0.0)
        posture = None
        if self._stand_posture is not None:
            stance = self._loaded_side()
            flat_sole = planar_transform(*planar_pose(self._sole_transform(stance)))
            posture = self._stand_posture(stance, flat_sole, self._joints())
        targets_before = self._targets.copy()
        goal = self._joints() if posture is None else self._guard(posture).positions_rad
        # like ALRobotPosture.goToPosture, it blocks: the targets move smoothly to the stand,
        # then the robot comes to rest on the run's clock
        began_ns = self.clock.now_ns()
        move_ns = int(self.stand_move_s * 1e9)
        deadline_ns = began_ns + move_ns + int(self.stand_timeout_s * 1e9)
        while True:
            self.clock.sleep_until_ns(self.clock.now_ns() + 10_000_000)
            self._advance()
            share = min((self._time_ns - began_ns) / move_ns, 1.0) if move_ns > 0 else 1.0
            self._set_targets(targets_before + (goal - targets_before) * (0.5 - 0.5 * math.cos(math.pi * share)))
            resting = float(np.abs(self.mj_data.qvel).max()) < self.rest_speed_rad_s
            if (share >= 1.0 and resting) or self._time_ns >= deadline_ns or self._fallen:
                took_s = (self._time_ns - began_ns) * 1e-9
                return [f"fell {took_s:.1f} s into the stand" if self._fallen else f"stood in {took_s:.1f} s" + ("" if resting else ", not yet at rest")]

    def _start(self) -> list[str]:
        self._advance()
        temperatures_c, states = self.joint_temperatures()
        refuse_hot_joints(temperatures_c, states)
        hottest = max(temperatures_c, key=temperatures_c.get)
        self._ramp_stiffness(1.0, 1.0)
        return [f"joint temperatures: all regular (hottest {hottest} {temperatures_c[hottest]:.0f} deg C)", "stiffness on"]

    def info(self) -> RobotInfo:
        version = self._mujoco.__version__
        self._advance()
        temperatures_c, states = self.joint_temperatures()
        return RobotInfo(
            backend="mujoco",
            body_id="mujoco-nao",
            version=f"nao-lab MuJoCo NAO ({self.params.version}), MuJoCo {version}",
            temperatures_c=temperatures_c,
            temperature_states=states,
            landing=self.landing,
        )

    def joint_temperatures(self) -> tuple[dict[str, float], dict[str, int]]:
        """Joint motor temperatures [deg C] and temperature states (0 regular .. 3 critically
        hot) by NAOqi name, as :meth:`nao_lab.naoqi.backend.NaoqiRobot.read_temperatures`
        gives a NAO's (the two HipYawPitch joints share their motor's)."""
        temperatures = self._temperatures_c()
        states = np.zeros(len(JOINT_NAMES), dtype=int)
        states[self._actuated] = self.thermals.states()
        left, right = self._coupling
        states[right] = states[left]
        return dict(zip(JOINT_NAMES, temperatures.tolist())), dict(zip(JOINT_NAMES, states.tolist()))

    def set_motor_temperatures(self, temperature_c: float) -> None:
        """Put every motor at ``temperature_c`` now [deg C] (a robot that has just worked)."""
        self._advance()
        self.thermals.temperatures_c[:] = temperature_c
        self._update_thermals(0.0)

    def events(self) -> list[RobotEvent]:
        self._advance()
        events, self._events = self._events, []
        return events

    # ------------------------------------------------------------------ ground truth
    def world_state(self) -> WorldState:
        """The true world state now; the stance is the foot stood on (see the module's notes)."""
        self._advance()
        torso = np.eye(4)
        torso[:3, :3] = self._torso_rotation()
        torso[:3, 3] = self.mj_data.xpos[self._torso_body]
        physics = (self.mj_data.qpos.copy(), self.mj_data.qvel.copy())
        return WorldState(self._time_ns, torso, self._sole_transform("left"), self._sole_transform("right"), self._stance, self.sole_contacts(), physics)

    def sole_contacts(self) -> SoleContacts:
        """The contact forces on the soles and the ZMP now (ground truth)."""
        self._advance()
        return self._contacts()

    def _contacts(self) -> SoleContacts:
        """The contact forces and the ZMP of the state the physics has reached."""
        mujoco, m, d = self._mujoco, self.mj_model, self.mj_data
        forces = {side: np.zeros(3) for side in SIDES}
        moment = np.zeros(2)
        total_normal_n = 0.0
        wrench = np.zeros(6)
        for i in range(d.ncon):
            contact = d.contact[i]
            pair = {int(contact.geom1), int(contact.geom2)}
            if self._floor_geom not in pair:
                continue
            side = next((self._sole_geoms[g] for g in pair if g in self._sole_geoms), None)
            if side is None:
                continue
            mujoco.mj_contactForce(m, d, i, wrench)
            # the contact frame's rows are its axes in the world, the normal first (from geom1 to geom2)
            force = contact.frame.reshape(3, 3).T @ wrench[:3]
            if int(contact.geom1) != self._floor_geom:
                force = -force  # the force on geom2; we want the floor's push on the sole
            forces[side] += force
            total_normal_n += force[2]
            moment += force[2] * contact.pos[:2]
        zmp = moment / total_normal_n if total_normal_n > 1e-6 else None
        return SoleContacts(self._time_ns, forces["left"], forces["right"], zmp)

    def true_joint_positions(self) -> np.ndarray:
        """Joint angles without encoder quantisation [rad] (ground truth)."""
        self._advance()
        return self._joints()

    def actuator_torques_nm(self) -> np.ndarray:
        """The torque each motor applies now (its servo's and its back-EMF's, within its
        current limit), JOINT_NAMES order [N m] (RHipYawPitch's is 0: its motor is
        LHipYawPitch's)."""
        self._advance()
        torques = np.zeros(len(JOINT_NAMES))
        torques[self._actuated] = self.mj_data.qfrc_actuator[self._actuated_dofs]
        return torques

    def torque_limits_nm(self) -> np.ndarray:
        """Each motor's current limit as a joint torque, at the current stiffness and its
        temperature, JOINT_NAMES order [N m]."""
        self._advance()
        limits = np.zeros(len(JOINT_NAMES))
        limits[self._actuated] = self.mj_model.jnt_actfrcrange[self._actuated_joint_ids, 1]
        return limits

    @property
    def real_time_factor(self) -> float:
        """Simulated time over the wall time the physics took, since construction [-]."""
        return self._steps * self.mj_model.opt.timestep / self._wall_s if self._wall_s > 0.0 else math.inf

    @property
    def fallen(self) -> bool:
        """Whether the robot lies fallen (until :meth:`stand` sets it up again)."""
        self._advance()
        return self._fallen

    # ------------------------------------------------------------------ physics
    def _advance(self) -> None:
        now = self.clock.now_ns()
        dt_ns = int(round(self.mj_model.opt.timestep * 1e9))
        ramp_end_ns = self._stiffness_ramp[3]
        # falls and steps are looked for every 10 ms of simulated time
        chunk_steps = max(int(0.01e9 // dt_ns), 1)
        wall_began = time.perf_counter()
        while self._time_ns + dt_ns <= now:
            steps = min(chunk_steps, (now - self._time_ns) // dt_ns)
            if self._time_ns < ramp_end_ns:
                steps = 1  # a stiffness ramp moves every step
                self._apply_stiffness(self._time_ns)
            if self._pushes:
                steps = self._apply_pushes(int(steps), dt_ns)
            self._mujoco.mj_step(self.mj_model, self.mj_data, nstep=int(steps))
            self._time_ns += int(steps) * dt_ns
            self._steps += int(steps)
            self._update_thermals(int(steps) * dt_ns * 1e-9)
            self._check_fall()
            self._update_stance()
        self._wall_s += time.perf_counter() - wall_began

    def _apply_stiffness(self, now_ns: int) -> None:
        start, end, start_ns, end_ns = self._stiffness_ramp
        share = 1.0 if now_ns >= end_ns else (now_ns - start_ns) / (end_ns - start_ns)
        self._stiffness = start + (end - start) * share
        # stiffness is the share of the current limit a joint may use, and a hot motor keeps less
        limit_nm = self._stiffness * self._current_shares * self._torque_limit_nm
        self.mj_model.jnt_actfrcrange[self._actuated_joint_ids, 0] = -limit_nm
        self.mj_model.jnt_actfrcrange[self._actuated_joint_ids, 1] = limit_nm
        # a driven motor brakes by its back-EMF; with its driver off (stiffness 0) it is free
        self.mj_data.ctrl[self._dampers] = 1.0 if self._stiffness > 0.0 else 0.0

    def _update_thermals(self, dt_s: float) -> None:
        """Heat the motors by the torques they apply over ``dt_s``, lower a hot motor's
        current limit and report a joint turning hot."""
        self.thermals.step(self.mj_data.qfrc_actuator[self._actuated_dofs], dt_s)
        shares = self.thermals.current_shares()
        if not np.array_equal(shares, self._current_shares):
            self._current_shares = shares
            self._apply_stiffness(self._time_ns)
        for motor, state in enumerate(self.thermals.states().tolist()):
            if state >= HOT_TEMPERATURE_STATE and motor not in self._hot_reported:
                self._hot_reported.add(motor)
                name = JOINT_NAMES[self._actuated[motor]]
                temperature_c = self.thermals.temperatures_c[motor]
                self._events.append(RobotEvent(self._time_ns, "hot_joint", f"joint {name} is {temperature_state_name(state)} ({temperature_c:.0f} deg C)"))
            elif state < HOT_TEMPERATURE_STATE:
                self._hot_reported.discard(motor)

    def _temperatures_c(self) -> np.ndarray:
        """Each joint's motor temperature, JOINT_NAMES order [deg C]."""
        temperatures = np.full(len(JOINT_NAMES), self.thermals.ambient_c)
        temperatures[self._actuated] = self.thermals.temperatures_c
        left, right = self._coupling
        temperatures[right] = temperatures[left]
        return temperatures

    def _apply_pushes(self, steps: int, dt_ns: int) -> int:
        """Set the torso's external force for the next steps, and how many steps that force
        holds (a chunk ends where a push begins or ends)."""
        now = self._time_ns
        force = np.zeros(3)
        for i, (push, start_ns, end_ns) in enumerate(self._pushes):
            if start_ns <= now < end_ns:
                force += push.force_n()
                if i not in self._pushes_reported:
                    self._pushes_reported.add(i)
                    self._events.append(
                        RobotEvent(
                            now,
                            "push",
                            f"pushed: {push.impulse_n_s:g} N s at {math.degrees(push.direction_rad):.0f} deg from X_W over {push.duration_s * 1e3:.0f} ms",
                        )
                    )
            for boundary_ns in (start_ns, end_ns):
                if boundary_ns > now:
                    steps = min(steps, max((boundary_ns - now) // dt_ns, 1))
        self.mj_data.xfrc_applied[self._torso_body, :3] = force
        return steps

    def _check_fall(self) -> None:
        if self._fallen:
            return
        tilt_rad = math.acos(float(np.clip(self._torso_rotation()[2, 2], -1.0, 1.0)))
        height_m = float(self.mj_data.xpos[self._torso_body][2])
        if tilt_rad > self.fall_tilt_rad or height_m < self.fall_height_m:
            self._fallen = True
            self._events.append(
                RobotEvent(
                    self._time_ns,
                    "fallen",
                    f"fallen: torso tilted {math.degrees(tilt_rad):.0f} deg, "
                    f"{height_m * 100:.0f} cm above the floor (limits {math.degrees(self.fall_tilt_rad):.0f} deg, "
                    f"{self.fall_height_m * 100:.0f} cm)",
                )
            )

    def _update_stance(self) -> None:
        """The swing foot becomes the stance once, having been clear of the floor, it bears
        the robot."""
        swing = "right" if self._stance == "left" else "left"
        if not self._swing_stepped:
            self._swing_stepped = self._lowest_corner_m(self._sole_geom_of[swing]) > self.lift_off_height_m
            return
        contacts = self._contacts()
        total_n = contacts.normal_force_n("left") + contacts.normal_force_n("right")
        if total_n > 0.0 and contacts.normal_force_n(swing) >= self.stance_load_share * total_n:
            self._stance, self._swing_stepped = swing, False

    def _place(self, joints_rad: np.ndarray, stance: str, transform_stance_sole_to_world: np.ndarray) -> None:
        """Put the robot at rest in ``joints_rad`` with its ``stance`` sole at that floor pose,
        lowered until its lowest sole corner touches the floor, and command that posture."""
        mujoco, m, d = self._mujoco, self.mj_model, self.mj_data
        joints_rad = self._guard(joints_rad).positions_rad
        left, right = self._coupling
        joints_rad[right] = joints_rad[left]
        q = self._placement_model.configuration_from_stance(stance, transform_stance_sole_to_world, joints_rad)
        mujoco.mj_resetData(m, d)
        d.qpos[:3] = q[:3]
        d.qpos[3:7] = (q[6], q[3], q[4], q[5])  # pinocchio (x, y, z, w) to MuJoCo (w, x, y, z)
        d.qpos[self._qpos_index] = joints_rad
        mujoco.mj_kinematics(m, d)
        lowest_m = min(self._lowest_corner_m(geom) for geom in self._sole_geoms)
        d.qpos[2] -= lowest_m
        mujoco.mj_forward(m, d)
        self._set_targets(joints_rad)
        self.mj_data.ctrl[self._dampers] = 1.0 if self._stiffness > 0.0 else 0.0  # the reset zeroed them
        self._stance, self._swing_stepped = stance, False

    def _lowest_corner_m(self, geom: int) -> float:
        """Height of the lowest corner of box ``geom`` [m], after kinematics."""
        d = self.mj_data
        half = self.mj_model.geom_size[geom]
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
        return float((d.geom_xpos[geom] + corners @ d.geom_xmat[geom].reshape(3, 3).T)[:, 2].min())

    def _set_targets(self, targets_rad: np.ndarray) -> None:
        targets = np.array(targets_rad, dtype=float)
        # one motor drives both hip yaw-pitch joints; LHipYawPitch wins, as on NAO
        left, right = self._coupling
        targets[right] = targets[left]
        self._targets = self._guard(targets).positions_rad
        self.mj_data.ctrl[self._servos] = self._targets[self._actuated]

    def _joints(self) -> np.ndarray:
        return self.mj_data.qpos[self._qpos_index].copy()

    def _torso_rotation(self) -> np.ndarray:
        return self.mj_data.xmat[self._torso_body].reshape(3, 3).copy()

    def _sole_transform(self, side: str) -> np.ndarray:
        site = self._sole_sites[side]
        transform = np.eye(4)
        transform[:3, :3] = self.mj_data.site_xmat[site].reshape(3, 3)
        transform[:3, 3] = self.mj_data.site_xpos[site]
        return transform

    def _loaded_side(self) -> str:
        """The side bearing more weight; the lower sole when neither touches the floor."""
        contacts = self.sole_contacts()
        left_n, right_n = contacts.normal_force_n("left"), contacts.normal_force_n("right")
        if max(left_n, right_n) > 1e-6:
            return "left" if left_n >= right_n else "right"
        return "left" if self._sole_transform("left")[2, 3] <= self._sole_transform("right")[2, 3] else "right"
