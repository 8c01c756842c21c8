"""A NAOqi emulator: ALMotion, ALMemory, ALBattery, ... as real qi services on loopback.

The emulator lets the NAOqi backend be tested over the real qi protocol and lets a lab rehearse
a trial without a robot (``nao-lab fake-naoqi``). It is backed by any :class:`Robot` (the
kinematic mock, later the physics simulator), which it runs forward in real time in its own
thread, and keeps the semantics the backend relies on:

- ``ALMotion.setAngles`` is non-blocking; every ALMotion cycle (20 ms) each joint moves toward
  its target by at most ``fraction * max speed * cycle``;
- ``ALMotion.getAngles(names, True)`` returns the backing robot's measured angles, ``False``
  the last command;
- stiffness gates motion: a joint at stiffness 0 does not move;
- LHipYawPitch and RHipYawPitch are one motor; LHipYawPitch wins a conflict;
- a fall (torso tilt beyond a threshold, or ``NaoLabEmulator.simulateFall``) raises
  ``ALMotion/RobotIsFalling`` and ``robotHasFallen`` and, like the fall manager, stops motion
  and turns stiffness off;
- ``NaoLabWorld.worldState()`` publishes the backing robot's ground truth, for the synthetic
  camera on the client side;
- ``NaoLabEmulator`` is the rehearsal and test hook: received commands, fault injection
  (hot joints, falls, slow replies).

qi is imported when the emulator starts, never at import.
"""

from __future__ import annotations

import errno
import logging
import math
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from nao_lab.clock import Clock, MonotonicClock
from nao_lab.errors import ConfigError, RobotConnectionError
from nao_lab.model.joints import HIP_COUPLING
from nao_lab.model.params import robot_params
from nao_lab.naoqi import names as names_
from nao_lab.naoqi.backend import WORLD_SERVICE, world_state_to_wire
from nao_lab.naoqi.qi_sdk import load_qi
from nao_lab.robot.robot import Robot
from nao_lab.world import WorldStateProvider

_LOG = logging.getLogger(__name__)

#: Name of the emulator's control service (rehearsal and test hooks).
CONTROL_SERVICE = "NaoLabEmulator"

#: Version string the emulator reports as ALSystem.systemVersion.
EMULATOR_VERSION = "nao-lab fake-naoqi (NAOqi 2.8 API subset)"

#: Chain names ALMotion accepts, expanded to body names.
_CHAINS: dict[str, tuple[str, ...]] = {
    "Body": names_.BODY_NAMES,
    "JointActuators": names_.BODY_NAMES,
    "Joints": names_.BODY_NAMES,
    "Head": names_.BODY_NAMES[0:2],
    "LArm": names_.BODY_NAMES[2:8],
    "LLeg": names_.BODY_NAMES[8:14],
    "RLeg": names_.BODY_NAMES[14:20],
    "RArm": names_.BODY_NAMES[20:26],
}

_HANDS = ("LHand", "RHand")


@dataclass(frozen=True)
class ReceivedCommand:
    """A joint command as the emulator received it.

    Attributes:
        stamp_ns: Arrival time [ns] on the emulator's clock (monotonic, shared by processes
            on one machine).
        method: "ALMotion.setAngles" or "DCM.setAlias".
        names: Joint names as sent.
        values: Angles as sent [rad], before the hip coupling is applied.
        fraction: The speed fraction (setAngles) or NaN (DCM).
    """

    stamp_ns: int
    method: str
    names: tuple[str, ...]
    values: tuple[float, ...]
    fraction: float


class _Ramp:
    """A linear ramp of one value from ``start`` at ``start_s`` to ``end`` at ``end_s``."""

    def __init__(self, start: float, end: float, start_s: float, end_s: float):
        self.start, self.end, self.start_s, self.end_s = start, end, start_s, end_s

    def at(self, now_s: float) -> float:
        if now_s >= self.end_s or self.end_s <= self.start_s:
            return self.end
        alpha = max(0.0, (now_s - self.start_s) / (self.end_s - self.start_s))
        return self.start + alpha * (self.end - self.start)


