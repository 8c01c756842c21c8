"""A NAOqi emulator: ALMotion, ALMemory, ALBattery, ... as real qi services on loopback.

The emulator lets the NAOqi backend be tested over the real qi protocol and lets a lab rehearse
a trial without a robot (``nao-lab fake-naoqi``). It is backed by any :class:`Robot` (the
kinematic mock, later the physics simulator), which it runs forward in real time in its own
thread, and it starts and behaves like a NAO that has just booted:

- the robot stands in StandInit with its joints free (stiffness 0), the fall manager on,
  Autonomous Life "solitary"; ``ALRobotPosture`` tells the posture it stands in;
- ``ALMotion.setAngles`` is non-blocking; every ALMotion cycle (20 ms) each joint moves toward
  its target by at most ``fraction * max speed * cycle``;
- ``ALMotion.getAngles(names, True)`` returns the backing robot's measured angles, ``False``
  the last command;
- ALMemory publishes, every cycle, each joint's sensor, command and stiffness, the inertial
  unit's AngleX/AngleY, the feet's FSR totals and the battery charge; over a backing robot
  that reads its motors' temperatures (the physics NAO), each joint's
  ``Temperature/Sensor/Value`` and its ``Status`` too (a joint whose temperature
  ``NaoLabEmulator.setJointTemperature`` injected keeps the injected one);
- stiffness gates motion: a joint at stiffness 0 does not move;
- LHipYawPitch and RHipYawPitch are one motor; LHipYawPitch wins a conflict;
- a fall (the inertial unit's tilt beyond a threshold, the backing robot's report, or
  ``NaoLabEmulator.simulateFall``) raises ``ALMotion/RobotIsFalling`` and ``robotHasFallen``
  and, like the fall manager, stops motion and turns stiffness off, unless a client turned the
  fall manager off;
- ``NaoLabWorld.worldState()`` publishes the backing robot's ground truth, for the synthetic
  camera on the client side;
- ``NaoLabEmulator`` is the rehearsal and test hook: received commands, fault injection (hot
  joints, falls, toppling, slow replies, a stalled link), the world's reset;
- one world per trial: when the last client disconnects after it moved the robot, the
  emulator puts a fresh robot in StandInit (from its robot factory), unless told to keep the
  world. Clients are seen by polling the established TCP connections to the emulator's port
  (``/proc/net/tcp`` and ``/proc/net/tcp6``: Linux; elsewhere the world is never reset).

The services are :mod:`nao_lab.naoqi.services`; the emulator in a child process and the
client of its control service are :mod:`nao_lab.naoqi.emulator_process` (both re-exported
here). qi is imported when the emulator starts, never at import.
"""

from __future__ import annotations

import errno
import ipaddress
import logging
import math
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from nao_lab.clock import Clock, MonotonicClock
from nao_lab.errors import ConfigError, RobotConnectionError
from nao_lab.math.rotations import rpy_from_matrix
from nao_lab.model.joints import HIP_COUPLING, JOINT_NAMES
from nao_lab.model.motor_model import temperature_state
from nao_lab.model.params import robot_params
from nao_lab.model.postures import stand_init_joints
from nao_lab.naoqi import names as names_
from nao_lab.naoqi.emulator_process import FakeNaoqiControl, FakeNaoqiProcess
from nao_lab.naoqi.qi_sdk import load_qi
from nao_lab.naoqi.services import (
    CHAINS,
    CONTROL_SERVICE,
    EMULATOR_VERSION,
    HANDS,
    LIFE_AT_BOOT,
    AutonomousLifeService,
    BatteryService,
    ControlService,
    DcmService,
    MemoryService,
    MotionService,
    PostureService,
    ReceivedCommand,
    SystemService,
    WorldService,
    broadcast,
)
from nao_lab.naoqi.wire import WORLD_SERVICE
from nao_lab.robot.robot import Robot
from nao_lab.world import WorldState, WorldStateProvider

__all__ = [
    "CONTROL_SERVICE",
    "EMULATOR_VERSION",
    "ConnectionEvent",
    "FakeNaoqi",
    "FakeNaoqiControl",
    "FakeNaoqiProcess",
    "ReceivedCommand",
    "established_clients",
]

_LOG = logging.getLogger(__name__)

#: A robot tilted more than this from vertical does not stand (ALRobotPosture) [rad].
STANDING_TILT_RAD = math.radians(25.0)

#: ALRobotPosture recognises StandInit while every joint is this close to it [rad].
POSTURE_TOLERANCE_RAD = math.radians(8.0)

#: How often the emulator looks at its clients' connections [s] (20 Hz).
CLIENT_POLL_S = 0.05

#: The connection table is read at least this often, even when no socket of the emulator
#: opened or closed [s].
CONNECTION_TABLE_PERIOD_S = 1.0


@dataclass(frozen=True)
class ConnectionEvent:
    """A client connected to or disconnected from the emulator.

    Attributes:
        kind: "connected" or "disconnected".
        address: The client's address, ``HOST:PORT`` (``[HOST]:PORT`` for IPv6).
        clients: Clients connected after the event.
        world_reset: The last client left after the world was used, and the world was reset
            to its start.
        world_kept: The last client left after the world was used, and the world was kept
            (``keep_world``).
    """

    kind: str
    address: str
    clients: int
    world_reset: bool = False
    world_kept: bool = False


