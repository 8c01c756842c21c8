"""The NAOqi backend: a real NAO (or any NAOqi peer, such as ``nao-lab fake-naoqi``) over qi.

The lab streams joint targets q_d to NAO's own joint controller (the paper's position-only
control). This backend reads measured angles with ``ALMotion.getAngles(names, True)`` and
sends targets every control tick with ``ALMotion.setAngles`` (or, optionally, with DCM timed
commands). Every qi call runs under a deadline; a failed or late call raises
:class:`RobotConnectionError` with the reason, so the trial aborts. Every call's latency is
recorded for the trial log.

Safety policy at this boundary (the hardware edge clamps rather than raises mid-step):

- targets are clamped to the joint limits of the parameter table, NaN targets are dropped
  (the joint keeps its previous target), both with a rate-limited warning;
- LHipYawPitch and RHipYawPitch are one motor: both are always sent, equal, and
  LHipYawPitch wins (as on the robot) when both are given;
- raising stiffness (the start of a trial) is refused while a joint is 'hot' or worse;
- closing never changes stiffness: a standing robot stays stiff. Only :meth:`NaoqiRobot.rest`
  lowers it, on explicit request.

qi is imported when the backend connects, never at import.
"""

from __future__ import annotations

import collections
import logging
import math
import re
import socket
import threading
import time
from typing import Any

import numpy as np

from nao_lab.clock import Clock, MonotonicClock
from nao_lab.errors import ConfigError, RobotConnectionError, RobotNotReadyError, UnknownJointError
from nao_lab.model.joints import HIP_COUPLING, JOINT_NAMES, LEG_JOINTS
from nao_lab.model.params import robot_params
from nao_lab.naoqi import names as names_
from nao_lab.naoqi.calls import CallInFlight, CallLog, LatencySummary, NaoqiCallRecord
from nao_lab.naoqi.qi_sdk import load_qi
from nao_lab.naoqi.services import CONTROL_SERVICE
from nao_lab.naoqi.wire import WORLD_SERVICE, RemoteWorldState, clock_offset_ns, world_state_from_wire, world_state_to_wire
from nao_lab.robot.robot import JointState, Robot, RobotEvent, RobotInfo
from nao_lab.robot.temperatures import refuse_hot_joints

_LOG = logging.getLogger(__name__)

#: Command modes: ALMotion.setAngles every tick, or DCM timed commands.
COMMAND_MODES = ("almotion", "dcm")

#: Reads a tick may leave in flight before it stops starting new ones.
MAX_READS_IN_FLIGHT = 3

#: Longest a tick waits for a sensor reply that has not arrived yet [s]: a reply requested
#: ahead of the tick is normally there; one that is not is used by a later tick.
READ_WAIT_S = 0.005

#: Deadline of the calls made outside the control loop (start-up checks, the monitor) [s].
SLOW_CALL_DEADLINE_S = 1.0

__all__ = [
    "COMMAND_MODES",
    "WORLD_SERVICE",
    "LatencySummary",
    "NaoqiCallRecord",
    "NaoqiRobot",
    "RemoteWorldState",
    "make_naoqi_robot",
    "validate_naoqi_url",
    "world_state_from_wire",
    "world_state_to_wire",
]

_URL_PATTERN = re.compile(r"^(tcp|tcps)://([^:/\s]+):(\d+)$")

# Services the backend uses when the peer offers them; only ALMotion is required, so any
# NAOqi peer that registers ALMotion with its documented methods can run a trial.
_OPTIONAL_SERVICES = ("ALMemory", "ALBattery", "ALSystem", "ALRobotPosture", "ALAutonomousLife", "DCM")


class _RateLimitedWarning:
    """Logs a warning at most once per ``period_s``, with the count of suppressed repeats."""

    def __init__(self, period_s: float = 1.0):
        self._period_s = period_s
        self._last_s = -math.inf
        self._suppressed = 0

    def warn(self, message: str) -> None:
        now_s = time.monotonic()
        if now_s - self._last_s < self._period_s:
            self._suppressed += 1
            return
        suffix = f" ({self._suppressed} similar warnings suppressed)" if self._suppressed else ""
        _LOG.warning("%s%s", message, suffix)
        self._last_s = now_s
        self._suppressed = 0


def validate_naoqi_url(url: str) -> tuple[str, int]:
    """Check a NAOqi address ``tcp://HOST:PORT`` and return (host, port).

    Raises:
        ConfigError: The address is malformed or the port is out of range.
    """
    match = _URL_PATTERN.match(url)
    if match is None:
        raise ConfigError(f"'{url}' is not a NAOqi address; write it as tcp://HOST:PORT, e.g. {names_.DEFAULT_URL}", field="naoqi_url")
    port = int(match.group(3))
    if not 1 <= port <= 65535:
        raise ConfigError(f"port {port} in '{url}' is out of range 1..65535", field="naoqi_url")
    return match.group(2), port