class _EmulatedBody:
    """The state ALMotion, DCM and ALMemory share; every access holds ``lock``."""

    def __init__(self, robot: Robot, robot_version: str, clock_ns: Callable[[], int]):
        params = robot_params(robot_version)
        self.lock = threading.RLock()
        self.robot = robot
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
        self.hands = {name: 0.0 for name in _HANDS}
        self.fallen = False
        self.standing_up = False
        self.awake = False
        # The boot posture (a trial's start posture) is the emulator's StandInit.
        self.stand_rad = self.measured_rad.copy()
        self.posture = "Unknown"

    def _to_own_order(self, names: tuple[str, ...], values: np.ndarray) -> np.ndarray:
        lookup = dict(zip(names, np.asarray(values, dtype=float)))
        return np.array([lookup[n] for n in self.joint_names], dtype=float)

    def set_stiffness_ramp(self, body_names: tuple[str, ...], stiffness: float, duration_s: float) -> None:
        now_s = self.clock_ns() * 1e-9
        for name in body_names:
            i = self.index.get(name)
            if i is not None:
                self.stiffness_ramps[i] = _Ramp(float(self.stiffness[i]), stiffness, now_s, now_s + duration_s)

    def hold_measured(self) -> None:
        """Make the measured pose the command and the target (after postures and falls)."""
        self.commanded_rad = self.measured_rad.copy()
        self.target_rad = self.measured_rad.copy()
        self.dcm_segments = [None] * len(self.joint_names)


