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


The emulator is in parts, one concept each: the body state and its cycle
(:mod:`~nao_lab.naoqi.emulator_body`), the postures (:mod:`~nao_lab.naoqi.emulator_postures`),
the injected link faults (:mod:`~nao_lab.naoqi.emulator_faults`), the clients' connections
(:mod:`~nao_lab.naoqi.emulator_clients`), the qi services (:mod:`nao_lab.naoqi.services`, which
use only the public members of :class:`FakeNaoqi`); this module is the server that holds them.
The emulator in a child process and the client of its control service are
:mod:`nao_lab.naoqi.emulator_process`. qi is imported when the emulator starts, never at import.
"""

from __future__ import annotations

import errno
import logging
import math
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from nao_lab.clock import Clock, MonotonicClock
from nao_lab.errors import ConfigError, RobotConnectionError
from nao_lab.math.rotations import rpy_from_matrix
from nao_lab.model.motor_model import temperature_state
from nao_lab.naoqi import names as names_
from nao_lab.naoqi.emulator_body import EmulatedBody
from nao_lab.naoqi.emulator_clients import CLIENT_POLL_S, ConnectionEvent, watch_clients
from nao_lab.naoqi.emulator_faults import LinkFaults, late_reply
from nao_lab.naoqi.emulator_postures import command_stand_init, is_down, posture_of, wait_for_stand_init
from nao_lab.naoqi.qi_sdk import load_qi
from nao_lab.naoqi.services import (
    CONTROL_SERVICE,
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
)
from nao_lab.naoqi.wire import WORLD_SERVICE
from nao_lab.robot.robot import Robot
from nao_lab.world import WorldState, WorldStateProvider

_LOG = logging.getLogger(__name__)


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
        self._body: EmulatedBody | None = None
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
        #: The injected link faults (ALMotion, ALMemory and DCM replies).
        self.link_faults = LinkFaults()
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
        port = int(self.url.rsplit(":", 1)[1])
        self._monitor = threading.Thread(
            target=watch_clients,
            args=(self._host, port, self._client_poll_s, self._stop, lambda: self._commands_seen, self._last_client_left, self._report),
            name="fake-naoqi-clients",
            daemon=True,
        )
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

    def _boot(self, robot: Robot) -> EmulatedBody:
        """Connect a backing robot and free its joints, as NAO boots; its body state."""
        robot.connect()
        # The backing robot follows the boot's stiffness; the event a backend may raise for
        # stiffness dropping to zero is the boot, not a fall.
        robot.command(stiffness=1.0 if self.boot_awake else 0.0, ramp_s=0.0)
        robot.events()
        body = EmulatedBody(robot, self._robot_version, self._clock_ns)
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

    def _last_client_left(self, commands_seen: int) -> tuple[bool, bool]:
        """The last client left: reset the world if it was used (and may be); (reset, kept)."""
        if not self._world_used:
            return False, False
        if self.keep_world or self._robot_factory is None:
            return False, True
        try:
            return self._reset_world(commands_seen), False
        except Exception:
            _LOG.exception("world reset failed")
            return False, False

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
        self.mark_used()
        self._fall("simulated fall")

    def tip_over(self, rate_rad_s: float, axis: str = "pitch") -> None:
        """Make the backing robot topple about its stance sole's edge at ``rate_rad_s``
        (see :meth:`nao_lab.robot.kinematic_mock.KinematicMockRobot.tip_over`).

        Raises:
            RuntimeError: The backing robot cannot topple.
        """
        self.mark_used()
        with self._robot_lock:
            tip = getattr(self._robot, "tip_over", None)
            if tip is None:
                raise RuntimeError(f"the backing robot ({type(self._robot).__name__}) cannot tip over")
            tip(float(rate_rad_s), axis)

    def set_reply_delay(self, delay_s: float) -> None:
        """Delay every ALMotion, ALMemory and DCM reply by ``delay_s`` [s] (a slow link; 0 ends it)."""
        self.link_faults.set_reply_delay(delay_s)

    def delay_next_replies(self, delay_s: float, count: int = 1) -> None:
        """Delay only the next ``count`` ALMotion, ALMemory and DCM replies by ``delay_s`` [s]."""
        self.link_faults.delay_next_replies(delay_s, count)

    def stall(self, duration_s: float) -> None:
        """The link stops answering for ``duration_s`` [s]: every ALMotion, ALMemory and DCM
        reply until then waits until then (the calls themselves take effect on arrival)."""
        self.link_faults.stall(duration_s)

    # ----------------------------------------------------------------- what the services use

    @property
    def body(self) -> EmulatedBody:
        """The body state of the backing robot now (a world reset replaces it).

        Raises:
            RuntimeError: The emulator is not started.
        """
        body = self._body
        if body is None:
            raise RuntimeError("the emulator is not started")
        return body

    def now_ns(self) -> int:
        """The emulator's clock [ns] (DCM time, the command and world stamps)."""
        return self._clock_ns()

    def late_reply(self, value: Any, error: BaseException | None, delay_s: float) -> Any:
        """A qi future that completes with ``value`` (or fails with ``error``) in ``delay_s``."""
        return late_reply(self._qi, value, error, delay_s)

    def mark_used(self) -> None:
        """A command changes the world: call it before the command touches the body state."""
        with self._swap_lock:
            self._world_used = True
            self._commands_seen += 1

    def record_command(self, method: str, names: tuple[str, ...], values: tuple[float, ...], fraction: float) -> None:
        """Record a joint command as received (it changes the world)."""
        self.mark_used()
        with self._commands_lock:
            self._commands.append(ReceivedCommand(self._clock_ns(), method, names, values, fraction))
            if len(self._commands) > 200_000:
                del self._commands[:100_000]

    def world_state(self) -> WorldState | None:
        """The backing robot's ground truth now; None without a world."""
        with self._robot_lock:
            return self._world.world_state() if self._world is not None else None

    def posture(self) -> tuple[str, str]:
        """What ALRobotPosture reports: (posture, family)."""
        return posture_of(self.body)

    def stand(self, speed_fraction: float = 0.5) -> bool:
        """Go to StandInit and hold it, stiff (wakeUp, goToPosture). Blocking."""
        body = self.body
        with body.lock:
            down = is_down(body)
            # Getting up passes through tilted poses that are no fall (NAO's goToPosture can
            # get up from the floor, too).
            body.fallen = False
            body.standing_up = True
        try:
            self.ramp_stiffness(names_.BODY_NAMES, 1.0, self.wake_up_s)
            if down:
                # the backing robot gets up by its own stand; StandInit follows from there
                with self._robot_lock:
                    self._robot.stand()
            command_stand_init(body, speed_fraction)
            wait_for_stand_init(body, self._cycle_s)
            with body.lock:
                body.awake = True
        finally:
            with body.lock:
                body.standing_up = False
        memory = self._require_memory()
        memory.raise_event("ALMotion/RobotIsFalling", False)
        memory.raise_event("robotHasFallen", 0.0)
        return True

    def rest(self) -> None:
        """ALMotion.rest: free the joints. Blocking."""
        # NAO crouches before it frees its joints, so it does not fall; the emulator has no
        # crouch posture, and ignores the fall the backing robot may report for stiffness 0.
        self._suppress_backing_falls = True
        try:
            self.ramp_stiffness(names_.BODY_NAMES, 0.0, self.wake_up_s)
            with self._robot_lock:
                self._robot.events()
        finally:
            self._suppress_backing_falls = False
        body = self.body
        with body.lock:
            body.awake = False

    def ramp_stiffness(self, body_names: tuple[str, ...], stiffness: float, duration_s: float) -> None:
        """Ramp the stiffness of ``body_names`` to ``stiffness`` over ``duration_s`` [s]. Blocking."""
        body = self.body
        with body.lock:
            body.set_stiffness_ramp(body_names, stiffness, duration_s)
        with self._robot_lock:
            self._robot.command(stiffness=stiffness, ramp_s=duration_s)
        # The real call blocks for the ramp's duration; the cycle thread applies the ramp.
        time.sleep(duration_s + self._cycle_s)

    # ----------------------------------------------------------------- internals

    def _require_memory(self) -> MemoryService:
        if self._memory is None:
            raise RuntimeError("the emulator is not started")
        return self._memory

    def _fall(self, reason: str) -> None:
        if not self.fall_manager_enabled:
            _LOG.info("no fall manager reaction (it is off): %s", reason)
            return
        # Like NAO's fall manager: kill the motion tasks, then free the joints.
        if not self.body.free():
            return
        with self._robot_lock:
            self._robot.command(stiffness=0.0, ramp_s=0.0)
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
                    self._cycle(self.body, self._require_memory(), now_ns, dt_s)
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

    def _cycle(self, body: EmulatedBody, memory: MemoryService, now_ns: int, dt_s: float) -> None:
        commanded, moving = body.advance(now_ns, dt_s)
        with self._robot_lock:
            robot, world = self._robot, self._world
            if moving:
                robot.command(body.joint_names, commanded)
            state = robot.read()
            backing_events = robot.events()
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
        measured = body.to_own_order(state.names, state.positions_rad)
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