class _Ramp:
    """A linear ramp of one value from ``start`` at ``start_s`` to ``end`` at ``end_s``."""

    def __init__(self, start: float, end: float, start_s: float, end_s: float):
        self.start, self.end, self.start_s, self.end_s = start, end, start_s, end_s

    def at(self, now_s: float) -> float:
        if now_s >= self.end_s or self.end_s <= self.start_s:
            return self.end
        alpha = max(0.0, (now_s - self.start_s) / (self.end_s - self.start_s))
        return self.start + alpha * (self.end - self.start)


#: A posture is reached when every joint is this close to it [rad] ...
POSTURE_REACHED_RAD = 0.01
#: ... or within this of it and at rest (moving less than POSTURE_AT_REST_RAD a cycle for
#: POSTURE_REST_CYCLES cycles): a servo under load settles a little off its target.
POSTURE_NEAR_RAD = 0.05
POSTURE_AT_REST_RAD = 2e-4
POSTURE_REST_CYCLES = 5


class _EmulatedBody:
    """The state ALMotion, DCM and ALMemory share for one backing robot; every access holds
    ``lock``. A world reset makes a new one."""

    def __init__(self, robot: Robot, robot_version: str, clock_ns: Callable[[], int]):
        params = robot_params(robot_version)
        self.lock = threading.RLock()
        self.clock_ns = clock_ns
        self.joint_names = tuple(robot.joint_names)
        self.index = {n: i for i, n in enumerate(self.joint_names)}
        self.lower_rad = np.array([params.joint(n).lower_rad for n in self.joint_names])
        self.upper_rad = np.array([params.joint(n).upper_rad for n in self.joint_names])
        self.max_speed_rad_s = np.array([params.joint(n).velocity_limit_rad_s for n in self.joint_names])
        state = robot.read_joint_state()
        self.measured_rad = self._to_own_order(state.names, state.positions_rad)
        self.commanded_rad = self.measured_rad.copy()
        self.target_rad = self.measured_rad.copy()
        self.fraction = np.full(len(self.joint_names), 0.1)
        # DCM timed commands: per joint (start_ms, start_rad, end_ms, end_rad), or None.
        self.dcm_segments: list[tuple[float, float, float, float] | None] = [None] * len(self.joint_names)
        # NAO boots with stiffness 0 (the joints are free).
        self.stiffness = np.zeros(len(self.joint_names))
        self.stiffness_ramps: list[_Ramp | None] = [None] * len(self.joint_names)
        # the hands are not emulated: their opening and stiffness are what was last set
        self.hands = {name: 0.0 for name in HANDS}
        self.hand_stiffness = {name: 0.0 for name in HANDS}
        self.fallen = False
        self.standing_up = False
        self.awake = False
        # The body sensors as last read: (AngleX, AngleY) [rad], its tilt from vertical [rad],
        # the FSR totals (left, right) [kg]; None when the backing robot cannot tell.
        self.torso_angles_rad: tuple[float, float] | None = state.torso_angles_rad
        self.tilt_rad: float | None = None
        self.foot_weight_kg: tuple[float, float] | None = state.foot_weight_kg
        # ALMemory's keys of the joints (sensor, command, stiffness) and of the hands
        self.joint_keys = [
            (names_.joint_position_sensor_key(n), names_.joint_position_actuator_key(n), names_.joint_stiffness_actuator_key(n)) for n in self.joint_names
        ]
        self.hand_keys = {n: (names_.joint_position_sensor_key(n), names_.joint_position_actuator_key(n)) for n in HANDS}
        # ALRobotPosture's StandInit, in the backing robot's joint order.
        stand_init = dict(zip(JOINT_NAMES, stand_init_joints()))
        self.stand_rad = np.array([stand_init.get(n, q) for n, q in zip(self.joint_names, self.measured_rad)])

    def _to_own_order(self, names: tuple[str, ...], values: np.ndarray) -> np.ndarray:
        lookup = dict(zip(names, np.asarray(values, dtype=float)))
        return np.array([lookup[n] for n in self.joint_names], dtype=float)

    def set_stiffness_ramp(self, body_names: tuple[str, ...], stiffness: float, duration_s: float) -> None:
        now_s = self.clock_ns() * 1e-9
        for name in body_names:
            i = self.index.get(name)
            if i is not None:
                self.stiffness_ramps[i] = _Ramp(float(self.stiffness[i]), stiffness, now_s, now_s + duration_s)
            elif name in self.hand_stiffness:
                self.hand_stiffness[name] = stiffness

    def hold_measured(self) -> None:
        """Make the measured pose the command and the target (after postures and falls)."""
        self.commanded_rad = self.measured_rad.copy()
        self.target_rad = self.measured_rad.copy()
        self.dcm_segments = [None] * len(self.joint_names)