class FakeNaoqi:
    """The NAOqi emulator: a standalone qi server with NAOqi's services, backed by a Robot.

    Args:
        robot: The backing robot (connected by the emulator). Its joints are the ones
            ALMotion commands; other body names (the hands) are accepted and ignored.
        world: Ground truth of the backing robot's world, published as ``NaoLabWorld``;
            None on backends without one.
        host: Address to listen on (loopback by default: the emulator has no authentication).
        port: TCP port; 0 picks a free one (see :attr:`url`).
        cycle_s: The emulated ALMotion cycle [s] (NAO: 20 ms).
        robot_version: Parameter table whose joint limits and speeds the emulator applies.
        body_id: What ALMemory reports as the body ID.
        battery_percent: What ALBattery reports [%].
        fall_tilt_rad: Torso tilt from vertical beyond which the fall manager triggers [rad].
        wake_up_s: Stiffness ramp of ALMotion.wakeUp [s].
        clock: The emulator's clock; give the backing robot the same one. A MonotonicClock
            by default (UTC-based), so stamps compare across processes on one machine.

    Raises:
        ConfigError: An argument is out of range.
    """

    def __init__(
        self,
        robot: Robot,
        world: WorldStateProvider | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = names_.DEFAULT_PORT,
        cycle_s: float = names_.ALMOTION_CYCLE_S,
        robot_version: str = "V6",
        body_id: str = "NAOLAB-EMULATOR-0001",
        battery_percent: float = 100.0,
        fall_tilt_rad: float = math.radians(50.0),
        wake_up_s: float = 0.5,
        clock: Clock | None = None,
    ):
        if not 0 <= port <= 65535:
            raise ConfigError(f"port {port} is out of range 0..65535", field="port")
        if not cycle_s > 0.0:
            raise ConfigError(f"cycle must be positive, got {cycle_s} s", field="cycle_s")
        self._robot = robot
        self._world = world
        self._host = host
        self._port = port
        self._cycle_s = float(cycle_s)
        self._robot_version = robot_version
        self.body_id = body_id
        self.battery_percent = float(battery_percent)
        self.fall_tilt_rad = float(fall_tilt_rad)
        self.wake_up_s = float(wake_up_s)
        self._clock = clock if clock is not None else MonotonicClock()
        self._clock_ns = self._clock.now_ns
        # The backing robot is not thread-safe: the cycle thread and the qi threads take turns.
        self._robot_lock = threading.Lock()
        self._suppress_backing_falls = False
        self._session: Any = None
        self._url: str | None = None
        self._body: _EmulatedBody | None = None
        self._memory: _Memory | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._commands: list[ReceivedCommand] = []
        self._reply_delay_s = 0.0
        self.cycle_overruns = 0

    # ----------------------------------------------------------------- lifecycle

    @property
    def url(self) -> str:
        """The address clients connect to, ``tcp://HOST:PORT`` (valid once started)."""
        if self._url is None:
            raise RuntimeError("the emulator is not started")
        return self._url

    def start(self) -> str:
        """Connect the backing robot, listen, register the services and start the cycle thread.

        Returns:
            The URL the emulator listens on.

        Raises:
            MissingDependencyError: qi is not installed.
            RobotConnectionError: The address cannot be listened on (for instance, in use).
        """
        qi = load_qi()
        self._robot.connect()
        # NAO boots with its joints free. The backing robot follows; the event a backend may
        # raise for stiffness dropping to zero is the boot, not a fall.
        self._robot.set_stiffness(0.0, 0.0)
        self._robot.poll_events()
        self._body = _EmulatedBody(self._robot, self._robot_version, self._clock_ns)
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
        self._memory = _Memory(qi, self)
        services: dict[str, object] = {
            "ALMemory": self._memory,
            "ALMotion": _Motion(self),
            "ALBattery": _Battery(self),
            "ALSystem": _System(),
            "ALRobotPosture": _Posture(self),
            "ALAutonomousLife": _AutonomousLife(),
            "DCM": _Dcm(self),
            CONTROL_SERVICE: _Control(self),
        }
        if self._world is not None:
            services[WORLD_SERVICE] = _World(self)
        for name, service in services.items():
            session.registerService(name, service)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="fake-naoqi-cycle", daemon=True)
        self._thread.start()
        return self._url

    def stop(self) -> None:
        """Stop the cycle thread, close the server and the backing robot. Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._session is not None:
            try:
                self._session.close()
            except RuntimeError:
                pass
            self._session = None
        if self._memory is not None:
            # qi signals must die while libqi still runs, not at interpreter teardown.
            self._memory._subscribers.clear()
            self._memory = None
        if self._body is not None:
            self._robot.close()
            self._body = None

    def __enter__(self) -> "FakeNaoqi":
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # ----------------------------------------------------------------- hooks

    def received_commands(self, clear: bool = False) -> list[ReceivedCommand]:
        """Joint commands received so far, oldest first; ``clear`` empties the record."""
        with self._lock:
            commands = list(self._commands)
            if clear:
                self._commands.clear()
        return commands

    def set_joint_temperature(self, joint: str, temperature_c: float, state: int) -> None:
        """Set what ALMemory reports for a joint motor's temperature [deg C] and state (0..3)."""
        if joint not in names_.BODY_NAMES:
            raise ConfigError(f"unknown joint '{joint}'", field="joint")
        self._require_memory()._set(names_.joint_temperature_key(joint), float(temperature_c))
        self._require_memory()._set(names_.joint_temperature_state_key(joint), int(state))

    def simulate_fall(self) -> None:
        """Trigger the fall manager as if the robot fell."""
        self._fall("simulated fall")

    def set_reply_delay(self, delay_s: float) -> None:
        """Delay every ALMotion and DCM reply by ``delay_s`` [s] (a slow link, for tests)."""
        self._reply_delay_s = max(0.0, float(delay_s))

    # ----------------------------------------------------------------- internals

    @property
    def _lock(self) -> threading.RLock:
        return self._require_body().lock

    def _require_body(self) -> _EmulatedBody:
        if self._body is None:
            raise RuntimeError("the emulator is not started")
        return self._body

    def _require_memory(self) -> "_Memory":
        if self._memory is None:
            raise RuntimeError("the emulator is not started")
        return self._memory

    def _delay_reply(self) -> None:
        if self._reply_delay_s > 0.0:
            time.sleep(self._reply_delay_s)

    def _record(self, method: str, names: tuple[str, ...], values: tuple[float, ...], fraction: float) -> None:
        with self._lock:
            self._commands.append(ReceivedCommand(self._clock_ns(), method, names, values, fraction))
            if len(self._commands) > 200_000:
                del self._commands[:100_000]

    def _fall(self, reason: str) -> None:
        body = self._require_body()
        with body.lock:
            if body.fallen:
                return
            body.fallen = True
            # Like NAO's fall manager: kill the motion tasks, then free the joints.
            body.hold_measured()
            body.stiffness[:] = 0.0
            body.stiffness_ramps = [None] * len(body.joint_names)
            body.awake = False
            body.posture = "Unknown"
        with self._robot_lock:
            self._robot.set_stiffness(0.0, 0.0)
        _LOG.warning("emulated fall manager triggered: %s", reason)
        memory = self._require_memory()
        memory._raise_event("ALMotion/RobotIsFalling", True)
        memory._raise_event("robotHasFallen", 1.0)

    def _run(self) -> None:
        """The ALMotion cycle: interpolate, send to the backing robot, read back, publish."""
        body = self._require_body()
        memory = self._require_memory()
        period_ns = int(self._cycle_s * 1e9)
        next_ns = self._clock_ns()
        last_ns = next_ns
        while not self._stop.is_set():
            now_ns = self._clock_ns()
            dt_s = (now_ns - last_ns) * 1e-9
            last_ns = now_ns
            try:
                self._cycle(body, memory, now_ns, dt_s)
            except Exception:  # noqa: BLE001 - the emulator must keep serving; the cause is logged
                _LOG.exception("emulator cycle failed")
            next_ns += period_ns
            sleep_ns = next_ns - self._clock_ns()
            if sleep_ns < 0:
                # Behind schedule (a stalled VM): like ALMotion, skip the missed cycles.
                self.cycle_overruns += 1
                next_ns = self._clock_ns()
                continue
            self._stop.wait(sleep_ns * 1e-9)

    def _cycle(self, body: _EmulatedBody, memory: "_Memory", now_ns: int, dt_s: float) -> None:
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
        if moving:
            with self._robot_lock:
                self._robot.send_joint_targets(body.joint_names, commanded)
        with self._robot_lock:
            state = self._robot.read_joint_state()
            backing_events = self._robot.poll_events()
            world_state = self._world.world_state() if self._world is not None else None
        for event in backing_events:
            if event.kind in ("falling", "fallen") and not (self._suppress_backing_falls or body.standing_up):
                self._fall(f"the backing robot reported: {event.message}")
        measured = body._to_own_order(state.names, state.positions_rad)
        with body.lock:
            body.measured_rad = measured
            stiffness = body.stiffness.copy()
        memory._publish_joints(body.joint_names, measured, commanded, stiffness)
        if world_state is not None and not body.fallen and not body.standing_up:
            z_axis = np.asarray(world_state.transform_torso_to_world, dtype=float)[:3, 2]
            tilt_rad = math.acos(max(-1.0, min(1.0, float(z_axis[2]) / max(1e-12, float(np.linalg.norm(z_axis))))))
            if tilt_rad > self.fall_tilt_rad:
                self._fall(f"torso tilted {math.degrees(tilt_rad):.0f} deg")

    def _resolve(self, names: Any) -> tuple[str, ...]:
        """ALMotion's name argument (a joint, a chain, or a list of them) as body names."""
        items = [names] if isinstance(names, str) else list(names)
        resolved: list[str] = []
        for item in items:
            if item in _CHAINS:
                resolved.extend(_CHAINS[item])
            elif item in names_.BODY_NAMES:
                resolved.append(item)
            else:
                raise RuntimeError(f"ALMotion: unknown joint or chain name '{item}'")
        return tuple(resolved)

    def _set_targets(self, names: Any, angles: Any, fraction: float) -> None:
        body_names = self._resolve(names)
        values = _broadcast(angles, len(body_names), "angles")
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
                if name in _HANDS:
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
                # Setting a target is also how ALMotion leaves a named posture.
            body.posture = "Unknown"

    def _stand(self, speed_fraction: float = 0.5) -> bool:
        """Go back to the boot posture (the emulator's StandInit) and hold it, stiff. Blocking."""
        body = self._require_body()
        with body.lock:
            # Getting up passes through tilted poses that are no fall (NAO's goToPosture can
            # get up from the floor, too).
            body.fallen = False
            body.standing_up = True
        try:
            self._ramp_stiffness_blocking(names_.BODY_NAMES, 1.0, self.wake_up_s)
            with body.lock:
                body.target_rad = body.stand_rad.copy()
                body.fraction[:] = min(1.0, max(0.05, float(speed_fraction)))
                body.dcm_segments = [None] * len(body.joint_names)
            deadline_s = time.monotonic() + 10.0
            while time.monotonic() < deadline_s:
                with body.lock:
                    error_rad = float(np.abs(body.measured_rad - body.stand_rad).max())
                if error_rad < 0.01:
                    break
                time.sleep(self._cycle_s)
        finally:
            with body.lock:
                body.standing_up = False
        with self._robot_lock:
            self._robot.stand()
            state = self._robot.read_joint_state()
        with body.lock:
            body.measured_rad = body._to_own_order(state.names, state.positions_rad)
            body.hold_measured()
            body.awake = True
            body.posture = names_.STAND_POSTURE
        memory = self._require_memory()
        memory._raise_event("ALMotion/RobotIsFalling", False)
        memory._raise_event("robotHasFallen", 0.0)
        return True

    def _ramp_stiffness_blocking(self, body_names: tuple[str, ...], stiffness: float, duration_s: float) -> None:
        body = self._require_body()
        with body.lock:
            body.set_stiffness_ramp(body_names, stiffness, duration_s)
        with self._robot_lock:
            self._robot.set_stiffness(stiffness, duration_s)
        # The real call blocks for the ramp's duration; the cycle thread applies the ramp.
        time.sleep(duration_s + self._cycle_s)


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


