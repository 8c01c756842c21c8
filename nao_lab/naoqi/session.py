"""The NAOqi backend's session: the qi link to a NAOqi peer, its services, every call under a
deadline with its latency recorded, and the events that arrive on qi's threads (the fall
manager's, a lost link).

qi is imported when the session connects, never at import.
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
from typing import Any

import numpy as np

from nao_lab.errors import ConfigError, RobotConnectionError
from nao_lab.naoqi import names as names_
from nao_lab.naoqi.calls import CallInFlight, CallLog, LatencySummary, NaoqiCallRecord
from nao_lab.naoqi.qi_sdk import load_qi
from nao_lab.naoqi.services import CONTROL_SERVICE
from nao_lab.naoqi.wire import WORLD_SERVICE
from nao_lab.robot.robot import RobotEvent

_LOG = logging.getLogger(__name__)

#: Deadline of the calls made outside the control loop (start-up checks, the monitor) [s].
SLOW_CALL_DEADLINE_S = 1.0

_URL_PATTERN = re.compile(r"^(tcp|tcps)://([^:/\s]+):(\d+)$")

# Services the backend uses when the peer offers them; only ALMotion is required, so any
# NAOqi peer that registers ALMotion with its documented methods can run a trial.
_OPTIONAL_SERVICES = ("ALMemory", "ALBattery", "ALSystem", "ALRobotPosture", "ALAutonomousLife", "DCM")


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


class NaoqiSession:
    """The qi session to one NAOqi peer.

    Args:
        url: NAOqi address, ``tcp://HOST:PORT`` (checked by the backend).
        call_deadline_s: Deadline of a control-loop call [s].
        connect_timeout_s: Time allowed to connect and to find ALMotion [s].
        clock_ns: The run's clock; stamps events and call records.
    """

    def __init__(self, url: str, call_deadline_s: float, connect_timeout_s: float, clock_ns: Callable[[], int]):
        self.url = url
        self.call_deadline_s = call_deadline_s
        self.connect_timeout_s = connect_timeout_s
        self.clock_ns = clock_ns
        self._session: Any = None
        self._services: dict[str, Any] = {}
        # the peer is the emulator: it registers its control service, which no NAO has
        self.emulated = False
        self._signal_links: list[tuple[Any, Any, int]] = []
        self._events: collections.deque[RobotEvent] = collections.deque()
        self._events_lock = threading.Lock()
        self._lost_reason: str | None = None
        #: The backend is closing: events and rejected commands no longer count.
        self.closing = False
        self._calls = CallLog()

    @property
    def is_open(self) -> bool:
        """Whether a session was opened (and not closed), lost or not."""
        return self._session is not None

    @property
    def connected(self) -> bool:
        """Whether the link is open and not lost."""
        return self._session is not None and self._lost_reason is None

    @property
    def lost(self) -> bool:
        """Whether the link was lost."""
        return self._lost_reason is not None

    def has(self, service: str) -> bool:
        """Whether the peer offers ``service`` (and it could be opened)."""
        return service in self._services

    # ----------------------------------------------------------------- link

    def open(self) -> int:
        """Connect to NAOqi (then :meth:`find_services` and :meth:`subscribe`).

        Returns:
            The time left of the connect timeout [ms], for the calls that follow.

        Raises:
            MissingDependencyError: qi is not installed.
            RobotConnectionError: NAOqi does not answer within the connect timeout.
        """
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
            reason = f"no answer within {self.connect_timeout_s:g} s" if timed_out else first_line(error)
            raise RobotConnectionError(
                f"cannot connect to NAOqi: {reason}; check that the robot (or `nao-lab fake-naoqi`) runs and that the address is right",
                self.url,
            ) from None
        self._session = session
        self._lost_reason = None
        self.closing = False
        return timeout_ms

    def find_services(self, timeout_ms: int, dcm_needed: bool) -> None:
        """Open the services the peer offers of those the backend uses.

        Raises:
            RobotConnectionError: The peer has no ALMotion (or no DCM when ``dcm_needed``).
        """
        try:
            available = {info[0] if not isinstance(info, dict) else info["name"] for info in self._session.services()}
        except RuntimeError as error:
            raise RobotConnectionError(f"cannot list NAOqi services: {first_line(error)}", self.url) from None
        self.emulated = CONTROL_SERVICE in available
        if "ALMotion" not in available:
            raise RobotConnectionError(f"the NAOqi peer has no ALMotion service (it offers: {', '.join(sorted(available)) or 'nothing'})", self.url)
        if dcm_needed and "DCM" not in available:
            raise RobotConnectionError("command mode 'dcm' needs the DCM service, which the NAOqi peer does not offer", self.url)
        for name in ("ALMotion", *_OPTIONAL_SERVICES, WORLD_SERVICE):
            if name not in available:
                continue
            future = self._session.service(name, _async=True)
            try:
                self._services[name] = future.value(timeout_ms)
            except RuntimeError as error:
                if name == "ALMotion":
                    raise RobotConnectionError(f"cannot open ALMotion: {first_line(error)}", self.url) from None
                _LOG.warning("NAOqi service %s is listed but cannot be opened: %s", name, first_line(error))
        missing = [n for n in _OPTIONAL_SERVICES if n not in self._services and n != "DCM"]
        if missing:
            _LOG.info("NAOqi peer lacks %s; the backend works without them", ", ".join(missing))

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

    def subscribe(self) -> None:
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
                _LOG.warning("cannot subscribe to the NAOqi event %s: %s", key, first_line(error))
                continue
            # The subscriber object must stay alive, or the signal stops being delivered.
            self._signal_links.append((subscriber, subscriber.signal, link))

    def _on_disconnected(self, reason: Any = "") -> None:
        # Runs on a qi thread: only record, never call back into qi.
        if self.closing:
            return
        self._mark_lost(f"disconnected ({reason})" if reason else "disconnected")

    def _mark_lost(self, reason: str) -> None:
        # The disconnected signal and a failing call race to notice a dead link: one event.
        with self._events_lock:
            if self._lost_reason is not None:
                return
            self._lost_reason = reason
        self.push_event("link_lost", f"the link to NAOqi at {self.url} was lost: {reason}")

    def _on_fall_event(self, key: str, kind: str, value: Any) -> None:
        # robotHasFallen and ALMotion/RobotIsFalling also fire with a false value when the
        # condition ends; only the rising edge is a fall.
        if self.closing or not value:
            return
        self.push_event(kind, f"NAOqi fall manager raised {key}")

    def push_event(self, kind: str, message: str) -> None:
        with self._events_lock:
            self._events.append(RobotEvent(stamp_ns=self.clock_ns(), kind=kind, message=message))

    def events(self) -> list[RobotEvent]:
        """The events since the last call."""
        with self._events_lock:
            events = list(self._events)
            self._events.clear()
        return events

    def close(self) -> None:
        """Unsubscribe and close the session."""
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

    def call(self, service: str, method: str, *args: Any, deadline_s: float | None = None) -> Any:
        """Call ``service.method(*args)`` under a deadline and record its latency."""
        label = f"{service}.{method}"
        self.check_link(label)
        proxy = self._services.get(service)
        if proxy is None:
            raise RobotConnectionError(f"the NAOqi peer has no {service} service, needed for {label}", self.url)
        deadline_s = self.call_deadline_s if deadline_s is None else deadline_s
        stamp_ns = self.clock_ns()
        start_ns = time.perf_counter_ns()
        try:
            future = getattr(proxy, method)(*args, _async=True)
        except AttributeError:
            self._record(label, stamp_ns, start_ns, ok=False)
            raise RobotConnectionError(f"the NAOqi peer's {service} has no method {method}", self.url) from None
        except RuntimeError as error:
            self._record(label, stamp_ns, start_ns, ok=False)
            raise self.call_error(label, first_line(error)) from None
        try:
            value = future.value(max(1, int(math.ceil(deadline_s * 1000))))
        except RuntimeError as error:
            timed_out = future.isRunning()
            if timed_out:
                future.cancel()
            self._record(label, stamp_ns, start_ns, ok=False)
            reason = f"no reply within the {deadline_s * 1000:.0f} ms deadline" if timed_out else first_line(error)
            raise self.call_error(label, reason) from None
        self._record(label, stamp_ns, start_ns, ok=True)
        return value

    def call_error(self, label: str, reason: str) -> RobotConnectionError:
        if self._session is not None and not self._session.isConnected():
            self._mark_lost("disconnected")
        lost = "; the link to NAOqi is lost" if self._lost_reason is not None else ""
        return RobotConnectionError(f"{label} failed: {reason}{lost}", self.url)

    def _record(self, label: str, stamp_ns: int, start_ns: int, ok: bool) -> None:
        self._calls.add(label, stamp_ns, (time.perf_counter_ns() - start_ns) * 1e-9, ok)

    def record_in_flight(self, call: CallInFlight, ok: bool) -> None:
        latency_s = call.latency_s if call.latency_s is not None else call.age_s()
        self._calls.add(call.method, call.stamp_ns, latency_s, ok)

    def start_call(self, service: str, method: str, *args: Any) -> CallInFlight:
        """Issue ``service.method(*args)`` without waiting (a control-loop call)."""
        label = f"{service}.{method}"
        self.check_link(label)
        proxy = self._services.get(service)
        if proxy is None:
            raise RobotConnectionError(f"the NAOqi peer has no {service} service, needed for {label}", self.url)
        stamp_ns = self.clock_ns()
        try:
            future = getattr(proxy, method)(*args, _async=True)
        except AttributeError:
            raise RobotConnectionError(f"the NAOqi peer's {service} has no method {method}", self.url) from None
        except RuntimeError as error:
            raise self.call_error(label, first_line(error)) from None
        return CallInFlight(label, future, stamp_ns, self.call_deadline_s, self.clock_ns)

    def check_link(self, label: str) -> None:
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


def is_number(value: Any) -> bool:
    """Whether a NAOqi reply value is a finite number (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def first_line(error: BaseException) -> str:
    """The first non-empty line of an error (qi appends Python tracebacks of the peer)."""
    for line in str(error).splitlines():
        if line.strip():
            return line.strip()
    return type(error).__name__
