"""The Robot interface that every backend implements (kinematic mock, MuJoCo, NAOqi).

A backend is a small hardware seam: it reads joint angles, takes joint targets, manages
stiffness, and can bring the robot to a stable stand. It knows nothing of vision or control.
Joint names are NAOqi names; angles are radians.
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
    """

    stamp_ns: int
    names: tuple[str, ...]
    positions_rad: np.ndarray
    torso_angles_rad: tuple[float, float] | None = None
    foot_weight_kg: tuple[float, float] | None = None
    temperatures_c: tuple[float, ...] | None = None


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


class Robot(abc.ABC):
    """A NAO, real or simulated.

    Use it as a context manager: ``with robot: ...`` connects and always closes. ``close``
    is idempotent and never drops stiffness while the robot stands.
    """

    #: Whether the FSR totals it reads measure its soles' contact with the floor (NAO's
    #: sensors, a simulator's contact forces): a trial then counts a landing only once the
    #: weight has moved (:mod:`nao_lab.estimation.weight_shift`). Without (a model of the
    #: weight's share, no sensors), the kinematics alone judge a landing.
    reads_foot_contact: bool = False

    @property
    def landing(self) -> str:
        """How a trial judges this robot's landings, in words (its info's ``landing``)."""
        return LANDING_BY_FSR if self.reads_foot_contact else LANDING_BY_KINEMATICS

    @property
    @abc.abstractmethod
    def joint_names(self) -> tuple[str, ...]:
        """NAOqi names of the joints this backend reads and commands."""

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the link to the robot. Raises RobotConnectionError when it cannot."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the link. Idempotent; never drops stiffness while standing."""

    @abc.abstractmethod
    def read_joint_state(self) -> JointState:
        """The measured joint angles, stamped with their measurement time."""

    @abc.abstractmethod
    def send_joint_targets(self, names: tuple[str, ...], positions_rad: np.ndarray) -> None:
        """Command joint targets [rad] for the named joints. Non-blocking."""

    @abc.abstractmethod
    def set_stiffness(self, stiffness: float, duration_s: float) -> None:
        """Ramp every joint's stiffness (torque limit, 0..1) to ``stiffness`` over ``duration_s``."""

    def read_stiffness(self) -> float | None:
        """The legs' lowest stiffness (0..1) as the robot reports it; None when it does not tell."""
        return None

    @abc.abstractmethod
    def stand(self) -> None:
        """Bring the robot to a stable stand with stiffness on (the safe stop)."""

    @abc.abstractmethod
    def info(self) -> RobotInfo:
        """Robot information for the trial metadata."""

    def poll_events(self) -> list[RobotEvent]:
        """Events (falls, lost link) since the last call. Backends without events return []."""
        return []

    def request_state(self) -> None:  # noqa: B027 - an optional hook: backends that read synchronously do nothing
        """Start reading the sensors now, for the next :meth:`read_joint_state`.

        A backend behind a link (NAOqi) starts its read here, a few milliseconds before the
        tick, so that the tick collects a reply that has arrived; the others read at once.
        """

    def start_up(self) -> list[str]:
        """Make the robot ready to move before a trial: the checks the backend can make,
        stiffness on, standing. Returns what was done, one line each, for the trial's log.

        The default ramps stiffness on over a second.

        Raises:
            NaoLabError: The robot may not start as it is (the message says why and what to do).
        """
        self.set_stiffness(1.0, 1.0)
        return ["stiffness on"]

    def drain_call_records(self) -> list:
        """SDK calls made since the last call, with their latency (NAOqi); [] for simulators.

        Each record has ``stamp_ns``, ``method``, ``latency_s`` and ``ok``.
        """
        return []

    def __enter__(self) -> Robot:
        self.connect()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