def _broadcast(values: Any, count: int, what: str) -> list[float]:
    """ALMotion's value argument: one number for all names, or one per name."""
    if isinstance(values, (int, float)):
        return [float(values)] * count
    values = [float(v) for v in values]
    if len(values) == 1 and count > 1:
        return values * count
    if len(values) != count:
        raise RuntimeError(f"ALMotion: {len(values)} {what} for {count} joint names")
    return values


# --------------------------------------------------------------------- services
# Method names and argument orders follow the NAOqi API documentation; arguments NAOqi types
# as ALValue (a joint, a chain or a list) arrive here as Python values of any of those forms.
# Services set `__qi_threading__ = "multi"` (what qi.multiThreaded() sets, spelled out so the
# module imports without qi): qi then runs their methods concurrently, so that a blocking
# wakeUp or stiffnessInterpolation does not stall setAngles, as on NAO. Shared state is locked.


class _Subscriber:
    """What ``ALMemory.subscriber(key)`` returns: an object with a ``signal``."""

    def __init__(self, qi: Any):
        self.signal = qi.Signal()


class _Memory:
    __qi_threading__ = "multi"

    def __init__(self, qi: Any, emulator: FakeNaoqi):
        self._qi = qi
        self._emulator = emulator
        self._lock = threading.Lock()
        self._data: dict[str, Any] = {
            names_.BODY_ID_KEY: emulator.body_id,
            names_.BATTERY_CHARGE_KEY: emulator.battery_percent / 100.0,
        }
        for joint in names_.BODY_NAMES:
            self._data[names_.joint_temperature_key(joint)] = 35.0
            self._data[names_.joint_temperature_state_key(joint)] = 0
        self._subscribers: dict[str, _Subscriber] = {}

    def _set(self, key: str, value: Any) -> None:
        with self._lock:
            self._data[key] = value

    def _publish_joints(self, joint_names: tuple[str, ...], measured: np.ndarray, commanded: np.ndarray, stiffness: np.ndarray) -> None:
        with self._lock:
            for name, q, c, s in zip(joint_names, measured, commanded, stiffness):
                self._data[names_.joint_position_sensor_key(name)] = float(q)
                self._data[names_.joint_position_actuator_key(name)] = float(c)
                self._data[names_.joint_stiffness_actuator_key(name)] = float(s)

    def _raise_event(self, key: str, value: Any) -> None:
        with self._lock:
            self._data[key] = value
            subscriber = self._subscribers.get(key)
        if subscriber is not None:
            subscriber.signal(value)

    # qi methods

    def getData(self, key: str) -> Any:  # noqa: N802 - NAOqi API name
        with self._lock:
            if key not in self._data:
                raise RuntimeError(f"ALMemory.getData: no data for key '{key}'")
            return self._data[key]

    def getListData(self, keys: list[str]) -> list[Any]:  # noqa: N802
        with self._lock:
            return [self._data.get(key) for key in keys]

    def insertData(self, key: str, value: Any) -> None:  # noqa: N802
        self._set(key, value)

    def raiseEvent(self, key: str, value: Any) -> None:  # noqa: N802
        self._raise_event(key, value)

    def subscriber(self, key: str) -> _Subscriber:
        with self._lock:
            if key not in self._subscribers:
                self._subscribers[key] = _Subscriber(self._qi)
            return self._subscribers[key]