class NaoqiRobot(Robot):
    """A NAO driven over NAOqi with the qi SDK.

    Args:
        url: NAOqi address, ``tcp://HOST:PORT`` (a robot listens on port 9559).
        fraction_max_speed: ALMotion.setAngles speed, a fraction (0, 1] of each joint's
            maximum speed, that bounds how fast a joint moves toward a streamed target. 1
            lets NAO follow the gait's own joint speeds.
        command_mode: "almotion" (ALMotion.setAngles each tick) or "dcm" (DCM timed
            commands, linearly interpolated by the DCM every 10 ms).
        call_deadline_s: A control-loop reply (the sensors, a command) later than this
            misses its deadline [s]; about one control period.
        max_missed_deadlines: Control ticks in a row with a missed deadline before the link
            counts as lost (:class:`RobotConnectionError`).
        connect_timeout_s: Time allowed to connect and to find ALMotion [s].
        posture_timeout_s: Deadline of the blocking posture calls (wakeUp, goToPosture, rest) [s].
        posture_speed: Speed fraction (0, 1] of goToPosture.
        dcm_delay_s: How far in the future DCM commands are timed [s]; more than a DCM cycle.
        robot_version: Parameter table ("V6" or "V5") whose joint limits clamp the targets.
        clock: The run's clock; stamps joint states, events and call records. A
            MonotonicClock when None.
        monitor_period_s: How often a background thread re-reads the joint temperatures and
            the battery [s]; 0 disables it.
        disable_autonomous_life: Whether :meth:`wake_up` turns Autonomous Life off, which
            would otherwise move joints on its own.
        min_battery_percent: :meth:`start_up` refuses to start below this charge [%].

    Raises:
        ConfigError: An argument is out of range.
    """

    #: NAO's FSR (a peer that does not simulate them gives totals too small to count, see
    #: nao_lab.estimation.weight_shift)
    reads_foot_contact = True

    def __init__(
        self,
        url: str = names_.DEFAULT_URL,
        *,
        fraction_max_speed: float = 1.0,
        command_mode: str = "almotion",
        call_deadline_s: float = 0.020,
        max_missed_deadlines: int = 25,
        connect_timeout_s: float = 3.0,
        posture_timeout_s: float = 20.0,
        posture_speed: float = 0.5,
        dcm_delay_s: float = 0.020,
        robot_version: str = "V6",
        clock: Clock | None = None,
        monitor_period_s: float = 1.0,
        disable_autonomous_life: bool = True,
        min_battery_percent: float = 20.0,
    ):
        validate_naoqi_url(url)
        if not 0.0 < fraction_max_speed <= 1.0:
            raise ConfigError(f"fraction_max_speed must be in (0, 1], got {fraction_max_speed}", field="naoqi.fraction_max_speed")
        if command_mode not in COMMAND_MODES:
            raise ConfigError(f"unknown command mode '{command_mode}'; choose one of {', '.join(COMMAND_MODES)}", field="naoqi.mode")
        for field_name, value in (
            ("call_deadline_s", call_deadline_s),
            ("connect_timeout_s", connect_timeout_s),
            ("posture_timeout_s", posture_timeout_s),
            ("dcm_delay_s", dcm_delay_s),
        ):
            if not value > 0.0:
                raise ConfigError(f"{field_name} must be positive, got {value}", field=f"naoqi.{field_name}")
        if int(max_missed_deadlines) < 1:
            raise ConfigError(f"max_missed_deadlines must be >= 1, got {max_missed_deadlines}", field="naoqi.max_missed_deadlines")
        if not 0.0 < posture_speed <= 1.0:
            raise ConfigError(f"posture_speed must be in (0, 1], got {posture_speed}", field="naoqi.posture_speed")
        if monitor_period_s < 0.0:
            raise ConfigError(f"monitor_period_s must be >= 0, got {monitor_period_s}", field="naoqi.monitor_period_s")
        params = robot_params(robot_version)
        self.url = url
        self.fraction_max_speed = float(fraction_max_speed)
        self.command_mode = command_mode
        self.call_deadline_s = float(call_deadline_s)
        self.max_missed_deadlines = int(max_missed_deadlines)
        self.connect_timeout_s = float(connect_timeout_s)
        self.posture_timeout_s = float(posture_timeout_s)
        self.posture_speed = float(posture_speed)
        self.dcm_delay_s = float(dcm_delay_s)
        self.monitor_period_s = float(monitor_period_s)
        self.disable_autonomous_life = disable_autonomous_life
        self.min_battery_percent = float(min_battery_percent)
        self._clock_ns = (clock if clock is not None else MonotonicClock()).now_ns
        self._joint_names: tuple[str, ...] = JOINT_NAMES
        self._index = {name: i for i, name in enumerate(self._joint_names)}
        self._lower_rad = np.array([params.joint(n).lower_rad for n in self._joint_names])
        self._upper_rad = np.array([params.joint(n).upper_rad for n in self._joint_names])
        self._session: Any = None
        self._services: dict[str, Any] = {}
        # the peer is the emulator: it registers its control service, which no NAO has
        self._emulated = False
        self._signal_links: list[tuple[Any, Any, int]] = []
        self._events: collections.deque[RobotEvent] = collections.deque()
        self._events_lock = threading.Lock()
        self._lost_reason: str | None = None
        self._closing = False
        self._calls = CallLog()
        # the control loop's reads and commands in flight (see read_joint_state)
        self._sensor_keys: list[str] = []
        self._joints_from_memory = False
        self._reads: collections.deque[tuple[CallInFlight, CallInFlight | None]] = collections.deque()
        self._sends: collections.deque[CallInFlight] = collections.deque()
        self._latest: JointState | None = None
        self._missed_in_a_row = 0
        self._last_sent_rad: np.ndarray | None = None
        self._dcm_offset_ms = 0
        self._monitor: threading.Thread | None = None
        self._monitor_stop = threading.Event()
        self._reported_hot: set[str] = set()
        self.battery_percent: float | None = None
        self._clamp_warning = _RateLimitedWarning()
        self._nan_warning = _RateLimitedWarning()
        self.clamped_count = 0
        self.nan_count = 0

    # ----------------------------------------------------------------- link

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The 24 NAOqi joint names this backend reads and commands (hands excluded)."""
        return self._joint_names

    @property
    def connected(self) -> bool:
        """Whether the link is open and not lost."""
        return self._session is not None and self._lost_reason is None

    def connect(self) -> None:
        """Connect to NAOqi, find its services and subscribe to the fall manager's events.

        Raises:
            MissingDependencyError: qi is not installed.
            RobotConnectionError: NAOqi does not answer within the connect timeout, or the
                peer has no ALMotion (or no DCM in "dcm" mode).
        """
        if self._session is not None:
            return
        qi = load_qi()
        start_s = time.monotonic()
        self._probe()
        remaining_s = max(0.05, self.connect_timeout_s - (time.monotonic() - start_s))
        session = qi.Session()
        timeout_ms = max(1, int(remaining_s * 1000))
        future = session.connect(self.url, _async=True)
        try:
            future.value(timeout_ms)
        except RuntimeError as error:
            timed_out = future.isRunning()
            future.cancel()
            session.close()
            reason = f"no answer within {self.connect_timeout_s:g} s" if timed_out else _first_line(error)
            raise RobotConnectionError(
                f"cannot connect to NAOqi: {reason}; check that the robot (or `nao-lab fake-naoqi`) runs and that the address is right",
                self.url,
            ) from None
        self._session = session
        self._lost_reason = None
        self._closing = False
        try:
            self._find_services(timeout_ms)
            self._subscribe()
            if self.command_mode == "dcm":
                self._prepare_dcm()
            self._choose_sensor_reads()
            self._start_monitor()
        except BaseException:
            self.close()
            raise

    def _probe(self) -> None:
        """Open and close a plain TCP connection to the address first.

        libqi 3.1 never completes a refused connect, and then hangs in Session.close, in a
        process that loaded coal (pinocchio's collision library) before qi: measured here,
        and every trial process loads pinocchio first. The probe keeps qi away from
        addresses nobody listens on, and gives the operating system's reason.
        """
        host, port = validate_naoqi_url(self.url)
        try:
            with socket.create_connection((host, port), timeout=self.connect_timeout_s):
                pass
        except TimeoutError:
            reason = f"no answer within {self.connect_timeout_s:g} s"
        except OSError as error:
            reason = error.strerror or str(error)
        else:
            return
        raise RobotConnectionError(
            f"cannot connect to NAOqi: {reason}; check that the robot (or `nao-lab fake-naoqi`) runs and that the address is right",
            self.url,
        )

    def _find_services(self, timeout_ms: int) -> None:
        try:
            available = {info[0] if not isinstance(info, dict) else info["name"] for info in self._session.services()}
        except RuntimeError as error:
            raise RobotConnectionError(f"cannot list NAOqi services: {_first_line(error)}", self.url) from None
        self._emulated = CONTROL_SERVICE in available
        if "ALMotion" not in available:
            raise RobotConnectionError(f"the NAOqi peer has no ALMotion service (it offers: {', '.join(sorted(available)) or 'nothing'})", self.url)
        if self.command_mode == "dcm" and "DCM" not in available:
            raise RobotConnectionError("command mode 'dcm' needs the DCM service, which the NAOqi peer does not offer", self.url)
        for name in ("ALMotion", *_OPTIONAL_SERVICES, WORLD_SERVICE):
            if name not in available:
                continue
            future = self._session.service(name, _async=True)
            try:
                self._services[name] = future.value(timeout_ms)
            except RuntimeError as error:
                if name == "ALMotion":
                    raise RobotConnectionError(f"cannot open ALMotion: {_first_line(error)}", self.url) from None
                _LOG.warning("NAOqi service %s is listed but cannot be opened: %s", name, _first_line(error))
        missing = [n for n in _OPTIONAL_SERVICES if n not in self._services and n != "DCM"]
        if missing:
            _LOG.info("NAOqi peer lacks %s; the backend works without them", ", ".join(missing))

    def _subscribe(self) -> None:
        link = self._session.disconnected.connect(self._on_disconnected)
        self._signal_links.append((self._session, self._session.disconnected, link))
        memory = self._services.get("ALMemory")
        if memory is None:
            _LOG.warning("NAOqi peer has no ALMemory: fall-manager events cannot be received")
            return
        for key, kind in names_.FALL_EVENTS.items():
            try:
                subscriber = memory.subscriber(key)
                link = subscriber.signal.connect(lambda value, key=key, kind=kind: self._on_fall_event(key, kind, value))
            except (RuntimeError, AttributeError) as error:
                _LOG.warning("cannot subscribe to the NAOqi event %s: %s", key, _first_line(error))
                continue
            # The subscriber object must stay alive, or the signal stops being delivered.
            self._signal_links.append((subscriber, subscriber.signal, link))

    def _on_disconnected(self, reason: Any = "") -> None:
        # Runs on a qi thread: only record, never call back into qi.
        if self._closing:
            return
        self._mark_lost(f"disconnected ({reason})" if reason else "disconnected")

    def _mark_lost(self, reason: str) -> None:
        # The disconnected signal and a failing call race to notice a dead link: one event.
        with self._events_lock:
            if self._lost_reason is not None:
                return
            self._lost_reason = reason
        self._push_event("link_lost", f"the link to NAOqi at {self.url} was lost: {reason}")

    def _on_fall_event(self, key: str, kind: str, value: Any) -> None:
        # robotHasFallen and ALMotion/RobotIsFalling also fire with a false value when the
        # condition ends; only the rising edge is a fall.
        if self._closing or not value:
            return
        self._push_event(kind, f"NAOqi fall manager raised {key}")

    def _push_event(self, kind: str, message: str) -> None:
        with self._events_lock:
            self._events.append(RobotEvent(stamp_ns=self._clock_ns(), kind=kind, message=message))

    def close(self) -> None:
        """Unsubscribe and close the session. Idempotent; never changes stiffness."""
        if self._session is None:
            return
        self._closing = True
        self._monitor_stop.set()
        if self._monitor is not None:
            self._monitor.join(timeout=SLOW_CALL_DEADLINE_S + 1.0)
            self._monitor = None
        self._collect_sends()
        for call in [*self._sends, *(c for pair in self._reads for c in pair if c is not None)]:
            self._record_in_flight(call, ok=False)
        self._sends.clear()
        self._reads.clear()
        for _owner, signal, link in self._signal_links:
            try:
                signal.disconnect(link)
            except (RuntimeError, AttributeError):
                pass  # the link is gone already; nothing to release
        self._signal_links.clear()
        self._services.clear()
        try:
            self._session.close()
        except RuntimeError:
            pass
        self._session = None

    # ----------------------------------------------------------------- calls

    def _call(self, service: str, method: str, *args: Any, deadline_s: float | None = None) -> Any:
        """Call ``service.method(*args)`` under a deadline and record its latency."""
        label = f"{service}.{method}"
        self._check_link(label)
        proxy = self._services.get(service)
        if proxy is None:
            raise RobotConnectionError(f"the NAOqi peer has no {service} service, needed for {label}", self.url)
        deadline_s = self.call_deadline_s if deadline_s is None else deadline_s
        stamp_ns = self._clock_ns()
        start_ns = time.perf_counter_ns()
        try:
            future = getattr(proxy, method)(*args, _async=True)
        except AttributeError:
            self._record(label, stamp_ns, start_ns, ok=False)
            raise RobotConnectionError(f"the NAOqi peer's {service} has no method {method}", self.url) from None
        except RuntimeError as error:
            self._record(label, stamp_ns, start_ns, ok=False)
            raise self._call_error(label, _first_line(error)) from None
        try:
            value = future.value(max(1, int(math.ceil(deadline_s * 1000))))
        except RuntimeError as error:
            timed_out = future.isRunning()
            if timed_out:
                future.cancel()
            self._record(label, stamp_ns, start_ns, ok=False)
            reason = f"no reply within the {deadline_s * 1000:.0f} ms deadline" if timed_out else _first_line(error)
            raise self._call_error(label, reason) from None
        self._record(label, stamp_ns, start_ns, ok=True)
        return value

    def _call_error(self, label: str, reason: str) -> RobotConnectionError:
        if self._session is not None and not self._session.isConnected():
            self._mark_lost("disconnected")
        lost = "; the link to NAOqi is lost" if self._lost_reason is not None else ""
        return RobotConnectionError(f"{label} failed: {reason}{lost}", self.url)

    def _record(self, label: str, stamp_ns: int, start_ns: int, ok: bool) -> None:
        self._calls.add(label, stamp_ns, (time.perf_counter_ns() - start_ns) * 1e-9, ok)

    def _record_in_flight(self, call: CallInFlight, ok: bool) -> None:
        latency_s = call.latency_s if call.latency_s is not None else call.age_s()
        self._calls.add(call.method, call.stamp_ns, latency_s, ok)

    def _start_call(self, service: str, method: str, *args: Any) -> CallInFlight:
        """Issue ``service.method(*args)`` without waiting (a control-loop call)."""
        label = f"{service}.{method}"
        self._check_link(label)
        proxy = self._services.get(service)
        if proxy is None:
            raise RobotConnectionError(f"the NAOqi peer has no {service} service, needed for {label}", self.url)
        stamp_ns = self._clock_ns()
        try:
            future = getattr(proxy, method)(*args, _async=True)
        except AttributeError:
            raise RobotConnectionError(f"the NAOqi peer's {service} has no method {method}", self.url) from None
        except RuntimeError as error:
            raise self._call_error(label, _first_line(error)) from None
        return CallInFlight(label, future, stamp_ns, self.call_deadline_s, self._clock_ns)

    def _check_link(self, label: str) -> None:
        if self._session is None:
            raise RobotConnectionError(f"{label} called while not connected; call connect() first", self.url)
        if self._lost_reason is not None:
            raise RobotConnectionError(f"{label} not sent: the link to NAOqi is lost ({self._lost_reason})", self.url)

    def drain_call_records(self) -> list[NaoqiCallRecord]:
        """The qi calls made since the last drain, oldest first (for the trial log)."""
        return self._calls.drain()

    def call_latencies_s(self, method: str) -> np.ndarray:
        """Latencies [s] of the recent calls of ``method`` ("ALMotion.setAngles", ...)."""
        return self._calls.latencies_s(method)

    def latency_summary(self) -> dict[str, LatencySummary]:
        """Latency statistics per qi method, over the recent calls."""
        return self._calls.summary()

    # ----------------------------------------------------------------- joints

    def _choose_sensor_reads(self) -> None:
        """Find how this peer's sensors are read in one call, by one blocking read now.

        A NAO publishes every joint's angle, the inertial unit and the foot pressure totals
        in ALMemory: one ``getListData`` reads them all. A peer whose ALMemory lacks the joint
        keys has its joints read with ``ALMotion.getAngles`` beside it; one without ALMemory
        has no inertial unit or FSR for the trial to read.
        """
        joint_keys = [names_.joint_position_sensor_key(n) for n in self._joint_names]
        self._joints_from_memory = self._memory_has(joint_keys)
        self._sensor_keys = joint_keys if self._joints_from_memory else []
        for group in (list(names_.TORSO_ANGLE_KEYS), list(names_.FOOT_WEIGHT_KEYS)):
            if self._memory_has(group):
                self._sensor_keys += group
        if names_.TORSO_ANGLE_KEYS[0] not in self._sensor_keys:
            _LOG.warning("the NAOqi peer publishes no inertial unit in ALMemory: falls are seen only by its fall manager")
        self._latest = None
        self._latest = self.read_joint_state()

    def _memory_has(self, keys: list[str]) -> bool:
        """Whether ALMemory answers ``getListData(keys)`` with a number for every key (NAOqi
        raises for a key it does not know; some peers answer None)."""
        if "ALMemory" not in self._services:
            return False
        try:
            values = self._call("ALMemory", "getListData", keys, deadline_s=SLOW_CALL_DEADLINE_S)
        except RobotConnectionError as error:
            if self._lost_reason is not None:
                raise
            _LOG.info("ALMemory does not read %s...: %s", keys[0], error)
            return False
        return values is not None and len(values) == len(keys) and all(_is_number(v) for v in values)

    @property
    def reads_body_sensors(self) -> bool:
        """Whether joint states carry the inertial unit's angles and the FSR totals."""
        return names_.TORSO_ANGLE_KEYS[0] in self._sensor_keys

    def request_state(self) -> None:
        """Start reading the sensors now, for the next :meth:`read_joint_state`.

        The trial calls it a few milliseconds before each tick, so that the tick collects a
        reply that has already arrived. Never waits.
        """
        if sum(1 for calls in self._reads if not all(c is None or c.finished for c in calls)) >= MAX_READS_IN_FLIGHT:
            return  # the peer is behind: do not pile up more
        memory_read = self._start_call("ALMemory", "getListData", self._sensor_keys) if self._sensor_keys else None
        motion_read = None
        if not self._joints_from_memory:
            motion_read = self._start_call("ALMotion", "getAngles", list(self._joint_names), True)
        first = motion_read if motion_read is not None else memory_read
        self._reads.append((first, memory_read if motion_read is not None else None))

    def read_joint_state(self) -> JointState:
        """The newest sensor reading: joints, and the inertial unit and FSR when the peer has them.

        It collects the read started by :meth:`request_state` (or starts one), waiting at
        most ``READ_WAIT_S`` for it; a reply not there yet leaves the previous reading in
        place and is used by a later tick. A tick at which a read or a command has waited
        past ``call_deadline_s`` counts a missed deadline; ``max_missed_deadlines`` ticks in
        a row abort.
        The stamp is the midpoint between request and reply: the best estimate of when the
        robot read its sensors without a shared clock.

        Raises:
            RobotConnectionError: The link is lost, a reply is an error, or too many
                deadlines were missed in a row.
        """
        self._check_link("read_joint_state")
        if not self._reads or self._reads[-1][0].age_s() > self.call_deadline_s:
            self.request_state()  # nothing requested for this tick (or only long ago)
        # the first reading is waited for (a connect); later ones at most READ_WAIT_S: a reply
        # that comes later is used by the next tick
        wait_s = SLOW_CALL_DEADLINE_S if self._latest is None else READ_WAIT_S
        for call in self._reads[-1]:
            if call is not None:
                call.wait(min(wait_s, max(call.deadline_s, wait_s) - call.age_s()))
        while self._reads and all(c is None or c.finished for c in self._reads[0]):
            self._latest = self._decode_read(*self._reads.popleft())
        self._collect_sends()
        # a miss: a call still waiting past its deadline (a slow link's replies that come
        # within it are no miss, even when a tick has moved on)
        late = any(c is not None and c.overdue() for calls in self._reads for c in calls) or any(call.overdue() for call in self._sends)
        self._missed_in_a_row = self._missed_in_a_row + 1 if late else 0
        if self._missed_in_a_row >= self.max_missed_deadlines or self._latest is None:
            waited_s = max([c.age_s() for pair in self._reads for c in pair if c is not None] + [c.age_s() for c in self._sends] + [0.0])
            # not marked lost: a robot that stalls may answer again, and the safe stop must try it
            raise RobotConnectionError(
                f"no reply from NAOqi within the {self.call_deadline_s * 1000:.0f} ms deadline for {self._missed_in_a_row} "
                f"control ticks in a row (the oldest call has waited {waited_s:.2f} s): the robot does not answer",
                self.url,
            )
        return self._latest

    def _decode_read(self, first: CallInFlight, second: CallInFlight | None) -> JointState:
        """A JointState from a finished read (getListData alone, or getAngles and getListData)."""
        values = {}
        for call in (first, second):
            if call is None:
                continue
            ok = call.on_time()
            self._record_in_flight(call, ok=ok)
            if call.future.hasError():
                raise self._call_error(call.method, _first_line(RuntimeError(call.future.error())))
            values[call.method] = call.future.value()
        count = len(self._joint_names)
        memory = dict(zip(self._sensor_keys, values.get("ALMemory.getListData", [])))
        joints = memory_values(memory, self._sensor_keys[:count]) if self._joints_from_memory else values.get("ALMotion.getAngles", [])
        positions_rad = np.array(joints, dtype=float)
        if positions_rad.shape != (count,) or not np.all(np.isfinite(positions_rad)):
            raise RobotConnectionError(f"the NAOqi peer returned {positions_rad.size} joint angles for {count} joints, or non-finite ones", self.url)
        torso_angles_rad = memory_values(memory, names_.TORSO_ANGLE_KEYS)
        foot_weight_kg = memory_values(memory, names_.FOOT_WEIGHT_KEYS)
        replies = [c.replied_ns for c in (first, second) if c is not None and c.replied_ns is not None]
        stamp_ns = (first.stamp_ns + max(replies)) // 2 if replies else first.stamp_ns
        return JointState(
            stamp_ns,
            self._joint_names,
            positions_rad,
            None if torso_angles_rad is None else tuple(torso_angles_rad),
            None if foot_weight_kg is None else tuple(foot_weight_kg),
        )

    def _collect_sends(self) -> None:
        """Record the commands whose replies arrived; a command the peer rejected is a fault."""
        while self._sends and self._sends[0].finished:
            call = self._sends.popleft()
            self._record_in_flight(call, ok=call.on_time())
            if call.future.hasError() and not self._closing:
                raise self._call_error(call.method, _first_line(RuntimeError(call.future.error())))

    def sanitize_targets(self, names: tuple[str, ...], positions_rad: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
        """The command that would be sent for these targets: NaN-free, clamped, hips equal.

        Args:
            names: NAOqi joint names.
            positions_rad: Targets [rad], in the order of ``names``.

        Returns:
            Names and finite, clamped targets [rad]; NaN targets are dropped, and when either
            HipYawPitch is present both are, with LHipYawPitch's value if it is finite.

        Raises:
            UnknownJointError: A name is not one of :attr:`joint_names`.
            ValueError: ``names`` and ``positions_rad`` differ in length.
        """
        positions_rad = np.asarray(positions_rad, dtype=float).reshape(-1)
        if len(names) != positions_rad.size:
            raise ValueError(f"{len(names)} joint names for {positions_rad.size} targets")
        targets: dict[str, float] = {}
        dropped = []
        for name, value in zip(names, positions_rad):
            if name not in self._index:
                raise UnknownJointError(name, self._joint_names)
            if math.isfinite(value):
                targets[name] = float(value)
            else:
                dropped.append(name)
        if dropped:
            self.nan_count += len(dropped)
            self._nan_warning.warn(f"non-finite targets for {', '.join(dropped)} dropped; those joints keep their previous target")
        left, right = HIP_COUPLING
        if left in targets:
            targets[right] = targets[left]
        elif right in targets:
            targets[left] = targets[right]
        out_names = tuple(n for n in self._joint_names if n in targets)
        index = np.array([self._index[n] for n in out_names], dtype=int)
        values = np.array([targets[n] for n in out_names], dtype=float)
        clamped = np.clip(values, self._lower_rad[index], self._upper_rad[index])
        outside = np.flatnonzero(clamped != values)
        if outside.size:
            self.clamped_count += int(outside.size)
            worst = outside[np.argmax(np.abs(clamped - values)[outside])]
            self._clamp_warning.warn(
                f"{outside.size} targets clamped to joint limits, worst {out_names[worst]} {values[worst]:.4f} rad -> {clamped[worst]:.4f} rad"
            )
        return out_names, clamped

    def send_joint_targets(self, names: tuple[str, ...], positions_rad: np.ndarray) -> None:
        """Send joint targets [rad]: clamped, NaN-free, hips equal (see :meth:`sanitize_targets`).

        The command is sent without waiting for its reply; the reply is collected on a later
        tick (see :meth:`read_joint_state`).

        Raises:
            RobotConnectionError: The link is lost, or an earlier command was rejected.
            UnknownJointError: A name is not a NAOqi joint name this backend commands.
        """
        out_names, values = self.sanitize_targets(tuple(names), positions_rad)
        if not out_names:
            return
        self._collect_sends()
        if self.command_mode == "dcm":
            self._send_dcm(out_names, values)
        else:
            # qi transports plain Python floats, not numpy scalars; the reply is collected later
            self._sends.append(self._start_call("ALMotion", "setAngles", list(out_names), [float(v) for v in values], self.fraction_max_speed))
        if self._last_sent_rad is None:
            self._last_sent_rad = np.full(len(self._joint_names), np.nan)
        self._last_sent_rad[[self._index[n] for n in out_names]] = values

    def last_sent_targets_rad(self) -> np.ndarray | None:
        """The last target sent per joint [rad] (NaN for joints never commanded), or None."""
        return None if self._last_sent_rad is None else self._last_sent_rad.copy()

    def _prepare_dcm(self) -> None:
        keys = [names_.joint_position_actuator_key(n) for n in self._joint_names]
        self._call("DCM", "createAlias", [names_.DCM_ALIAS, keys], deadline_s=SLOW_CALL_DEADLINE_S)
        # DCM time is in integer ms on the robot's clock: measure its offset once so that each
        # tick costs one call, not two.
        start_ms = time.monotonic_ns() // 1_000_000
        dcm_ms = int(self._call("DCM", "getTime", 0, deadline_s=SLOW_CALL_DEADLINE_S))
        end_ms = time.monotonic_ns() // 1_000_000
        self._dcm_offset_ms = dcm_ms - (start_ms + end_ms) // 2

    def _send_dcm(self, out_names: tuple[str, ...], values: np.ndarray) -> None:
        # The alias covers every joint: joints not commanded this tick keep their last target,
        # or their measured angle before the first command.
        full = self._last_sent_rad.copy() if self._last_sent_rad is not None else np.full(len(self._joint_names), np.nan)
        full[[self._index[n] for n in out_names]] = values
        if np.isnan(full).any() and self._latest is not None:
            full = np.where(np.isnan(full), self._latest.positions_rad, full)
        command_ms = time.monotonic_ns() // 1_000_000 + self._dcm_offset_ms + int(round(self.dcm_delay_s * 1000))
        self._sends.append(
            self._start_call(
                "DCM",
                "setAlias",
                [names_.DCM_ALIAS, "ClearAll", "time-separate", 0, [int(command_ms)], [[float(v)] for v in full]],
            )
        )

    # ----------------------------------------------------------------- stiffness and posture

    def set_stiffness(self, stiffness: float, duration_s: float) -> None:
        """Ramp the whole body's stiffness with ``ALMotion.stiffnessInterpolation`` (blocking).

        Raising stiffness starts a trial, so it is refused while a joint is 'hot' or worse.

        Raises:
            ConfigError: ``stiffness`` is outside [0, 1] or ``duration_s`` is negative.
            HotJointError: A joint is 'hot' or worse and stiffness would rise.
            RobotConnectionError: The call failed or missed its deadline.
        """
        if not 0.0 <= stiffness <= 1.0:
            raise ConfigError(f"stiffness must be in [0, 1], got {stiffness}", field="stiffness")
        if not duration_s >= 0.0:
            raise ConfigError(f"stiffness ramp duration must be >= 0 s, got {duration_s}", field="duration_s")
        if stiffness > 0.0:
            self.check_temperatures()
        self._call(
            "ALMotion",
            "stiffnessInterpolation",
            "Body",
            float(stiffness),
            float(duration_s),
            deadline_s=duration_s + max(1.0, self.call_deadline_s),
        )

    def read_stiffness(self) -> float | None:
        """The legs' lowest stiffness, from ``ALMotion.getStiffnesses``; None when the peer
        cannot tell (it has no such method, or answers no numbers).

        Raises:
            RobotConnectionError: The link is lost.
        """
        names = list(LEG_JOINTS["left"] + LEG_JOINTS["right"])
        try:
            values = self._call("ALMotion", "getStiffnesses", names, deadline_s=SLOW_CALL_DEADLINE_S)
        except RobotConnectionError as error:
            if self._lost_reason is not None:
                raise
            _LOG.warning("cannot read the stiffness from NAOqi: %s", error)
            return None
        numbers = [float(v) for v in values or () if _is_number(v)]
        return min(numbers) if numbers else None

    def wake_up(self) -> None:
        """Prepare for a trial: check temperatures, turn Autonomous Life off, ``ALMotion.wakeUp``.

        wakeUp ramps stiffness on and goes to a standing posture if needed.

        Raises:
            HotJointError: A joint is 'hot' or worse.
            RobotConnectionError: A call failed or missed its deadline.
        """
        self.check_temperatures()
        self._wake()

    def _wake(self) -> None:
        """Autonomous Life off (when asked), then ``ALMotion.wakeUp``; no checks."""
        if self.disable_autonomous_life and "ALAutonomousLife" in self._services:
            if self._call("ALAutonomousLife", "getState", deadline_s=self.posture_timeout_s) != "disabled":
                self._call("ALAutonomousLife", "setState", "disabled", deadline_s=self.posture_timeout_s)
        self._call("ALMotion", "wakeUp", deadline_s=self.posture_timeout_s)

    def start_up(self) -> list[str]:
        """A real NAO's start: the checks, Autonomous Life off, wake up, StandInit if not standing.

        Nothing moves before the checks pass (:meth:`check_ready`).

        Raises:
            HotJointError, RobotNotReadyError: A check failed; the message says what to do.
            RobotConnectionError: A call failed or missed its deadline.
        """
        report = self.check_ready()
        self._wake()  # the temperatures were just checked
        report.append("Autonomous Life off, woken up (stiffness on)" if self.disable_autonomous_life else "woken up (stiffness on)")
        family = self.posture_family()
        if family == "Standing":
            # whether both soles are down is the trial's to tell, from the sensors
            report.append("ALRobotPosture's posture family: Standing")
        elif "ALRobotPosture" in self._services:
            self.go_to_stand_init()
            report.append(f"posture family was {family}: went to {names_.STAND_POSTURE}")
        else:
            report.append("no ALRobotPosture: the robot stays in the posture wakeUp left it in")
        return report

    def go_to_stand_init(self) -> None:
        """``ALRobotPosture.goToPosture("StandInit", posture_speed)`` (blocking).

        Raises:
            RobotConnectionError: The call failed, or the posture was not reached.
        """
        reached = self._call("ALRobotPosture", "goToPosture", names_.STAND_POSTURE, self.posture_speed, deadline_s=self.posture_timeout_s)
        if reached is False:
            raise RobotConnectionError(f"ALRobotPosture could not reach {names_.STAND_POSTURE}", self.url)

    def stand(self) -> None:
        """Go to the StandInit posture with stiffness on (the safe stop).

        Uses ``ALRobotPosture.goToPosture`` when the peer has it, ``ALMotion.wakeUp`` otherwise.

        Raises:
            RobotConnectionError: The call failed, missed its deadline, or the posture was not reached.
        """
        if "ALRobotPosture" in self._services:
            self.go_to_stand_init()
        else:
            self._call("ALMotion", "wakeUp", deadline_s=self.posture_timeout_s)

    def rest(self) -> None:
        """Crouch and turn stiffness off (``ALMotion.rest``). Only on explicit request."""
        self._call("ALMotion", "rest", deadline_s=self.posture_timeout_s)

    # ----------------------------------------------------------------- info and events

    def read_temperatures(self) -> tuple[dict[str, float], dict[str, int]]:
        """Joint temperatures [deg C] and temperature states (0 regular .. 3 critically hot).

        Both are empty when the peer has no ALMemory.
        """
        if "ALMemory" not in self._services:
            return {}, {}
        keys = [names_.joint_temperature_key(n) for n in self._joint_names]
        keys += [names_.joint_temperature_state_key(n) for n in self._joint_names]
        values = self._call("ALMemory", "getListData", keys, deadline_s=SLOW_CALL_DEADLINE_S)
        count = len(self._joint_names)
        temperatures_c = {n: float(v) for n, v in zip(self._joint_names, values[:count]) if v is not None}
        states = {n: int(v) for n, v in zip(self._joint_names, values[count:]) if v is not None}
        return temperatures_c, states

    def check_temperatures(self) -> None:
        """Refuse to start while a joint is 'hot' or worse.

        Raises:
            HotJointError: Naming the hottest joint (and listing the others that are hot).
        """
        temperatures_c, states = self.read_temperatures()
        if not states and "ALMemory" not in self._services:
            _LOG.warning("NAOqi peer has no ALMemory: joint temperatures are not checked")
            return
        refuse_hot_joints(temperatures_c, states)

    def info(self) -> RobotInfo:
        """Body ID, NAOqi version, battery and joint temperatures, for the trial metadata.

        Items the peer cannot tell are "unknown" (or None / empty).
        """
        deadline_s = SLOW_CALL_DEADLINE_S
        body_id = "unknown"
        version = "unknown"
        battery_percent: float | None = None
        if "ALMemory" in self._services:
            try:
                body_id = str(self._call("ALMemory", "getData", names_.BODY_ID_KEY, deadline_s=deadline_s))
            except RobotConnectionError as error:
                if self._lost_reason is not None:
                    raise
                _LOG.info("body ID unavailable: %s", error)
        if "ALSystem" in self._services:
            version = str(self._call("ALSystem", "systemVersion", deadline_s=deadline_s))
        battery_percent = self._read_battery_percent()
        temperatures_c, states = self.read_temperatures()
        return RobotInfo(
            backend="naoqi",
            body_id=body_id,
            version=version,
            battery_percent=battery_percent,
            temperatures_c=temperatures_c,
            temperature_states=states,
            fall_manager_on=self.fall_manager_enabled(),
            emulated=self._emulated,
            landing=self.landing,
        )

    def _read_battery_percent(self) -> float | None:
        """The battery charge [%] from ALBattery, else from ALMemory; None when neither tells."""
        if "ALBattery" in self._services:
            return float(self._call("ALBattery", "getBatteryCharge", deadline_s=SLOW_CALL_DEADLINE_S))
        if "ALMemory" in self._services:
            try:
                return 100.0 * float(self._call("ALMemory", "getData", names_.BATTERY_CHARGE_KEY, deadline_s=SLOW_CALL_DEADLINE_S))
            except RobotConnectionError as error:
                if self._lost_reason is not None:
                    raise
                _LOG.info("battery charge unavailable: %s", error)
        return None

    def fall_manager_enabled(self) -> bool | None:
        """Whether NAO's fall manager is on (``ALMotion.getFallManagerEnabled``); None when the
        peer cannot tell."""
        try:
            return bool(self._call("ALMotion", "getFallManagerEnabled", deadline_s=SLOW_CALL_DEADLINE_S))
        except RobotConnectionError as error:
            if self._lost_reason is not None:
                raise
            _LOG.warning("cannot ask NAOqi whether the fall manager is on: %s", error)
            return None

    def check_ready(self) -> list[str]:
        """The start-up checks, before anything moves: joint temperatures, battery, fall manager.

        Returns:
            What was checked, one line each (for the trial's log).

        Raises:
            HotJointError: A joint is 'hot' or worse.
            RobotNotReadyError: The battery is below :attr:`min_battery_percent` or the fall
                manager is off; the message says what to do.
        """
        self.check_temperatures()
        report = ["joint temperatures: all regular" if "ALMemory" in self._services else "joint temperatures: not published by this peer"]
        battery_percent = self._read_battery_percent()
        if battery_percent is not None and battery_percent < self.min_battery_percent:
            raise RobotNotReadyError(f"the battery is at {battery_percent:.0f} % (a trial needs {self.min_battery_percent:.0f} %): charge the robot first")
        report.append("battery: not published by this peer" if battery_percent is None else f"battery: {battery_percent:.0f} %")
        enabled = self.fall_manager_enabled()
        if enabled is False:
            raise RobotNotReadyError(
                "NAO's fall manager is off: a falling robot would not protect itself. Enable it with "
                "ALMotion.setFallManagerEnabled(True) (on NAOqi 2.x first allow it on the robot's web page, "
                "Settings > Advanced) and start again"
            )
        report.append("fall manager: on" if enabled else "fall manager: unknown (the peer cannot tell)")
        return report

    def posture_family(self) -> str:
        """``ALRobotPosture.getPostureFamily()`` ("Standing", "Sitting", ...), "Unknown" without it."""
        if "ALRobotPosture" not in self._services:
            return "Unknown"
        try:
            return str(self._call("ALRobotPosture", "getPostureFamily", deadline_s=SLOW_CALL_DEADLINE_S))
        except RobotConnectionError:
            if self._lost_reason is not None:
                raise
        # an older peer: the posture's name tells the family of the standing ones
        posture = str(self._call("ALRobotPosture", "getPosture", deadline_s=SLOW_CALL_DEADLINE_S))
        return "Standing" if posture.startswith("Stand") else "Unknown"

    def poll_events(self) -> list[RobotEvent]:
        """Fall-manager events, a lost link, and joints turning hot, since the last call.

        Never calls the robot: the temperatures are read by a background monitor.
        """
        with self._events_lock:
            events = list(self._events)
            self._events.clear()
        return events

    def _start_monitor(self) -> None:
        if self.monitor_period_s <= 0.0 or "ALMemory" not in self._services:
            return
        self._monitor_stop.clear()
        self._monitor = threading.Thread(target=self._monitor_loop, name="nao-lab-naoqi-monitor", daemon=True)
        self._monitor.start()

    def _monitor_loop(self) -> None:
        """Joint temperatures and the battery, about once per ``monitor_period_s``, off the
        control loop (48 ALMemory keys take longer than a tick can wait)."""
        while not self._monitor_stop.wait(self.monitor_period_s):
            if not self.connected:
                return
            try:
                temperatures_c, states = self.read_temperatures()
                self.battery_percent = self._read_battery_percent()
            except RobotConnectionError as error:
                _LOG.debug("monitor read failed: %s", error)
                continue
            for name, state in states.items():
                if state >= names_.HOT_TEMPERATURE_STATE and name not in self._reported_hot:
                    self._reported_hot.add(name)
                    self._push_event(
                        "hot_joint",
                        f"joint {name} is {names_.temperature_state_name(state)} ({temperatures_c.get(name, math.nan):.0f} deg C)",
                    )
                elif state < names_.HOT_TEMPERATURE_STATE:
                    self._reported_hot.discard(name)

    def emulator_world(self) -> RemoteWorldState | None:
        """The emulator's ground truth (its ``NaoLabWorld`` service), or None on a real robot.

        Not part of the Robot interface: the trial's wiring offers it as the optional
        ground-truth provider (:class:`nao_lab.world.GroundTruth`).
        """
        if WORLD_SERVICE not in self._services:
            return None
        # the emulator's clock against the trial's, once: its states come restamped on the trial's
        offset_ns = clock_offset_ns(lambda: self._call(WORLD_SERVICE, "clockNs", deadline_s=SLOW_CALL_DEADLINE_S), self._clock_ns)
        return RemoteWorldState(
            lambda: self._start_call(WORLD_SERVICE, "worldState"),
            lambda: self._call(WORLD_SERVICE, "worldState", deadline_s=SLOW_CALL_DEADLINE_S),
            self._record_in_flight,
            offset_ns,
        )


def make_naoqi_robot(url: str = names_.DEFAULT_URL, **options: Any) -> NaoqiRobot:
    """Build (not connect) the NAOqi backend for ``--robot naoqi --naoqi-url URL``.

    Args:
        url: NAOqi address ``tcp://HOST:PORT``.
        **options: Keyword arguments of :class:`NaoqiRobot` (fraction_max_speed,
            command_mode, call_deadline_s, connect_timeout_s, ...).

    Raises:
        ConfigError: The address or an option is invalid.
        MissingDependencyError: qi is not installed (checked here so that the CLI fails
            before anything else starts).
    """
    load_qi()
    return NaoqiRobot(url, **options)


def memory_values(memory: dict[str, Any], keys) -> list[float] | None:
    """The values of ``keys`` in a decoded ALMemory reply, as floats; None if one is missing."""
    values = [memory.get(key) for key in keys]
    return [float(v) for v in values] if all(_is_number(v) for v in values) else None


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _first_line(error: BaseException) -> str:
    """The first non-empty line of an error (qi appends Python tracebacks of the peer)."""
    for line in str(error).splitlines():
        if line.strip():
            return line.strip()
    return type(error).__name__
