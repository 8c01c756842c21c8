"""The NAOqi backend's readiness: the checks before anything moves (joint temperatures,
battery, fall manager, posture family), and the monitor that re-reads the temperatures and
the battery off the control loop."""

from __future__ import annotations

import logging
import math
import threading

from nao_lab.errors import RobotConnectionError, RobotNotReadyError
from nao_lab.naoqi import names as names_
from nao_lab.naoqi.session import SLOW_CALL_DEADLINE_S, NaoqiSession
from nao_lab.robot.temperatures import refuse_hot_joints

_LOG = logging.getLogger(__name__)


def read_temperatures(session: NaoqiSession, joint_names: tuple[str, ...]) -> tuple[dict[str, float], dict[str, int]]:
    """Joint temperatures [deg C] and temperature states (0 regular .. 3 critically hot).

    Both are empty when the peer has no ALMemory.
    """
    if not session.has("ALMemory"):
        return {}, {}
    keys = [names_.joint_temperature_key(n) for n in joint_names]
    keys += [names_.joint_temperature_state_key(n) for n in joint_names]
    values = session.call("ALMemory", "getListData", keys, deadline_s=SLOW_CALL_DEADLINE_S)
    count = len(joint_names)
    temperatures_c = {n: float(v) for n, v in zip(joint_names, values[:count]) if v is not None}
    states = {n: int(v) for n, v in zip(joint_names, values[count:]) if v is not None}
    return temperatures_c, states


def check_temperatures(session: NaoqiSession, joint_names: tuple[str, ...]) -> None:
    """Refuse to start while a joint is 'hot' or worse.

    Raises:
        HotJointError: Naming the hottest joint (and listing the others that are hot).
    """
    temperatures_c, states = read_temperatures(session, joint_names)
    if not states and not session.has("ALMemory"):
        _LOG.warning("NAOqi peer has no ALMemory: joint temperatures are not checked")
        return
    refuse_hot_joints(temperatures_c, states)


def read_battery_percent(session: NaoqiSession) -> float | None:
    """The battery charge [%] from ALBattery, else from ALMemory; None when neither tells."""
    if session.has("ALBattery"):
        return float(session.call("ALBattery", "getBatteryCharge", deadline_s=SLOW_CALL_DEADLINE_S))
    if session.has("ALMemory"):
        try:
            return 100.0 * float(session.call("ALMemory", "getData", names_.BATTERY_CHARGE_KEY, deadline_s=SLOW_CALL_DEADLINE_S))
        except RobotConnectionError as error:
            if session.lost:
                raise
            _LOG.info("battery charge unavailable: %s", error)
    return None


def fall_manager_enabled(session: NaoqiSession) -> bool | None:
    """Whether NAO's fall manager is on (``ALMotion.getFallManagerEnabled``); None when the
    peer cannot tell."""
    try:
        return bool(session.call("ALMotion", "getFallManagerEnabled", deadline_s=SLOW_CALL_DEADLINE_S))
    except RobotConnectionError as error:
        if session.lost:
            raise
        _LOG.warning("cannot ask NAOqi whether the fall manager is on: %s", error)
        return None


def check_ready(session: NaoqiSession, joint_names: tuple[str, ...], min_battery_percent: float) -> list[str]:
    """The start-up checks, before anything moves: joint temperatures, battery, fall manager.

    Returns:
        What was checked, one line each (for the trial's log).

    Raises:
        HotJointError: A joint is 'hot' or worse.
        RobotNotReadyError: The battery is below ``min_battery_percent`` or the fall manager
            is off; the message says what to do.
    """
    check_temperatures(session, joint_names)
    report = ["joint temperatures: all regular" if session.has("ALMemory") else "joint temperatures: not published by this peer"]
    battery_percent = read_battery_percent(session)
    if battery_percent is not None and battery_percent < min_battery_percent:
        raise RobotNotReadyError(f"the battery is at {battery_percent:.0f} % (a trial needs {min_battery_percent:.0f} %): charge the robot first")
    report.append("battery: not published by this peer" if battery_percent is None else f"battery: {battery_percent:.0f} %")
    enabled = fall_manager_enabled(session)
    if enabled is False:
        raise RobotNotReadyError(
            "NAO's fall manager is off: a falling robot would not protect itself. Enable it with "
            "ALMotion.setFallManagerEnabled(True) (on NAOqi 2.x first allow it on the robot's web page, "
            "Settings > Advanced) and start again"
        )
    report.append("fall manager: on" if enabled else "fall manager: unknown (the peer cannot tell)")
    return report


def posture_family(session: NaoqiSession) -> str:
    """``ALRobotPosture.getPostureFamily()`` ("Standing", "Sitting", ...), "Unknown" without it."""
    if not session.has("ALRobotPosture"):
        return "Unknown"
    try:
        return str(session.call("ALRobotPosture", "getPostureFamily", deadline_s=SLOW_CALL_DEADLINE_S))
    except RobotConnectionError:
        if session.lost:
            raise
    # an older peer: the posture's name tells the family of the standing ones
    posture = str(session.call("ALRobotPosture", "getPosture", deadline_s=SLOW_CALL_DEADLINE_S))
    return "Standing" if posture.startswith("Stand") else "Unknown"


class HealthMonitor:
    """A thread that reads the joint temperatures and the battery about once per
    ``period_s``, off the control loop (48 ALMemory keys take longer than a tick can wait),
    and raises a ``hot_joint`` event for each joint that turns hot.

    Args:
        session: The link; the events go to its queue.
        joint_names: The joints whose temperatures are read.
        period_s: The period [s]; 0 disables the monitor.
    """

    def __init__(self, session: NaoqiSession, joint_names: tuple[str, ...], period_s: float):
        self._session = session
        self._joint_names = joint_names
        self._period_s = period_s
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._reported_hot: set[str] = set()
        #: The battery charge [%] as last read, or None.
        self.battery_percent: float | None = None

    def start(self) -> None:
        if self._period_s <= 0.0 or not self._session.has("ALMemory"):
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="nao-lab-naoqi-monitor", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=SLOW_CALL_DEADLINE_S + 1.0)
            self._thread = None

    def _loop(self) -> None:
        while not self._stop.wait(self._period_s):
            if not self._session.connected:
                return
            try:
                temperatures_c, states = read_temperatures(self._session, self._joint_names)
                self.battery_percent = read_battery_percent(self._session)
            except RobotConnectionError as error:
                _LOG.debug("monitor read failed: %s", error)
                continue
            for name, state in states.items():
                if state >= names_.HOT_TEMPERATURE_STATE and name not in self._reported_hot:
                    self._reported_hot.add(name)
                    self._session.push_event(
                        "hot_joint",
                        f"joint {name} is {names_.temperature_state_name(state)} ({temperatures_c.get(name, math.nan):.0f} deg C)",
                    )
                elif state < names_.HOT_TEMPERATURE_STATE:
                    self._reported_hot.discard(name)
