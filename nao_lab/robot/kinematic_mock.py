"""A kinematic NAO: joints follow their targets through a first-order servo, the stance sole
is pinned to the world, and the support switches when the swing sole reaches the floor.

It is a product feature (rehearse a trial without a robot) and the robot of the tests. To
make the open-loop baseline drift the way a real NAO does, it carries seeded disturbances:
a systematic shortfall of every step (compliance and slip), random slip at each landing,
and encoder noise. It publishes the true world state, which the controller never reads.

Time: the mock integrates lazily up to its clock's ``now_ns()`` whenever it is read or
commanded, in substeps, so it works with a simulated clock (simulations, tests) and a
monotonic one (live rehearsal, the NAOqi emulator) alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_lab.clock import Clock
from nao_lab.control.ik import StanceIK
from nao_lab.control.safety import TargetGuard
from nao_lab.errors import NaoLabError, UnknownJointError
from nao_lab.math.rotations import planar_pose, planar_transform
from nao_lab.model.joints import HIP_COUPLING, OTHER_SIDE, joint_index
from nao_lab.model.nao_model import SOLE_FRAMES, NaoModel
from nao_lab.model.output_names import OUTPUT_NAMES
from nao_lab.robot.robot import JointState, Robot, RobotEvent, RobotInfo
from nao_lab.world import WorldState


@dataclass(frozen=True)
class MockDisturbances:
    """Seeded disturbances of the kinematic mock.

    Attributes:
        step_shortfall: Fraction of each step's forward length lost at landing (the whole
            robot slides back with the landing foot) [-].
        landing_slip_sigma_m: Random slip of the landing foot, per axis x and y [m].
        landing_slip_yaw_sigma_rad: Random yaw slip of the landing foot [rad].
        encoder_noise_sigma_rad: Noise on every joint reading [rad].
        seed: Seed of the random generator.
    """

    step_shortfall: float = 0.15
    landing_slip_sigma_m: float = 0.002
    landing_slip_yaw_sigma_rad: float = math.radians(0.5)
    encoder_noise_sigma_rad: float = math.radians(0.1)
    seed: int = 0

    @classmethod
    def none(cls) -> "MockDisturbances":
        """No disturbance at all: the ideal robot."""
        return cls(0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Landing:
    """A support switch: the ``side`` sole landed and now bears the robot.

    Attributes:
        stamp_ns: When it landed [ns].
        side: The foot that landed.
        x_m, y_m, yaw_rad: Its true pose on the floor after slip.
    """

    stamp_ns: int
    side: str
    x_m: float
    y_m: float
    yaw_rad: float


class KinematicMockRobot(Robot):
    """The kinematic mock NAO (also a WorldStateProvider).

    Args:
        model: Robot model (the mock uses its own pinocchio data: give it its own model).
        clock: The run's clock.
        initial_joints_rad: Initial joint angles, JOINT_NAMES order.
        stance: Initial stance side.
        transform_stance_sole_to_world: Initial pose of the stance sole (on the floor).
        servo_time_constant_s: Time constant of each joint's first-order servo [s].
        disturbances: Seeded disturbances.
        substep_s: Integration substep [s].
        contact_height_m: A descending swing sole this close to the floor lands [m].
        lift_height_m: A swing sole must rise this high before it can land again [m].
    """

    def __init__(
        self,
        model: NaoModel,
        clock: Clock,
        initial_joints_rad: np.ndarray,
        stance: str,
        transform_stance_sole_to_world: np.ndarray,
        servo_time_constant_s: float = 0.03,
        disturbances: MockDisturbances | None = None,
        substep_s: float = 0.002,
        contact_height_m: float = 0.001,
        lift_height_m: float = 0.005,
    ):
        if servo_time_constant_s <= 0:
            raise NaoLabError(f"servo_time_constant_s must be > 0, got {servo_time_constant_s}")
        self.model = model
        self.clock = clock
        self.servo_time_constant_s = servo_time_constant_s
        self.disturbances = disturbances or MockDisturbances()
        self.substep_s = substep_s
        self.contact_height_m = contact_height_m
        self.lift_height_m = lift_height_m
        self._rng = np.random.default_rng(self.disturbances.seed)
        self._joints = np.array(initial_joints_rad, dtype=float)
        self._targets = self._joints.copy()
        self._stance = stance
        x, y, yaw = planar_pose(transform_stance_sole_to_world)
        self._stance_pose = planar_transform(x, y, yaw)
        self._lifted = False
        self._time_ns = clock.now_ns()
        self._stiffness = 1.0
        self._connected = False
        self._events: list[RobotEvent] = []
        self.landings: list[Landing] = []
        self._guard = TargetGuard(model.joint_names, model.lower_rad, model.upper_rad)
        self._guard.reset(self._joints)
        self._coupling = tuple(joint_index(n) for n in HIP_COUPLING)
        self._stand_ik: StanceIK | None = None

    # ------------------------------------------------------------------ Robot
    @property
    def joint_names(self) -> tuple[str, ...]:  # noqa: D102
        return self.model.joint_names

    def connect(self) -> None:  # noqa: D102
        self._connected = True

    def close(self) -> None:  # noqa: D102
        # a kinematic robot cannot fall; closing keeps its stiffness and posture as they are
        self._connected = False

    def read_joint_state(self) -> JointState:  # noqa: D102
        self._advance()
        noise = self._rng.normal(0.0, self.disturbances.encoder_noise_sigma_rad, self._joints.shape)
        return JointState(self._time_ns, self.joint_names, self._joints + noise)

    def send_joint_targets(self, names: tuple[str, ...], positions_rad: np.ndarray) -> None:  # noqa: D102
        self._advance()
        targets = self._targets.copy()
        for name, value in zip(names, np.asarray(positions_rad, dtype=float)):
            if name not in self.model.joint_names:
                raise UnknownJointError(name, self.model.joint_names)
            targets[joint_index(name)] = value
        # one motor drives both hip yaw-pitch joints; LHipYawPitch wins, as on NAO
        left, right = self._coupling
        targets[right] = targets[left]
        self._targets = self._guard(targets).positions_rad

    def set_stiffness(self, stiffness: float, duration_s: float) -> None:  # noqa: D102
        self._advance()
        self._stiffness = float(np.clip(stiffness, 0.0, 1.0))
        if self._stiffness == 0.0:
            self._events.append(RobotEvent(self._time_ns, "fallen", "stiffness dropped to 0 while standing"))

    def stand(self) -> None:
        """A stable stand in double support, like a safe stop on a real NAO.

        The swing sole comes straight down onto the floor, flat, where it is; the torso,
        upright and at its height, moves over the middle of the two feet. The servos then
        take the robot there. If that posture is out of reach, the robot holds still.
        """
        self._advance()
        if self._stand_ik is None:
            self._stand_ik = StanceIK(self.model, tolerance=1e-6, max_iterations=50)
        ik = self._stand_ik
        q = self.model.configuration_from_stance(self._stance, self._stance_pose, self._joints)
        h = ik.outputs.values(q, self._stance)
        names = {name: i for i, name in enumerate(OUTPUT_NAMES)}
        stance_x, stance_y = self._stance_pose[0, 3], self._stance_pose[1, 3]
        swing_x, swing_y = stance_x + h[names["x_sw"]], h[names["y_sw"]]
        h[names["z_sw"]] = h[names["roll_sw"]] = h[names["pitch_sw"]] = 0.0
        h[names["x_b"]], h[names["y_b"]] = 0.5 * (stance_x + swing_x), 0.5 * (stance_y + swing_y)
        h[names["roll_b"]] = h[names["pitch_b"]] = 0.0
        result = ik.solve(h, self._stance, self._stance_pose, self._joints)
        self._targets = self._guard(result.joint_positions_rad if result.converged else self._joints.copy()).positions_rad

    def info(self) -> RobotInfo:  # noqa: D102
        return RobotInfo(backend="kinematic", body_id="kinematic-mock", version=f"nao-lab kinematic mock ({self.model.params.version})")

    def poll_events(self) -> list[RobotEvent]:  # noqa: D102
        events, self._events = self._events, []
        return events

    def world_state_provider(self) -> "KinematicMockRobot":  # noqa: D102
        return self

    # ------------------------------------------------------------------ world
    @property
    def stance(self) -> str:
        """The foot pinned to the floor."""
        return self._stance

    def world_state(self) -> WorldState:
        """The true world state now."""
        self._advance()
        q = self.model.configuration_from_stance(self._stance, self._stance_pose, self._joints)
        self.model.forward_kinematics(q)
        return WorldState(
            stamp_ns=self._time_ns,
            transform_torso_to_world=self.model.frame_transform("torso").copy(),
            transform_left_sole_to_world=self.model.frame_transform(SOLE_FRAMES["left"]).copy(),
            transform_right_sole_to_world=self.model.frame_transform(SOLE_FRAMES["right"]).copy(),
            stance=self._stance,
        )

    def true_joint_positions(self) -> np.ndarray:
        """Joint angles without encoder noise [rad] (ground truth, for scoring)."""
        self._advance()
        return self._joints.copy()

    # ------------------------------------------------------------------ integration
    def _advance(self) -> None:
        now = self.clock.now_ns()
        while self._time_ns < now:
            dt_ns = min(int(self.substep_s * 1e9), now - self._time_ns)
            self._step(dt_ns * 1e-9)
            self._time_ns += dt_ns

    def _step(self, dt_s: float) -> None:
        if self._stiffness > 0.0:
            gain = 1.0 - math.exp(-dt_s / self.servo_time_constant_s)
            max_step = self.model.velocity_limit_rad_s * dt_s
            self._joints += np.clip(gain * (self._targets - self._joints), -max_step, max_step)
        swing = OTHER_SIDE[self._stance]
        swing_sole = self.model.transform_sole_to_torso(swing, self._joints)
        stance_sole = self.model.frame_transform(SOLE_FRAMES[self._stance])
        height = (self._stance_pose @ np.linalg.inv(stance_sole) @ swing_sole)[2, 3]
        if height > self.lift_height_m:
            self._lifted = True
        elif self._lifted and height <= self.contact_height_m:
            self._land(swing, self._stance_pose @ np.linalg.inv(stance_sole) @ swing_sole)

    def _land(self, side: str, transform_swing_sole_to_world: np.ndarray) -> None:
        x, y, yaw = planar_pose(transform_swing_sole_to_world)
        old_x = self._stance_pose[0, 3]
        d = self.disturbances
        x -= d.step_shortfall * (x - old_x)
        x += self._rng.normal(0.0, d.landing_slip_sigma_m)
        y += self._rng.normal(0.0, d.landing_slip_sigma_m)
        yaw += self._rng.normal(0.0, d.landing_slip_yaw_sigma_rad)
        self._stance = side
        self._stance_pose = planar_transform(x, y, yaw)
        self._lifted = False
        self.landings.append(Landing(self._time_ns, side, x, y, yaw))


def kinematic_mock_at_start(loaded, clock: Clock, seed: int | None = None) -> KinematicMockRobot:
    """The kinematic mock in the start posture of a config's trial, on ``clock``.

    The stance sole stands where x_b(0) = x_d(0) + the initial error puts it (see
    :func:`nao_lab.control.position_controller.start_posture`); the mock's settings and
    seeded disturbances come from the config.

    Args:
        loaded: The experiment config (a :class:`nao_lab.config.LoadedConfig`).
        clock: The run's clock.
        seed: Seed of the disturbances; the config's trial seed when None.
    """
    from nao_lab.control.position_controller import start_posture
    from nao_lab.model.params import robot_params

    cfg = loaded.config
    params = robot_params(cfg.robot.version)
    joints_rad, transform_stance_sole_to_world = start_posture(NaoModel(params), loaded.gait, loaded.xd, cfg.initial_error_m, loaded.gait.stance)
    return KinematicMockRobot(
        NaoModel(params), clock, joints_rad, loaded.gait.stance, transform_stance_sole_to_world,
        servo_time_constant_s=cfg.mock.servo_time_constant_s,
        disturbances=loaded.mock_disturbances(cfg.trial.seed if seed is None else seed),
    )  # fmt: skip