class FakeNaoqi:
    """The NAOqi emulator: a standalone qi server with NAOqi's services, backed by a Robot.

    Args:
        robot: The backing robot (connected by the emulator), standing where a NAO waits for
            a trial (see :func:`nao_lab.trial.mock_robot.kinematic_mock_in_stand_init`). Its
            joints are the ones ALMotion commands; other body names (the hands) are accepted
            and ignored.
        world: Ground truth of the backing robot's world, published as ``NaoLabWorld``;
            None on backends without one.
        robot_factory: Makes a fresh backing robot, as ``robot`` was, for a world reset;
            without one the world is never reset. When ``world`` is ``robot`` itself, the
            fresh robot is the fresh world too.
        keep_world: Never reset the world when the last client leaves.
        on_connection: Called with a :class:`ConnectionEvent` for every client that connects
            or disconnects (on the emulator's monitor thread; it must not block).
        host: Address to listen on (loopback by default: the emulator has no authentication).
        port: TCP port; 0 picks a free one (see :attr:`url`).
        cycle_s: The emulated ALMotion cycle [s] (NAO: 20 ms).
        robot_version: Parameter table whose joint limits and speeds the emulator applies.
        body_id: What ALMemory reports as the body ID.
        battery_percent: What ALBattery and ALMemory report [%].
        fall_tilt_rad: Torso tilt from vertical (by the inertial unit) beyond which the fall
            manager triggers [rad].
        wake_up_s: Stiffness ramp of ALMotion.wakeUp [s].
        clock: The emulator's clock; give the backing robot the same one. A MonotonicClock
            by default (UTC-based), so stamps compare across processes on one machine.
        client_poll_s: How often the connections of clients are looked at [s].
        boot_awake: The robot waits awake, stiffness on (a physics robot at stiffness 0
            would slump to the floor before the trial; a NAO that a lab has woken up and
            left standing waits so). Otherwise it boots as NAO does, joints free.

    Raises:
        ConfigError: An argument is out of range.
    """

    def __init__(
        self,
        robot: Robot,
        world: WorldStateProvider | None = None,
        *,
        robot_factory: Callable[[], Robot] | None = None,
        keep_world: bool = False,
        on_connection: Callable[[ConnectionEvent], None] | None = None,
        host: str = "127.0.0.1",
        port: int = names_.DEFAULT_PORT,
        cycle_s: float = names_.ALMOTION_CYCLE_S,
        robot_version: str = "V6",
        body_id: str = "NAOLAB-EMULATOR-0001",
        battery_percent: float = 100.0,
        fall_tilt_rad: float = math.radians(50.0),
        wake_up_s: float = 0.5,
        clock: Clock | None = None,
        client_poll_s: float = CLIENT_POLL_S,
        boot_awake: bool = False,
    ):
        if not 0 <= port <= 65535:
            raise ConfigError(f"port {port} is out of range 0..65535", field="port")
        if not cycle_s > 0.0:
            raise ConfigError(f"cycle must be positive, got {cycle_s} s", field="cycle_s")
        if not client_poll_s > 0.0:
            raise ConfigError(f"client poll period must be positive, got {client_poll_s} s", field="client_poll_s")
        self._robot = robot
        self._world = world
        self._world_is_robot = world is robot
        self._robot_factory = robot_factory
        self.keep_world = bool(keep_world)
        self._on_connection = on_connection
        self._host = host
        self._port = port
        self._cycle_s = float(cycle_s)
        self._client_poll_s = float(client_poll_s)
        self._robot_version = robot_version
        self.body_id = body_id
        self.battery_percent = float(battery_percent)
        self.fall_tilt_rad = float(fall_tilt_rad)
        self.wake_up_s = float(wake_up_s)
        self.boot_awake = bool(boot_awake)
        self._clock = clock if clock is not None else MonotonicClock()
        self._clock_ns = self._clock.now_ns
        #: Whether the emulated fall manager is on (ALMotion.setFallManagerEnabled).
        self.fall_manager_enabled = True
        #: ALAutonomousLife's state.
        self.life_state = LIFE_AT_BOOT
        # The backing robot is not thread-safe: the cycle thread and the qi threads take turns.
        # A world reset swaps robot, world and body under _world_lock, which each cycle holds.
        self._robot_lock = threading.RLock()
        self._world_lock = threading.RLock()
        self._suppress_backing_falls = False
        self._qi: Any = None
        self._session: Any = None
        self._url: str | None = None
        self._body: _EmulatedBody | None = None
        self._memory: MemoryService | None = None
        self._thread: threading.Thread | None = None
        self._monitor: threading.Thread | None = None
        self._stop = threading.Event()
        self._commands_lock = threading.Lock()
        self._commands: list[ReceivedCommand] = []
        # commands that changed the world: whether any since the start or the last reset,
        # and how many ever (a reset is skipped when one arrives while it is decided)
        self._swap_lock = threading.Lock()
        self._world_used = False
        self._commands_seen = 0
        # injected link faults (ALMotion, ALMemory and DCM replies)
        self._delay_lock = threading.Lock()
        self._reply_delay_s = 0.0
        self._next_reply_delays: list[float] = []
        self._stall_until_s = -math.inf
        # joints whose temperature was injected: the backing robot's no longer overwrites it
        self._injected_temperatures: set[str] = set()
        self.cycle_overruns = 0
        self.world_resets = 0

    # ----------------------------------------------------------------- lifecycle

    @property
    def url(self) -> str:
        """The address clients connect to, ``tcp://HOST:PORT`` (valid once started)."""
        if self._url is None:
            raise RuntimeError("the emulator is not started")
        return self._url

    def start(self) -> str:
        """Boot the backing robot, listen, register the services, start the cycle and the
        client monitor.

        Returns:
            The URL the emulator listens on.

        Raises:
            MissingDependencyError: qi is not installed.
            RobotConnectionError: The address cannot be listened on (for instance, in use).
        """
        qi = load_qi()
        self._qi = qi
        self._body = self._boot(self._robot)
        listen_url = f"tcp://{self._host}:{self._port}"
        try:
            _probe_listen(self._host, self._port)
        except RobotConnectionError:
            self._robot.close()
            self._body = None
            raise
        session = qi.Session()
        try:
            session.listenStandalone(listen_url)
        except RuntimeError as error:
            session.close()
            self._robot.close()
            self._body = None
            detail = str(error).splitlines()[-1].split(" [")[0].strip()
            raise RobotConnectionError(f"the NAOqi emulator cannot listen: {detail}", listen_url) from None
        self._session = session
        endpoint = next((e for e in session.endpoints() if e.startswith("tcp://")), listen_url)
        self._url = endpoint
        self._memory = MemoryService(qi, self)
        # ALMemory has the sensors before the first client can ask
        self._cycle(self._body, self._memory, self._clock_ns(), 0.0)
        services: dict[str, object] = {
            "ALMemory": self._memory,
            "ALMotion": MotionService(self),
            "ALBattery": BatteryService(self),
            "ALSystem": SystemService(),
            "ALRobotPosture": PostureService(self),
            "ALAutonomousLife": AutonomousLifeService(self),
            "DCM": DcmService(self),
            CONTROL_SERVICE: ControlService(self),
        }
        if self._world is not None:
            services[WORLD_SERVICE] = WorldService(self)
        for name, service in services.items():
            session.registerService(name, service)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="fake-naoqi-cycle", daemon=True)
        self._thread.start()
        self._monitor = threading.Thread(target=self._watch_clients, name="fake-naoqi-clients", daemon=True)
        self._monitor.start()
        return self._url

    def stop(self) -> None:
        """Stop the cycle and the monitor, close the server and the backing robot. Idempotent."""
        self._stop.set()
        for thread in (self._thread, self._monitor):
            if thread is not None:
                thread.join(timeout=2.0)
        self._thread = self._monitor = None
        if self._session is not None:
            try:
                self._session.close()
            except RuntimeError:
                pass
            self._session = None
        if self._memory is not None:
            # qi signals must die while libqi still runs, not at interpreter teardown.
            self._memory.close()
            self._memory = None
        if self._body is not None:
            self._robot.close()
            self._body = None

    def __enter__(self) -> FakeNaoqi:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def _boot(self, robot: Robot) -> _EmulatedBody:
        """Connect a backing robot and free its joints, as NAO boots; its body state."""
        robot.connect()
        # The backing robot follows the boot's stiffness; the event a backend may raise for
        # stiffness dropping to zero is the boot, not a fall.
        robot.set_stiffness(1.0 if self.boot_awake else 0.0, 0.0)
        robot.poll_events()
        body = _EmulatedBody(robot, self._robot_version, self._clock_ns)
        if self.boot_awake:
            body.stiffness[:] = 1.0
            body.awake = True
        return body

    # ----------------------------------------------------------------- world

    def reset_world(self) -> None:
        """Put a fresh backing robot in place, as the emulator started: in StandInit, joints
        free, fall manager on, Autonomous Life "solitary". The received commands, the joint
        temperatures and the injected link faults stay.

        Raises:
            RuntimeError: The emulator is not started, or has no robot factory.
        """
        self._reset_world(None)

    def _reset_world(self, unless_used_after: int | None) -> bool:
        """:meth:`reset_world`, skipped (False) when a command arrived after the command count
        ``unless_used_after``: a client that connected meanwhile is using this world."""
        if self._robot_factory is None:
            raise RuntimeError("the emulator has no robot factory: its world cannot be reset")
        memory = self._require_memory()
        robot = self._robot_factory()
        body = self._boot(robot)
        with self._world_lock, self._robot_lock, self._swap_lock:
            if unless_used_after is not None and self._commands_seen != unless_used_after:
                robot.close()
                return False
            old = self._robot
            self._robot, self._body = robot, body
            if self._world_is_robot:
                self._world = robot  # type: ignore[assignment] # the robot is its own world
            self.fall_manager_enabled = True
            self.life_state = LIFE_AT_BOOT
            self._world_used = False
            self.world_resets += 1
            old.close()
            self._cycle(body, memory, self._clock_ns(), 0.0)
        memory.set_value("ALMotion/RobotIsFalling", False)
        memory.set_value("robotHasFallen", 0.0)
        return True

    @property
    def world_used(self) -> bool:
        """Whether the robot was commanded since the start or the last world reset."""
        return self._world_used

    def _watch_clients(self) -> None:
        """The monitor thread: clients' connections, and a world reset when the last leaves.

        Reading the kernel's connection table costs milliseconds of kernel time (it walks
        every hash bucket), which delays loopback replies on a small machine; so it is read
        when a socket of this process opened or closed (cheap to see in ``/proc/self/fd``),
        and at least every ``CONNECTION_TABLE_PERIOD_S``.
        """
        port = int(self.url.rsplit(":", 1)[1])
        ipv6 = not _is_ipv4(self._host)
        known: set[str] = set()
        sockets: frozenset[str] | None = None
        read_s = -math.inf
        while not self._stop.wait(self._client_poll_s):
            now_sockets = _own_sockets()
            if now_sockets is not None and now_sockets == sockets and time.monotonic() - read_s < CONNECTION_TABLE_PERIOD_S:
                continue
            sockets, read_s = now_sockets, time.monotonic()
            # counted before the table is read: a client that commands the robot after this
            # was connected when the table was read, or keeps the world from being reset
            commands_seen = self._commands_seen
            clients = established_clients(port, ipv6=ipv6)
            if clients is None:
                _LOG.warning("cannot see the clients' connections (no /proc/net/tcp): the world is never reset")
                return
            for address in sorted(clients - known):
                self._report(ConnectionEvent("connected", address, len(clients)))
            gone = sorted(known - clients)
            known = clients
            for k, address in enumerate(gone):
                last = not clients and k == len(gone) - 1
                reset = kept = False
                if last and self._world_used:
                    if self.keep_world or self._robot_factory is None:
                        kept = True
                    else:
                        try:
                            reset = self._reset_world(commands_seen)
                        except Exception:
                            _LOG.exception("world reset failed")
                self._report(ConnectionEvent("disconnected", address, len(clients), world_reset=reset, world_kept=kept))

    def _report(self, event: ConnectionEvent) -> None:
        _LOG.info("client %s %s", event.kind, event.address)
        if self._on_connection is not None:
            try:
                self._on_connection(event)
            except Exception:
                _LOG.exception("connection listener failed")

    # ----------------------------------------------------------------- hooks

    def received_commands(self, clear: bool = False) -> list[ReceivedCommand]:
        """Joint commands received so far, oldest first; ``clear`` empties the record."""
        with self._commands_lock:
            commands = list(self._commands)
            if clear:
                self._commands.clear()
        return commands

    def set_joint_temperature(self, joint: str, temperature_c: float, state: int) -> None:
        """Set what ALMemory reports for a joint motor's temperature [deg C] and state (0..3),
        from now on in place of the backing robot's."""
        if joint not in names_.BODY_NAMES:
            raise ConfigError(f"unknown joint '{joint}'", field="joint")
        self._injected_temperatures.add(joint)
        self._require_memory().set_value(names_.joint_temperature_key(joint), float(temperature_c))
        self._require_memory().set_value(names_.joint_temperature_state_key(joint), int(state))

    def simulate_fall(self) -> None:
        """Trigger the fall manager as if the robot fell (nothing happens while it is off)."""
        self._used()
        self._fall("simulated fall")

    def tip_over(self, rate_rad_s: float, axis: str = "pitch") -> None:
        """Make the backing robot topple about its stance sole's edge at ``rate_rad_s``
        (see :meth:`nao_lab.robot.kinematic_mock.KinematicMockRobot.tip_over`).

        Raises:
            RuntimeError: The backing robot cannot topple.
        """
        self._used()
        with self._robot_lock:
            tip = getattr(self._robot, "tip_over", None)
            if tip is None:
                raise RuntimeError(f"the backing robot ({type(self._robot).__name__}) cannot tip over")
            tip(float(rate_rad_s), axis)

    def set_reply_delay(self, delay_s: float) -> None:
        """Delay every ALMotion, ALMemory and DCM reply by ``delay_s`` [s] (a slow link; 0 ends it)."""
        with self._delay_lock:
            self._reply_delay_s = max(0.0, float(delay_s))

    def delay_next_replies(self, delay_s: float, count: int = 1) -> None:
        """Delay only the next ``count`` ALMotion, ALMemory and DCM replies by ``delay_s`` [s]."""
        with self._delay_lock:
            self._next_reply_delays.extend([max(0.0, float(delay_s))] * max(0, int(count)))

    def stall(self, duration_s: float) -> None:
        """The link stops answering for ``duration_s`` [s]: every ALMotion, ALMemory and DCM
        reply until then waits until then (the calls themselves take effect on arrival)."""
        with self._delay_lock:
            self._stall_until_s = max(self._stall_until_s, time.monotonic() + max(0.0, float(duration_s)))

    # ----------------------------------------------------------------- internals (services)

    def _require_body(self) -> _EmulatedBody:
        body = self._body
        if body is None:
            raise RuntimeError("the emulator is not started")
        return body

    def _require_memory(self) -> MemoryService:
        if self._memory is None:
            raise RuntimeError("the emulator is not started")
        return self._memory

    def _used(self) -> None:
        """A command changes the world: call it before the command touches the body state."""
        with self._swap_lock:
            self._world_used = True
            self._commands_seen += 1

    def _take_reply_delay(self) -> float:
        """The delay of the reply now being made [s]; takes one of the next-reply delays."""
        with self._delay_lock:
            delay_s = self._reply_delay_s
            if self._next_reply_delays:
                delay_s = max(delay_s, self._next_reply_delays.pop(0))
            return max(delay_s, self._stall_until_s - time.monotonic())

    def _late_reply(self, value: Any, error: BaseException | None, delay_s: float) -> Any:
        """A qi future that completes with ``value`` (or fails with ``error``) in ``delay_s``."""

        def reply() -> Any:
            if error is not None:
                raise error
            return value

        return self._qi.runAsync(reply, delay=max(1, int(delay_s * 1e6)))

    def _record(self, method: str, names: tuple[str, ...], values: tuple[float, ...], fraction: float) -> None:
        self._used()
        with self._commands_lock:
            self._commands.append(ReceivedCommand(self._clock_ns(), method, names, values, fraction))
            if len(self._commands) > 200_000:
                del self._commands[:100_000]

    def _world_state(self) -> WorldState | None:
        with self._robot_lock:
            return self._world.world_state() if self._world is not None else None

    def _posture(self) -> tuple[str, str]:
        """What ALRobotPosture reports: (posture, family)."""
        body = self._require_body()
        with body.lock:
            upright = not body.fallen and (body.tilt_rad is None or body.tilt_rad <= STANDING_TILT_RAD)
            if body.foot_weight_kg is not None and sum(body.foot_weight_kg) <= 0.0:
                upright = False  # nothing on the feet: the robot lies, or is held up
            if not upright:
                return "Unknown", "Unknown"
            error_rad = float(np.abs(body.measured_rad - body.stand_rad).max())
        posture = names_.STAND_POSTURE if error_rad <= POSTURE_TOLERANCE_RAD else "Unknown"
        return posture, names_.STANDING_FAMILY

    def _fall(self, reason: str) -> None:
        if not self.fall_manager_enabled:
            _LOG.info("no fall manager reaction (it is off): %s", reason)
            return
        body = self._require_body()
        with body.lock:
            if body.fallen:
                return
            body.fallen = True
            # Like NAO's fall manager: kill the motion tasks, then free the joints.
            body.hold_measured()
            body.stiffness[:] = 0.0
            body.stiffness_ramps = [None] * len(body.joint_names)
            body.hand_stiffness = {name: 0.0 for name in HANDS}
            body.awake = False
        with self._robot_lock:
            self._robot.set_stiffness(0.0, 0.0)
        _LOG.warning("emulated fall manager triggered: %s", reason)
        memory = self._require_memory()
        memory.raise_event("ALMotion/RobotIsFalling", True)
        memory.raise_event("robotHasFallen", 1.0)

    def _run(self) -> None:
        """The ALMotion cycle: interpolate, send to the backing robot, read back, publish."""
        period_ns = int(self._cycle_s * 1e9)
        next_ns = self._clock_ns()
        last_ns = next_ns
        while not self._stop.is_set():
            now_ns = self._clock_ns()
            dt_s = (now_ns - last_ns) * 1e-9
            last_ns = now_ns
            try:
                with self._world_lock:
                    self._cycle(self._require_body(), self._require_memory(), now_ns, dt_s)
            except Exception:
                _LOG.exception("emulator cycle failed")
            next_ns += period_ns
            sleep_ns = next_ns - self._clock_ns()
            if sleep_ns < 0:
                # Behind schedule (a stalled VM): like ALMotion, skip the missed cycles.
                self.cycle_overruns += 1
                next_ns = self._clock_ns()
                continue
            self._stop.wait(sleep_ns * 1e-9)

    def _cycle(self, body: _EmulatedBody, memory: MemoryService, now_ns: int, dt_s: float) -> None:
        now_s = now_ns * 1e-9
        now_ms = now_ns / 1e6
        with body.lock:
            for i, ramp in enumerate(body.stiffness_ramps):
                if ramp is not None:
                    body.stiffness[i] = ramp.at(now_s)
                    if now_s >= ramp.end_s:
                        body.stiffness_ramps[i] = None
            active = body.stiffness > 0.0
            step_rad = body.fraction * body.max_speed_rad_s * dt_s
            for i, segment in enumerate(body.dcm_segments):
                if segment is None:
                    continue
                start_ms, start_rad, end_ms, end_rad = segment
                if now_ms >= end_ms or end_ms <= start_ms:
                    body.target_rad[i] = end_rad
                else:
                    alpha = max(0.0, (now_ms - start_ms) / (end_ms - start_ms))
                    body.target_rad[i] = start_rad + alpha * (end_rad - start_rad)
                # The DCM follows its interpolated command at motor speed.
                step_rad[i] = body.max_speed_rad_s[i] * dt_s
            delta = np.clip(body.target_rad - body.commanded_rad, -step_rad, step_rad)
            body.commanded_rad = np.where(active, body.commanded_rad + delta, body.commanded_rad)
            # One motor drives both HipYawPitch joints.
            left, right = (body.index[n] for n in HIP_COUPLING)
            body.commanded_rad[right] = body.commanded_rad[left]
            commanded = body.commanded_rad.copy()
            moving = bool(active.any())
        with self._robot_lock:
            robot, world = self._robot, self._world
            if moving:
                robot.send_joint_targets(body.joint_names, commanded)
            state = robot.read_joint_state()
            backing_events = robot.poll_events()
            # without an inertial unit, the torso's tilt comes from the ground truth
            world_state = world.world_state() if state.torso_angles_rad is None and world is not None else None
        for event in backing_events:
            if event.kind in ("falling", "fallen") and not (self._suppress_backing_falls or body.standing_up):
                self._fall(f"the backing robot reported: {event.message}")
        torso_angles = state.torso_angles_rad
        if torso_angles is None and world_state is not None:
            roll, pitch, _ = rpy_from_matrix(np.asarray(world_state.transform_torso_to_world, dtype=float)[:3, :3])
            torso_angles = (float(roll), float(pitch))
        tilt_rad = None if torso_angles is None else math.acos(max(-1.0, min(1.0, math.cos(torso_angles[0]) * math.cos(torso_angles[1]))))
        measured = body._to_own_order(state.names, state.positions_rad)
        with body.lock:
            body.measured_rad = measured
            body.torso_angles_rad, body.tilt_rad, body.foot_weight_kg = torso_angles, tilt_rad, state.foot_weight_kg
            stiffness = body.stiffness.copy()
            hands = dict(body.hands)
        values: dict[str, Any] = {names_.BATTERY_CHARGE_KEY: self.battery_percent / 100.0}
        for (sensor, actuator, hardness), q, c, s in zip(body.joint_keys, measured.tolist(), commanded.tolist(), stiffness.tolist()):
            values[sensor], values[actuator], values[hardness] = q, c, s
        for name, opening in hands.items():
            sensor, actuator = body.hand_keys[name]
            values[sensor] = values[actuator] = float(opening)
        if torso_angles is not None:
            values.update(zip(names_.TORSO_ANGLE_KEYS, (float(a) for a in torso_angles)))
        if state.foot_weight_kg is not None:
            values.update(zip(names_.FOOT_WEIGHT_KEYS, (float(w) for w in state.foot_weight_kg)))
        if state.temperatures_c is not None:
            for name, temperature_c in zip(state.names, state.temperatures_c):
                if name not in self._injected_temperatures:
                    values[names_.joint_temperature_key(name)] = float(temperature_c)
                    values[names_.joint_temperature_state_key(name)] = temperature_state(temperature_c)
        memory.publish(values)
        if tilt_rad is not None and tilt_rad > self.fall_tilt_rad and not body.fallen and not body.standing_up:
            self._fall(f"torso tilted {math.degrees(tilt_rad):.0f} deg")

    def _resolve(self, names: Any) -> tuple[str, ...]:
        """ALMotion's name argument (a joint, a chain, or a list of them) as body names."""
        items = [names] if isinstance(names, str) else list(names)
        resolved: list[str] = []
        for item in items:
            if item in CHAINS:
                resolved.extend(CHAINS[item])
            elif item in names_.BODY_NAMES:
                resolved.append(item)
            else:
                raise RuntimeError(f"ALMotion: unknown joint or chain name '{item}'")
        return tuple(resolved)

    def _set_targets(self, names: Any, angles: Any, fraction: float) -> None:
        body_names = self._resolve(names)
        values = broadcast(angles, len(body_names), "angles")
        if not 0.0 < fraction <= 1.0:
            raise RuntimeError(f"ALMotion.setAngles: fractionMaxSpeed must be in (0, 1], got {fraction}")
        self._record("ALMotion.setAngles", body_names, tuple(values), float(fraction))
        body = self._require_body()
        with body.lock:
            if body.fallen:
                return
            targets = dict(zip(body_names, values))
            left, right = HIP_COUPLING
            if left in targets:
                targets[right] = targets[left]
            for name, value in targets.items():
                if name in HANDS:
                    body.hands[name] = min(1.0, max(0.0, value))
                    continue
                i = body.index.get(name)
                if i is None:
                    continue
                if not math.isfinite(value):
                    raise RuntimeError(f"ALMotion.setAngles: non-finite angle for {name}")
                body.target_rad[i] = min(body.upper_rad[i], max(body.lower_rad[i], value))
                body.fraction[i] = fraction
                body.dcm_segments[i] = None

    def _stand(self, speed_fraction: float = 0.5) -> bool:
        """Go to StandInit and hold it, stiff (wakeUp, goToPosture). Blocking."""
        body = self._require_body()
        with body.lock:
            down = body.fallen or (body.tilt_rad is not None and body.tilt_rad > STANDING_TILT_RAD)
            # Getting up passes through tilted poses that are no fall (NAO's goToPosture can
            # get up from the floor, too).
            body.fallen = False
            body.standing_up = True
        try:
            self._ramp_stiffness_blocking(names_.BODY_NAMES, 1.0, self.wake_up_s)
            if down:
                # the backing robot gets up by its own stand; StandInit follows from there
                with self._robot_lock:
                    self._robot.stand()
            with body.lock:
                body.target_rad = body.stand_rad.copy()
                body.fraction[:] = min(1.0, max(0.05, float(speed_fraction)))
                body.dcm_segments = [None] * len(body.joint_names)
            deadline_s = time.monotonic() + 10.0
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
                time.sleep(self._cycle_s)
            with body.lock:
                body.awake = True
        finally:
            with body.lock:
                body.standing_up = False
        memory = self._require_memory()
        memory.raise_event("ALMotion/RobotIsFalling", False)
        memory.raise_event("robotHasFallen", 0.0)
        return True

    def _rest(self) -> None:
        """ALMotion.rest: free the joints. Blocking."""
        # NAO crouches before it frees its joints, so it does not fall; the emulator has no
        # crouch posture, and ignores the fall the backing robot may report for stiffness 0.
        self._suppress_backing_falls = True
        try:
            self._ramp_stiffness_blocking(names_.BODY_NAMES, 0.0, self.wake_up_s)
            with self._robot_lock:
                self._robot.poll_events()
        finally:
            self._suppress_backing_falls = False
        body = self._require_body()
        with body.lock:
            body.awake = False

    def _ramp_stiffness_blocking(self, body_names: tuple[str, ...], stiffness: float, duration_s: float) -> None:
        body = self._require_body()
        with body.lock:
            body.set_stiffness_ramp(body_names, stiffness, duration_s)
        with self._robot_lock:
            self._robot.set_stiffness(stiffness, duration_s)
        # The real call blocks for the ramp's duration; the cycle thread applies the ramp.
        time.sleep(duration_s + self._cycle_s)


