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
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from nao_lab.clock import Clock, MonotonicClock
from nao_lab.errors import ConfigError, HotJointError, RobotConnectionError, UnknownJointError
from nao_lab.model.joints import HIP_COUPLING, JOINT_NAMES
from nao_lab.model.params import robot_params
from nao_lab.naoqi import names as names_
from nao_lab.naoqi.qi_sdk import load_qi
from nao_lab.robot.robot import JointState, Robot, RobotEvent, RobotInfo
from nao_lab.world import WorldState

_LOG = logging.getLogger(__name__)

#: Command modes: ALMotion.setAngles every tick, or DCM timed commands.
COMMAND_MODES = ("set_angles", "dcm")

_URL_PATTERN = re.compile(r"^(tcp|tcps)://([^:/\s]+):(\d+)$")

# Services the backend uses when the peer offers them; only ALMotion is required, so any
# NAOqi peer that registers ALMotion with its documented methods can run a trial.
_OPTIONAL_SERVICES = ("ALMemory", "ALBattery", "ALSystem", "ALRobotPosture", "ALAutonomousLife", "DCM")

#: Name of the emulator's ground-truth service (see nao_lab.naoqi.emulator).
WORLD_SERVICE = "NaoLabWorld"


@dataclass(frozen=True)
class NaoqiCallRecord:
    """One qi call the backend made.

    Attributes:
        stamp_ns: When the call was issued [ns], on the backend's clock.
        method: "Service.method", for instance "ALMotion.setAngles".
        latency_s: Time until the reply arrived, or until the call was given up [s].
        ok: False when the call failed or missed its deadline.
    """

    stamp_ns: int
    method: str
    latency_s: float
    ok: bool


@dataclass(frozen=True)
class LatencySummary:
    """Latency statistics of one qi method.

    Attributes:
        count: Calls made.
        median_s: Median latency [s].
        p95_s: 95th percentile latency [s].
        max_s: Largest latency [s].
        failures: Calls that failed or missed their deadline.
    """

    count: int
    median_s: float
    p95_s: float
    max_s: float
    failures: int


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


class RemoteWorldState:
    """Ground truth published by a NAOqi emulator's ``NaoLabWorld`` service (a WorldStateProvider).

    Only an emulated robot has it; the synthetic camera renders the emulated feet from it.
    """

    def __init__(self, call: Callable[[], dict[str, Any]]):
        self._call = call

    def world_state(self) -> WorldState:
        """The emulated robot's true world state, stamped on the emulator's monotonic clock [ns]."""
        reply = self._call()
        return world_state_from_wire(reply)


def world_state_to_wire(state: WorldState) -> dict[str, Any]:
    """Encode a WorldState as plain qi-transportable values (row-major 4x4 poses)."""
    return {
        "stamp_ns": int(state.stamp_ns),
        "torso": [float(v) for v in np.asarray(state.transform_torso_to_world, dtype=float).ravel()],
        "left_sole": [float(v) for v in np.asarray(state.transform_left_sole_to_world, dtype=float).ravel()],
        "right_sole": [float(v) for v in np.asarray(state.transform_right_sole_to_world, dtype=float).ravel()],
        "stance": str(state.stance),
    }


def world_state_from_wire(reply: dict[str, Any]) -> WorldState:
    """Decode :func:`world_state_to_wire`'s encoding."""
    return WorldState(
        stamp_ns=int(reply["stamp_ns"]),
        transform_torso_to_world=np.array(reply["torso"], dtype=float).reshape(4, 4),
        transform_left_sole_to_world=np.array(reply["left_sole"], dtype=float).reshape(4, 4),
        transform_right_sole_to_world=np.array(reply["right_sole"], dtype=float).reshape(4, 4),
        stance=str(reply["stance"]),
    )