class _Motion:
    __qi_threading__ = "multi"

    def __init__(self, emulator: FakeNaoqi):
        self._emulator = emulator

    def setAngles(self, names: Any, angles: Any, fractionMaxSpeed: float) -> None:  # noqa: N802,N803
        self._emulator._delay_reply()
        self._emulator._set_targets(names, angles, float(fractionMaxSpeed))

    def getAngles(self, names: Any, useSensors: bool) -> list[float]:  # noqa: N802,N803
        self._emulator._delay_reply()
        body_names = self._emulator._resolve(names)
        body = self._emulator._require_body()
        with body.lock:
            source = body.measured_rad if useSensors else body.commanded_rad
            return [float(body.hands[n]) if n in _HANDS else float(source[body.index[n]]) for n in body_names if n in body.index or n in _HANDS]

    def setStiffnesses(self, names: Any, stiffnesses: Any) -> None:  # noqa: N802
        body_names = self._emulator._resolve(names)
        values = _broadcast(stiffnesses, len(body_names), "stiffnesses")
        body = self._emulator._require_body()
        with body.lock:
            for name, value in zip(body_names, values):
                i = body.index.get(name)
                if i is not None:
                    body.stiffness[i] = min(1.0, max(0.0, value))
                    body.stiffness_ramps[i] = None

    def getStiffnesses(self, names: Any) -> list[float]:  # noqa: N802
        body_names = self._emulator._resolve(names)
        body = self._emulator._require_body()
        with body.lock:
            return [float(body.stiffness[body.index[n]]) if n in body.index else 0.0 for n in body_names]

    def stiffnessInterpolation(self, names: Any, stiffnessLists: Any, timeLists: Any) -> None:  # noqa: N802,N803
        body_names = self._emulator._resolve(names)
        stiffness = float(stiffnessLists if isinstance(stiffnessLists, (int, float)) else np.ravel(stiffnessLists)[-1])
        duration_s = float(timeLists if isinstance(timeLists, (int, float)) else np.ravel(timeLists)[-1])
        self._emulator._ramp_stiffness_blocking(body_names, min(1.0, max(0.0, stiffness)), max(0.0, duration_s))

    def wakeUp(self) -> None:  # noqa: N802
        self._emulator._stand()

    def rest(self) -> None:
        # NAO crouches before it frees its joints, so it does not fall; the emulator has no
        # crouch posture, and ignores the fall the backing robot may report for stiffness 0.
        self._emulator._suppress_backing_falls = True
        self._emulator._ramp_stiffness_blocking(names_.BODY_NAMES, 0.0, self._emulator.wake_up_s)
        with self._emulator._robot_lock:
            self._emulator._robot.poll_events()
        self._emulator._suppress_backing_falls = False
        body = self._emulator._require_body()
        with body.lock:
            body.awake = False
            body.posture = "Crouch"

    def robotIsWakeUp(self) -> bool:  # noqa: N802
        body = self._emulator._require_body()
        with body.lock:
            return bool(body.awake)

    def getBodyNames(self, name: str) -> list[str]:  # noqa: N802
        return list(self._emulator._resolve(name))

    def setFallManagerEnabled(self, enabled: bool) -> None:  # noqa: N802
        _LOG.warning("the emulated fall manager is always on (request to set it to %s ignored)", enabled)

    def getFallManagerEnabled(self) -> bool:  # noqa: N802
        return True