def established_clients(port: int, ipv6: bool = True) -> set[str] | None:
    """The remote addresses (``HOST:PORT``) of the established TCP connections to local
    ``port``, from ``/proc/net/tcp`` (and ``/proc/net/tcp6`` with ``ipv6``); None where those
    cannot be read (not Linux)."""
    found: set[str] = set()
    readable = False
    for path in ("/proc/net/tcp", "/proc/net/tcp6") if ipv6 else ("/proc/net/tcp",):
        try:
            with open(path, encoding="ascii") as table:
                rows = table.read().splitlines()[1:]
        except OSError:
            continue
        readable = True
        for row in rows:
            fields = row.split()
            # sl, local address, remote address, state (01: ESTABLISHED), ...
            if len(fields) < 4 or fields[3] != "01":
                continue
            try:
                local_port = int(fields[1].rsplit(":", 1)[1], 16)
                if local_port != port:
                    continue
                remote_host, remote_port = fields[2].rsplit(":", 1)
                found.add(_address(remote_host, int(remote_port, 16)))
            except ValueError:
                continue
    return found if readable else None


def _own_sockets() -> frozenset[str] | None:
    """This process's open sockets (``socket:[inode]``), or None where /proc cannot tell."""
    try:
        entries = os.listdir("/proc/self/fd")
    except OSError:
        return None
    found = set()
    for entry in entries:
        try:
            target = os.readlink(f"/proc/self/fd/{entry}")
        except OSError:
            continue  # closed meanwhile
        if target.startswith("socket:"):
            found.add(target)
    return frozenset(found)