class NaoqiRobot(Robot):
    """A NAO driven over NAOqi with the qi SDK.

    Args:
        url: NAOqi address, ``tcp://HOST:PORT`` (a robot listens on port 9559).
        fraction_max_speed: ALMotion.setAngles speed, a fraction (0, 1] of each joint's
            maximum speed, that bounds how fast a joint moves toward a streamed target.
        command_mode: "set_angles" (ALMotion.setAngles each tick) or "dcm" (DCM timed
            commands, linearly interpolated by the DCM every 10 ms).
        call_deadline_s: Deadline of each control-loop call (getAngles, setAngles, DCM) [s].
        connect_timeout_s: Time allowed to connect and to find ALMotion [s].
        posture_timeout_s: Deadline of the blocking posture calls (wakeUp, goToPosture, rest) [s].
        posture_speed: Speed fraction (0, 1] of goToPosture in :meth:`stand`.
        dcm_delay_s: How far in the future DCM commands are timed [s]; more than a DCM cycle.
        robot_version: Parameter table ("V6" or "V5") whose joint limits clamp the targets.
        clock: The run's clock; stamps joint states, events and call records. A
            MonotonicClock when None.
        temperature_check_period_s: How often :meth:`poll_events` re-reads the joint
            temperatures during a trial [s]; 0 disables it.
        disable_autonomous_life: Whether :meth:`wake_up` turns Autonomous Life off, which
            would otherwise move joints on its own.

    Raises:
        ConfigError: An argument is out of range.
    """

    def __init__(
        self,
        url: str = names_.DEFAULT_URL,
        *,
        fraction_max_speed: float = 0.4,
        command_mode: str = "set_angles",
        call_deadline_s: float = 0.100,
        connect_timeout_s: float = 3.0,
        posture_timeout_s: float = 20.0,
        posture_speed: float = 0.5,
        dcm_delay_s: float = 0.020,
        robot_version: str = "V6",
        clock: Clock | None = None,
        temperature_check_period_s: float = 1.0,
        disable_autonomous_life: bool = True,
    ):
        validate_naoqi_url(url)
        if not 0.0 < fraction_max_speed <= 1.0:
            raise ConfigError(f"fraction_max_speed must be in (0, 1], got {fraction_max_speed}", field="naoqi.fraction_max_speed")
        if command_mode not in COMMAND_MODES:
            raise ConfigError(f"unknown command mode '{command_mode}'; choose one of {', '.join(COMMAND_MODES)}", field="naoqi.command_mode")
        for field_name, value in (
            ("call_deadline_s", call_deadline_s),
            ("connect_timeout_s", connect_timeout_s),
            ("posture_timeout_s", posture_timeout_s),
            ("dcm_delay_s", dcm_delay_s),
        ):
            if not value > 0.0:
                raise ConfigError(f"{field_name} must be positive, got {value}", field=f"naoqi.{field_name}")
        if not 0.0 < posture_speed <= 1.0:
            raise ConfigError(f"posture_speed must be in (0, 1], got {posture_speed}", field="naoqi.posture_speed")
        if temperature_check_period_s < 0.0:
            raise ConfigError(f"temperature_check_period_s must be >= 0, got {temperature_check_period_s}", field="naoqi.temperature_check_period_s")
        params = robot_params(robot_version)
        self.url = url
        self.fraction_max_speed = float(fraction_max_speed)
        self.command_mode = command_mode
        self.call_deadline_s = float(call_deadline_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self.posture_timeout_s = float(posture_timeout_s)
        self.posture_speed = float(posture_speed)
        self.dcm_delay_s = float(dcm_delay_s)
        self.temperature_check_period_s = float(temperature_check_period_s)
        self.disable_autonomous_life = disable_autonomous_life
        self._clock_ns = (clock if clock is not None else MonotonicClock()).now_ns
        self._joint_names: tuple[str, ...] = JOINT_NAMES
        self._index = {name: i for i, name in enumerate(self._joint_names)}
        self._lower_rad = np.array([params.joint(n).lower_rad for n in self._joint_names])
        self._upper_rad = np.array([params.joint(n).upper_rad for n in self._joint_names])
        self._session: Any = None
        self._services: dict[str, Any] = {}
        self._signal_links: list[tuple[Any, Any, int]] = []
        self._events: collections.deque[RobotEvent] = collections.deque()
        self._events_lock = threading.Lock()
        self._lost_reason: str | None = None
        self._closing = False
        self._records: list[NaoqiCallRecord] = []
        self._latencies_s: dict[str, collections.deque[float]] = {}
        self._failures: dict[str, int] = collections.Counter()
        self._last_sent_rad: np.ndarray | None = None
        self._dcm_offset_ms = 0
        self._last_temperature_check_s = -math.inf
        self._reported_hot: set[str] = set()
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
                f"cannot connect to NAOqi: {reason}; check that the robot (or `nao-lab fake-naoqi`) "
                f"runs and that the address is right",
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
            f"cannot connect to NAOqi: {reason}; check that the robot (or `nao-lab fake-naoqi`) runs "
            f"and that the address is right",
            self.url,
        )

    def _find_services(self, timeout_ms: int) -> None:
        try:
            available = {info[0] if not isinstance(info, dict) else info["name"] for info in self._session.services()}
        except RuntimeError as error:
            raise RobotConnectionError(f"cannot list NAOqi services: {_first_line(error)}", self.url) from None
        if "ALMotion" not in available:
            raise RobotConnectionError(
                f"the NAOqi peer has no ALMotion service (it offers: {', '.join(sorted(available)) or 'nothing'})", self.url
            )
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
        if self._session is None:
            raise RobotConnectionError(f"{label} called while not connected; call connect() first", self.url)
        if self._lost_reason is not None:
            raise RobotConnectionError(f"{label} not sent: the link to NAOqi is lost ({self._lost_reason})", self.url)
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
        latency_s = (time.perf_counter_ns() - start_ns) * 1e-9
        self._records.append(NaoqiCallRecord(stamp_ns=stamp_ns, method=label, latency_s=latency_s, ok=ok))
        if len(self._records) > 100_000:
            # Nobody drains the records: keep the newest half rather than grow without bound.
            del self._records[:50_000]
        self._latencies_s.setdefault(label, collections.deque(maxlen=100_000)).append(latency_s)
        if not ok:
            self._failures[label] += 1

    def drain_call_records(self) -> list[NaoqiCallRecord]:
        """The qi calls made since the last drain, oldest first (for the trial log)."""
        records, self._records = self._records, []
        return records

    def call_latencies_s(self, method: str) -> np.ndarray:
        """Latencies [s] of the recent calls of ``method`` ("ALMotion.setAngles", ...)."""
        return np.array(self._latencies_s.get(method, ()), dtype=float)

    def latency_summary(self) -> dict[str, LatencySummary]:
        """Latency statistics per qi method, over the recent calls."""
        summary = {}
        for method, latencies in self._latencies_s.items():
            values = np.array(latencies, dtype=float)
            summary[method] = LatencySummary(
                count=len(values),
                median_s=float(np.median(values)),
                p95_s=float(np.percentile(values, 95)),
                max_s=float(values.max()),
                failures=int(self._failures[method]),
            )
        return summary

    # ----------------------------------------------------------------- joints

    def read_joint_state(self) -> JointState:
        """Measured angles from ``ALMotion.getAngles(names, True)``.

        The stamp is the midpoint between request and reply: the best estimate of when the
        robot read its encoders without a shared clock.
        """
        start_ns = self._clock_ns()
        values = self._call("ALMotion", "getAngles", list(self._joint_names), True)
        end_ns = self._clock_ns()
        positions_rad = np.array(values, dtype=float)
        if positions_rad.shape != (len(self._joint_names),):
            raise RobotConnectionError(
                f"ALMotion.getAngles returned {positions_rad.size} angles for {len(self._joint_names)} joints", self.url
            )
        return JointState(stamp_ns=(start_ns + end_ns) // 2, names=self._joint_names, positions_rad=positions_rad)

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
                f"{outside.size} targets clamped to joint limits, worst {out_names[worst]} "
                f"{values[worst]:.4f} rad -> {clamped[worst]:.4f} rad"
            )
        return out_names, clamped

    def send_joint_targets(self, names: tuple[str, ...], positions_rad: np.ndarray) -> None:
        """Send joint targets [rad]: clamped, NaN-free, hips equal (see :meth:`sanitize_targets`).

        Raises:
            RobotConnectionError: The call failed or missed its deadline.
            UnknownJointError: A name is not a NAOqi joint name this backend commands.
        """
        out_names, values = self.sanitize_targets(tuple(names), positions_rad)
        if not out_names:
            return
        if self.command_mode == "dcm":
            self._send_dcm(out_names, values)
        else:
            # qi transports plain Python floats, not numpy scalars.
            self._call("ALMotion", "setAngles", list(out_names), [float(v) for v in values], self.fraction_max_speed)
        if self._last_sent_rad is None:
            self._last_sent_rad = np.full(len(self._joint_names), np.nan)
        self._last_sent_rad[[self._index[n] for n in out_names]] = values

    def last_sent_targets_rad(self) -> np.ndarray | None:
        """The last target sent per joint [rad] (NaN for joints never commanded), or None."""
        return None if self._last_sent_rad is None else self._last_sent_rad.copy()

    def _prepare_dcm(self) -> None:
        keys = [names_.joint_position_actuator_key(n) for n in self._joint_names]
        self._call("DCM", "createAlias", [names_.DCM_ALIAS, keys], deadline_s=max(self.call_deadline_s, 1.0))
        # DCM time is in integer ms on the robot's clock: measure its offset once so that each
        # tick costs one call, not two.
        start_ms = time.monotonic_ns() // 1_000_000
        dcm_ms = int(self._call("DCM", "getTime", 0, deadline_s=max(self.call_deadline_s, 1.0)))
        end_ms = time.monotonic_ns() // 1_000_000
        self._dcm_offset_ms = dcm_ms - (start_ms + end_ms) // 2

    def _send_dcm(self, out_names: tuple[str, ...], values: np.ndarray) -> None:
        # The alias covers every joint: joints not commanded this tick keep their last target,
        # or their measured angle before the first command.
        full = self._last_sent_rad.copy() if self._last_sent_rad is not None else np.full(len(self._joint_names), np.nan)
        full[[self._index[n] for n in out_names]] = values
        if np.isnan(full).any():
            measured = self.read_joint_state().positions_rad
            full = np.where(np.isnan(full), measured, full)
        command_ms = time.monotonic_ns() // 1_000_000 + self._dcm_offset_ms + int(round(self.dcm_delay_s * 1000))
        self._call(
            "DCM",
            "setAlias",
            [names_.DCM_ALIAS, "ClearAll", "time-separate", 0, [int(command_ms)], [[float(v)] for v in full]],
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

    def wake_up(self) -> None:
        """Prepare for a trial: check temperatures, turn Autonomous Life off, ``ALMotion.wakeUp``.

        wakeUp ramps stiffness on and goes to a standing posture if needed.

        Raises:
            HotJointError: A joint is 'hot' or worse.
            RobotConnectionError: A call failed or missed its deadline.
        """
        self.check_temperatures()
        if self.disable_autonomous_life and "ALAutonomousLife" in self._services:
            if self._call("ALAutonomousLife", "getState", deadline_s=self.posture_timeout_s) != "disabled":
                self._call("ALAutonomousLife", "setState", "disabled", deadline_s=self.posture_timeout_s)
        self._call("ALMotion", "wakeUp", deadline_s=self.posture_timeout_s)

    def stand(self) -> None:
        """Go to the StandInit posture with stiffness on (the safe stop).

        Uses ``ALRobotPosture.goToPosture`` when the peer has it, ``ALMotion.wakeUp`` otherwise.

        Raises:
            RobotConnectionError: The call failed, missed its deadline, or the posture was not reached.
        """
        if "ALRobotPosture" in self._services:
            reached = self._call(
                "ALRobotPosture", "goToPosture", names_.STAND_POSTURE, self.posture_speed, deadline_s=self.posture_timeout_s
            )
            if reached is False:
                raise RobotConnectionError(f"ALRobotPosture could not reach {names_.STAND_POSTURE}", self.url)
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
        values = self._call("ALMemory", "getListData", keys, deadline_s=max(self.call_deadline_s, 1.0))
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
        hot = sorted(
            ((s, temperatures_c.get(n, math.nan), n) for n, s in states.items() if s >= names_.HOT_TEMPERATURE_STATE),
            reverse=True,
        )
        if not hot:
            return
        state, temperature_c, joint = hot[0]
        others = [n for _s, _t, n in hot[1:]]
        message = (
            f"joint {joint} is {names_.temperature_state_name(state)} ({temperature_c:.0f} deg C, state {state}); "
            f"let the robot rest with stiffness off until it cools down before starting a trial"
        )
        if others:
            message += f" (also hot: {', '.join(others)})"
        raise HotJointError(message, joint=joint, state=state, temperature_c=None if math.isnan(temperature_c) else temperature_c)

    def info(self) -> RobotInfo:
        """Body ID, NAOqi version, battery and joint temperatures, for the trial metadata.

        Items the peer cannot tell are "unknown" (or None / empty).
        """
        deadline_s = max(self.call_deadline_s, 1.0)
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
        if "ALBattery" in self._services:
            battery_percent = float(self._call("ALBattery", "getBatteryCharge", deadline_s=deadline_s))
        elif "ALMemory" in self._services:
            try:
                battery_percent = 100.0 * float(self._call("ALMemory", "getData", names_.BATTERY_CHARGE_KEY, deadline_s=deadline_s))
            except RobotConnectionError as error:
                if self._lost_reason is not None:
                    raise
                _LOG.info("battery charge unavailable: %s", error)
        temperatures_c, states = self.read_temperatures()
        return RobotInfo(
            backend="naoqi",
            body_id=body_id,
            version=version,
            battery_percent=battery_percent,
            temperatures_c=temperatures_c,
            temperature_states=states,
        )

    def poll_events(self) -> list[RobotEvent]:
        """Fall-manager events, a lost link, and joints turning hot, since the last call.

        Temperatures are re-read at most every ``temperature_check_period_s``.
        """
        if (
            self.temperature_check_period_s > 0.0
            and self.connected
            and "ALMemory" in self._services
            and time.monotonic() - self._last_temperature_check_s >= self.temperature_check_period_s
        ):
            self._last_temperature_check_s = time.monotonic()
            temperatures_c, states = self.read_temperatures()
            for name, state in states.items():
                if state >= names_.HOT_TEMPERATURE_STATE and name not in self._reported_hot:
                    self._reported_hot.add(name)
                    self._push_event(
                        "hot_joint",
                        f"joint {name} is {names_.temperature_state_name(state)} ({temperatures_c.get(name, math.nan):.0f} deg C)",
                    )
                elif state < names_.HOT_TEMPERATURE_STATE:
                    self._reported_hot.discard(name)
        with self._events_lock:
            events = list(self._events)
            self._events.clear()
        return events

    def emulator_world(self) -> RemoteWorldState | None:
        """The emulator's ground truth (its ``NaoLabWorld`` service), or None on a real robot.

        Not part of the Robot interface: the trial's wiring offers it as the optional
        ground-truth provider (:class:`nao_lab.world.GroundTruth`).
        """
        if WORLD_SERVICE not in self._services:
            return None
        return RemoteWorldState(lambda: self._call(WORLD_SERVICE, "worldState", deadline_s=max(self.call_deadline_s, 1.0)))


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


def _first_line(error: BaseException) -> str:
    """The first non-empty line of an error (qi appends Python tracebacks of the peer)."""
    for line in str(error).splitlines():
        if line.strip():
            return line.strip()
    return type(error).__name__