class _Dcm:
    __qi_threading__ = "multi"

    def __init__(self, emulator: FakeNaoqi):
        self._emulator = emulator
        self._aliases: dict[str, tuple[str, ...]] = {}

    def getTime(self, delay: int) -> int:  # noqa: N802
        # DCM time is integer milliseconds; ours is the emulator's clock.
        return int(self._emulator._clock_ns() // 1_000_000 + int(delay))

    def createAlias(self, alias: list[Any]) -> list[Any]:  # noqa: N802
        name, keys = str(alias[0]), [str(k) for k in alias[1]]
        joints = []
        for key in keys:
            parts = key.split("/")
            if len(parts) != 6 or parts[3] != "Position" or parts[4] != "Actuator" or parts[2] not in names_.BODY_NAMES:
                raise RuntimeError(f"DCM.createAlias: the emulator supports joint position actuators only, not '{key}'")
            joints.append(parts[2])
        self._aliases[name] = tuple(joints)
        return [name, keys]

    def setAlias(self, command: list[Any]) -> None:  # noqa: N802
        self._emulator._delay_reply()
        name, update, kind = str(command[0]), str(command[1]), str(command[2])
        if name not in self._aliases:
            raise RuntimeError(f"DCM.setAlias: unknown alias '{name}'")
        if update != "ClearAll" or kind != "time-separate":
            raise RuntimeError("DCM.setAlias: the emulator supports 'ClearAll' with 'time-separate' only")
        times_ms = [float(t) for t in command[4]]
        values = [[float(v) for v in row] for row in command[5]]
        joints = self._aliases[name]
        if len(values) != len(joints) or any(len(row) != len(times_ms) for row in values):
            raise RuntimeError("DCM.setAlias: the value table does not match the alias and the times")
        self._emulator._record("DCM.setAlias", joints, tuple(row[-1] for row in values), math.nan)
        body = self._emulator._require_body()
        now_ms = self._emulator._clock_ns() / 1e6
        with body.lock:
            if body.fallen:
                return
            last = {j: row[-1] for j, row in zip(joints, values)}
            left, right = HIP_COUPLING
            if left in last:
                last[right] = last[left]
            for joint, value in last.items():
                i = body.index.get(joint)
                if i is None:
                    continue
                value = min(body.upper_rad[i], max(body.lower_rad[i], value))
                body.dcm_segments[i] = (now_ms, float(body.commanded_rad[i]), times_ms[-1], value)
            body.posture = "Unknown"


class _Battery:
    __qi_threading__ = "multi"

    def __init__(self, emulator: FakeNaoqi):
        self._emulator = emulator

    def getBatteryCharge(self) -> int:  # noqa: N802
        return int(round(self._emulator.battery_percent))


class _System:
    def systemVersion(self) -> str:  # noqa: N802
        return EMULATOR_VERSION

    def robotName(self) -> str:  # noqa: N802
        return "nao-lab-emulator"


class _Posture:
    __qi_threading__ = "multi"

    def __init__(self, emulator: FakeNaoqi):
        self._emulator = emulator

    def goToPosture(self, postureName: str, maxSpeedFraction: float) -> bool:  # noqa: N802,N803
        if postureName not in (names_.STAND_POSTURE, "Stand"):
            _LOG.warning("the emulator knows only the StandInit posture, not %s", postureName)
            return False
        return self._emulator._stand(float(maxSpeedFraction))

    def getPosture(self) -> str:  # noqa: N802
        body = self._emulator._require_body()
        with body.lock:
            return body.posture


class _AutonomousLife:
    def __init__(self) -> None:
        self._state = "disabled"

    def getState(self) -> str:  # noqa: N802
        return self._state

    def setState(self, state: str) -> None:  # noqa: N802
        self._state = str(state)


class _World:
    __qi_threading__ = "multi"

    def __init__(self, emulator: FakeNaoqi):
        self._emulator = emulator

    def worldState(self) -> dict[str, Any]:  # noqa: N802
        world = self._emulator._world
        if world is None:
            raise RuntimeError("NaoLabWorld: the backing robot publishes no world state")
        with self._emulator._robot_lock:
            state = world.world_state()
        return world_state_to_wire(state)


class _Control:
    __qi_threading__ = "multi"

    def __init__(self, emulator: FakeNaoqi):
        self._emulator = emulator

    def commandLog(self, clear: bool) -> list[list[Any]]:  # noqa: N802
        """Received joint commands as [stamp_ns, method, names, values, fraction] rows."""
        return [
            [c.stamp_ns, c.method, list(c.names), list(c.values), c.fraction]
            for c in self._emulator.received_commands(clear=bool(clear))
        ]

    def setJointTemperature(self, joint: str, temperatureC: float, state: int) -> None:  # noqa: N802,N803
        self._emulator.set_joint_temperature(str(joint), float(temperatureC), int(state))

    def simulateFall(self) -> None:  # noqa: N802
        self._emulator.simulate_fall()

    def setReplyDelay(self, delayS: float) -> None:  # noqa: N802,N803
        self._emulator.set_reply_delay(float(delayS))

    def stiffnesses(self) -> list[float]:
        body = self._emulator._require_body()
        with body.lock:
            return [float(s) for s in body.stiffness]

    def cycleOverruns(self) -> int:  # noqa: N802
        return int(self._emulator.cycle_overruns)


# --------------------------------------------------------------------- out of process


class FakeNaoqiProcess:
    """``nao-lab fake-naoqi`` in a child process: start it, learn its URL, stop or kill it.

    A separate process is how the emulator is meant to run (a robot is another machine) and
    what a test of a dying link needs.

    Args:
        port: TCP port; 0 picks a free one.
        host: Address to listen on.
        extra_args: More ``fake-naoqi`` arguments (``--config``, ``--seed``).
        startup_timeout_s: Time allowed until the emulator prints its URL [s].
    """

    def __init__(self, port: int = 0, host: str = "127.0.0.1", extra_args: tuple[str, ...] = (), startup_timeout_s: float = 30.0):
        self._command = [sys.executable, "-m", "nao_lab.cli", "fake-naoqi", "--port", str(port), "--host", host, *extra_args]
        self._startup_timeout_s = startup_timeout_s
        self._process: subprocess.Popen[str] | None = None
        self._url: str | None = None
        self._output: list[str] = []

    @property
    def url(self) -> str:
        """The emulator's address, ``tcp://HOST:PORT``."""
        if self._url is None:
            raise RuntimeError("the emulator process is not started")
        return self._url

    @property
    def pid(self) -> int:
        """Process id of the emulator."""
        if self._process is None:
            raise RuntimeError("the emulator process is not started")
        return self._process.pid

    @property
    def output(self) -> str:
        """What the emulator printed so far (stdout and stderr)."""
        return "".join(self._output)

    def start(self) -> str:
        """Start the process and wait for its URL.

        Raises:
            RobotConnectionError: The emulator exited or printed no URL in time.
        """
        self._process = subprocess.Popen(
            self._command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
        )
        found = threading.Event()
        stream = self._process.stdout
        assert stream is not None  # stdout=PIPE

        def _drain() -> None:
            # Keep reading after the URL, or a chatty emulator blocks on a full pipe.
            for line in stream:
                self._output.append(line)
                match = re.search(r"listening on (tcp://\S+)", line)
                if match and self._url is None:
                    self._url = match.group(1)
                    found.set()
            found.set()

        threading.Thread(target=_drain, name="fake-naoqi-output", daemon=True).start()
        if not found.wait(self._startup_timeout_s) or self._url is None:
            self.kill()
            raise RobotConnectionError(f"the NAOqi emulator did not start; it printed: {self.output.strip() or 'nothing'}")
        return self._url

    def stop(self, timeout_s: float = 5.0) -> None:
        """Ask the emulator to stop (SIGTERM); kill it if it does not within ``timeout_s``."""
        if self._process is None or self._process.poll() is not None:
            return
        self._process.terminate()
        try:
            self._process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()

    def kill(self) -> None:
        """Kill the emulator at once (SIGKILL), as a crash or a pulled cable would end it."""
        if self._process is None or self._process.poll() is not None:
            return
        self._process.kill()
        self._process.wait()

    def __enter__(self) -> "FakeNaoqiProcess":
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()


class FakeNaoqiControl:
    """Client of the emulator's ``NaoLabEmulator`` service: received commands, fault injection.

    Args:
        url: The emulator's address.
        timeout_s: Connect and call timeout [s].
    """

    def __init__(self, url: str, timeout_s: float = 5.0):
        qi = load_qi()
        self._timeout_ms = int(timeout_s * 1000)
        self._session = qi.Session()
        try:
            self._session.connect(url, _async=True).value(self._timeout_ms)
            self._service = self._session.service(CONTROL_SERVICE, _async=True).value(self._timeout_ms)
        except RuntimeError as error:
            self._session.close()
            raise RobotConnectionError(f"cannot reach the emulator's {CONTROL_SERVICE} service: {error}", url) from None

    def _call(self, method: str, *args: Any) -> Any:
        return getattr(self._service, method)(*args, _async=True).value(self._timeout_ms)

    def received_commands(self, clear: bool = False) -> list[ReceivedCommand]:
        """Joint commands the emulator received, oldest first."""
        return [
            ReceivedCommand(int(row[0]), str(row[1]), tuple(row[2]), tuple(float(v) for v in row[3]), float(row[4]))
            for row in self._call("commandLog", bool(clear))
        ]

    def set_joint_temperature(self, joint: str, temperature_c: float, state: int) -> None:
        """What ALMemory reports for ``joint``'s temperature [deg C] and state (0..3)."""
        self._call("setJointTemperature", joint, float(temperature_c), int(state))

    def simulate_fall(self) -> None:
        """Trigger the emulated fall manager."""
        self._call("simulateFall")

    def set_reply_delay(self, delay_s: float) -> None:
        """Delay ALMotion and DCM replies by ``delay_s`` [s]."""
        self._call("setReplyDelay", float(delay_s))

    def stiffnesses(self) -> list[float]:
        """The emulated joints' stiffness, in the backing robot's joint order."""
        return [float(v) for v in self._call("stiffnesses")]

    def close(self) -> None:
        """Close the session. Idempotent."""
        if self._session is not None:
            self._session.close()
            self._session = None

    def __enter__(self) -> "FakeNaoqiControl":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