def _is_ipv4(host: str) -> bool:
    """Whether ``host`` is an IPv4 address (a server there has no IPv6 connections)."""
    try:
        return isinstance(ipaddress.ip_address(host), ipaddress.IPv4Address)
    except ValueError:
        return False


def _address(host_hex: str, port: int) -> str:
    """``HOST:PORT`` of a /proc/net/tcp address: IPv4 as one little-endian word, IPv6 as four."""
    raw = bytes.fromhex(host_hex)
    if len(raw) == 4:
        return f"{ipaddress.IPv4Address(raw[::-1])}:{port}"
    address = ipaddress.IPv6Address(b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4)))
    if address.ipv4_mapped is not None:
        return f"{address.ipv4_mapped}:{port}"
    return f"[{address}]:{port}"


def _probe_listen(host: str, port: int) -> None:
    """Check that ``host:port`` can be listened on, with a plain socket, before qi tries.

    In a process that loaded coal (pinocchio's collision library) before qi, libqi 3.1
    reports a failed listen as "std::bad_alloc" (measured here); the probe gives the
    operating system's reason instead.

    Raises:
        RobotConnectionError: The host does not resolve or the port is taken.
    """
    url = f"tcp://{host}:{port}"
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as error:
        raise RobotConnectionError(f"the NAOqi emulator cannot listen: unknown host '{host}' ({error.strerror})", url) from None
    family, kind, proto, _name, address = infos[0]
    with socket.socket(family, kind, proto) as probe:
        # The same option qi's acceptor sets, so a port in TIME_WAIT is not called taken.
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(address)
        except OSError as error:
            reason = "address already in use" if error.errno == errno.EADDRINUSE else (error.strerror or str(error))
            raise RobotConnectionError(f"the NAOqi emulator cannot listen: {reason}", url) from None
