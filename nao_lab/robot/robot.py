"""The Robot interface that every backend implements (kinematic mock, MuJoCo, NAOqi).

A backend is a small hardware seam of seven methods: connect and close, read the sensors,
command joint targets (and stiffness), stand, tell what it is, and report its own events. What
it reads besides the joints is declared once, in its :class:`Capabilities`; the ground truth
of a simulated world comes through a separate provider (:mod:`nao_lab.world`), never through
this seam. A robot behind a link (NAOqi) also offers :class:`RobotLink`. A backend knows
nothing of vision or control. Joint names are NAOqi names; angles are radians.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class JointState:
    """Measured joint angles at one instant, with the body sensors read together with them.

    Attributes:
        stamp_ns: Time the angles were measured [ns], on the run's clock.
        names: NAOqi joint names.
        positions_rad: Measured angles [rad], in the order of ``names``.
        torso_angles_rad: The inertial unit's (AngleX, AngleY) [rad]: the torso's roll and
            pitch from vertical (NAOqi's InertialSensor keys); None when not read.
        foot_weight_kg: The foot pressure sensors' (left, right) total weight [kg]
            (NAOqi's FSR TotalWeight keys); None when not read.
        temperatures_c: Each joint motor's temperature [deg C], in the order of ``names``
            (NAOqi's Temperature/Sensor keys); None when not read.
        stiffness: The legs' lowest stiffness (0..1); None when not read (see
            :meth:`Robot.read`), or when the robot does not tell.
    """

    stamp_ns: int
    names: tuple[str, ...]
    positions_rad: np.ndarray
    torso_angles_rad: tuple[float, float] | None = None
    foot_weight_kg: tuple[float, float] | None = None
    temperatures_c: tuple[float, ...] | None = None
    stiffness: float | None = None


@dataclass(frozen=True)
class RobotEvent:
    """Something the robot reported on its own, such as a fall.

    Attributes:
        stamp_ns: When it happened [ns].
        kind: "falling", "fallen", "link_lost", "hot_joint" or (a simulated robot) "push".
        message: Human-readable detail.
    """

    stamp_ns: int
    kind: str
    message: str


#: :attr:`RobotInfo.landing` of a robot without foot pressure sensors: today's kinematic test.
LANDING_BY_KINEMATICS = "kinematics alone (no foot contact sensed)"
#: ... and of one that reads them (its own FSR, or a simulator's contact forces).
LANDING_BY_FSR = "kinematics, and the FSR totals: a landing counts once the weight has moved"


@dataclass(frozen=True)
class RobotInfo:
    """What a trial log records about the robot.

    Attributes:
        backend: Backend name ("kinematic", "mujoco", "naoqi").
        body_id: Robot body identifier (a serial number on a real NAO).
        version: Robot or simulator software version.
        battery_percent: Battery charge [%], or None when not applicable.
        temperatures_c: Joint temperatures [deg C] by NAOqi name.
        temperature_states: Joint temperature states (0 regular, 1 hot, 2 very hot,
            3 critically hot) by NAOqi name.
        fall_manager_on: Whether NAO's fall manager is on (None: not applicable, or unknown).
        emulated: Whether the robot is an emulated NAO that says so (``nao-lab fake-naoqi``),
            not a real one.
        landing: How a trial judges this robot's landings: by the kinematics alone (no foot
            pressure sensors), or also by the feet's FSR totals (a landing counts once the
            weight has moved; see :mod:`nao_lab.estimation.weight_shift`).
    """

    backend: str
    body_id: str
    version: str
    battery_percent: float | None = None
    temperatures_c: dict[str, float] = field(default_factory=dict)
    temperature_states: dict[str, int] = field(default_factory=dict)
    fall_manager_on: bool | None = None
    emulated: bool = False
    landing: str = LANDING_BY_KINEMATICS


@dataclass(frozen=True)
class Capabilities:
    """What a robot reads besides its joint angles, declared once by each backend.

    Attributes:
        foot_contact: Its FSR totals measure its soles' contact with the floor (NAO's sensors,
            a simulator's contact forces): a trial then counts a landing only once the weight
            has moved (:mod:`nao_lab.estimation.weight_shift`). Without (a model of the
            weight's share, no sensors), the kinematics alone judge a landing.
        inertial_unit: Its readings carry the torso's roll and pitch.
        temperatures: It reports its joint motors' temperatures (in its readings, or in its
            info and its hot-joint events).
    """

    foot_contact: bool = False
    inertial_unit: bool = False
    temperatures: bool = False

    @property
    def landing(self) -> str:
        """How a trial judges this robot's landings, in words (its info's ``landing``)."""
        return LANDING_BY_FSR if self.foot_contact else LANDING_BY_KINEMATICS


class Robot(abc.ABC):
    """A NAO, real or simulated: seven methods, and what it reads declared in :attr:`capabilities`.

    Use it as a context manager: ``with robot: ...`` connects and always closes. ``close``
    is idempotent and never drops stiffness while the robot stands.

    Attributes:
        joint_names: NAOqi names of the joints this backend reads and commands.
        capabilities: What it reads besides the joints.
    """

    joint_names: tuple[str, ...]
    capabilities: Capabilities = Capabilities()

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the link to the robot. Raises RobotConnectionError when it cannot."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the link. Idempotent; never drops stiffness while standing."""

    @abc.abstractmethod
    def read(self, stiffness: bool = False) -> JointState:
        """The measured joint angles, stamped with their measurement time, and the body
        sensors of its :attr:`capabilities`.

        Args:
            stiffness: Read the legs' stiffness too (:attr:`JointState.stiffness`): a further
                call over a link, so only where it is needed (the standing checks).
        """

    @abc.abstractmethod
    def command(self, names: tuple[str, ...] = (), positions_rad: np.ndarray | tuple = (), *, stiffness: float | None = None, ramp_s: float = 0.0) -> None:
        """Command joint targets [rad] for the named joints (non-blocking).

        Args:
            names: NAOqi joint names (none: no targets).
            positions_rad: Their targets [rad].
            stiffness: First ramp every joint's stiffness (torque limit, 0..1) to this, over
                ``ramp_s`` [s]; a NAO's ramp blocks until it is done.
            ramp_s: The stiffness ramp's duration [s].
        """

    @abc.abstractmethod
    def stand(self, start: bool = False) -> list[str]:
        """Bring the robot to a stable stand with stiffness on (the safe stop).

        Args:
            start: The robot's own start before a trial instead: the checks it can make,
                stiffness on, and standing where its start stands it (a NAO's wake-up);
                nothing moves before the checks pass.

        Returns:
            What was done, one line each, for the trial's log.

        Raises:
            NaoLabError: (``start``) The robot may not start as it is (the message says why
                and what to do).
        """

    @abc.abstractmethod
    def info(self) -> RobotInfo:
        """Robot information for the trial metadata."""

    @abc.abstractmethod
    def events(self) -> list[RobotEvent]:
        """Events (falls, a lost link, a hot joint) since the last call; [] when there were none."""

    @property
    def landing(self) -> str:
        """How a trial judges this robot's landings, in words (its info's ``landing``)."""
        return self.capabilities.landing

    def __enter__(self) -> Robot:
        self.connect()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class RobotLink(abc.ABC):
    """What a robot behind a link (NAOqi) offers besides the :class:`Robot` seam."""

    @abc.abstractmethod
    def request_state(self) -> None:
        """Start reading the sensors now, for the next :meth:`Robot.read`: the loop asks a few
        milliseconds before its tick, so that the tick collects a reply that has arrived."""

    @abc.abstractmethod
    def drain_call_records(self) -> list:
        """SDK calls made since the last call, with their latency.

        Each record has ``stamp_ns``, ``method``, ``latency_s`` and ``ok``.
        """
