"""The NAOqi emulator's services: ALMotion, ALMemory, DCM, ALRobotPosture, ... as qi objects.

Each class is one service the emulator (:class:`nao_lab.naoqi.emulator.FakeNaoqi`) registers;
they share the emulator's body state and call back into it through its public members only
(:class:`Emulator`: this module imports nothing of the emulator's server, which imports it). Method names and argument orders
follow the NAOqi API documentation; arguments NAOqi types as ALValue (a joint, a chain or a
list) arrive here as Python values of any of those forms.

Threading: every service sets ``__qi_threading__ = "multi"`` (what ``qi.multiThreaded()``
sets, spelled out so the module imports without qi), so that qi runs its methods
concurrently: a blocking ``wakeUp`` or ``stiffnessInterpolation`` does not stall
``setAngles``, as on NAO. Shared state is locked.

Slow replies (the emulator's fault injection) never sleep in a handler: a delayed method runs
at once and returns a qi future that qi answers with later (``qi.runAsync`` with a delay).
Measured with qi 3.1.5 on loopback: a handler that sleeps 300 ms in a single-threaded
service object held back every other call meanwhile, on that service, on other services and
from other sessions (all ~290 ms late); on a multi-threaded object one sleeping handler held
back nothing, but each held a qi worker thread, and 20 at once starved the pool (a fast call
waited 1.5 s while qi added threads, one per 500 ms); a returned future holds no thread, and
other calls were answered within 1-3 ms while it was pending.

Every module here imports without qi; the qi module reaches the services as an argument.
"""

from __future__ import annotations

import functools
import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from nao_lab.naoqi import names as names_
from nao_lab.naoqi.emulator_body import EmulatedBody, broadcast, resolve_body_names
from nao_lab.naoqi.emulator_faults import LinkFaults
from nao_lab.naoqi.wire import world_state_to_wire
from nao_lab.world import WorldState

_LOG = logging.getLogger(__name__)

#: Name of the emulator's control service (rehearsal and test hooks).
CONTROL_SERVICE = "NaoLabEmulator"

#: Version string the emulator reports as ALSystem.systemVersion.
EMULATOR_VERSION = "nao-lab fake-naoqi (NAOqi 2.8 API subset)"

#: What ALAutonomousLife reports after boot (NAO starts its autonomous behaviours).
LIFE_AT_BOOT = "solitary"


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


class Emulator(Protocol):
    """What the services use of the emulator (:class:`nao_lab.naoqi.emulator.FakeNaoqi`)."""

    body_id: str
    battery_percent: float
    fall_manager_enabled: bool
    life_state: str
    cycle_overruns: int
    link_faults: LinkFaults

    @property
    def body(self) -> EmulatedBody: ...

    def now_ns(self) -> int: ...

    def late_reply(self, value: Any, error: BaseException | None, delay_s: float) -> Any: ...

    def mark_used(self) -> None: ...

    def record_command(self, method: str, names: tuple[str, ...], values: tuple[float, ...], fraction: float) -> None: ...

    def world_state(self) -> WorldState | None: ...

    def posture(self) -> tuple[str, str]: ...

    def stand(self, speed_fraction: float = 0.5) -> bool: ...

    def rest(self) -> None: ...

    def ramp_stiffness(self, body_names: tuple[str, ...], stiffness: float, duration_s: float) -> None: ...

    def received_commands(self, clear: bool = False) -> list[ReceivedCommand]: ...

    def set_joint_temperature(self, joint: str, temperature_c: float, state: int) -> None: ...

    def simulate_fall(self) -> None: ...

    def tip_over(self, rate_rad_s: float, axis: str = "pitch") -> None: ...

    def set_reply_delay(self, delay_s: float) -> None: ...

    def delay_next_replies(self, delay_s: float, count: int = 1) -> None: ...

    def stall(self, duration_s: float) -> None: ...

    def reset_world(self) -> None: ...


def _over_the_link(method: Callable[..., Any]) -> Callable[..., Any]:
    """Make a method's reply subject to the emulator's injected link delays.

    The method runs at once; when a delay applies, its result (or its error) is returned as
    a qi future that completes after the delay, so that no qi thread waits meanwhile.
    """

    @functools.wraps(method)
    def replied(self: Any, *args: Any) -> Any:
        emulator: Emulator = self._emulator
        delay_s = emulator.link_faults.take_reply_delay()
        if delay_s <= 0.0:
            return method(self, *args)
        try:
            value, error = method(self, *args), None
        except Exception as caught:
            value, error = None, caught
        return emulator.late_reply(value, error, delay_s)

    return replied


class _Subscriber:
    """What ``ALMemory.subscriber(key)`` returns: an object with a ``signal``."""

    def __init__(self, qi: Any):
        self.signal = qi.Signal()


class MemoryService:
    """ALMemory: the sensor keys the emulator's cycle publishes, events, inserted data."""

    __qi_threading__ = "multi"

    def __init__(self, qi: Any, emulator: Emulator):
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

    def set_value(self, key: str, value: Any) -> None:
        with self._lock:
            self._data[key] = value

    def publish(self, values: dict[str, Any]) -> None:
        """Write a cycle's sensor values, all at once (a reader sees one cycle's)."""
        with self._lock:
            self._data.update(values)

    def raise_event(self, key: str, value: Any) -> None:
        with self._lock:
            self._data[key] = value
            subscriber = self._subscribers.get(key)
        if subscriber is not None:
            subscriber.signal(value)

    def close(self) -> None:
        """Drop the subscribers: qi signals must die while libqi still runs."""
        with self._lock:
            self._subscribers.clear()

    # qi methods

    @_over_the_link
    def getData(self, key: str) -> Any:
        with self._lock:
            if key not in self._data:
                raise RuntimeError(f"ALMemory.getData: no data for key '{key}'")
            return self._data[key]

    @_over_the_link
    def getListData(self, keys: list[str]) -> list[Any]:
        with self._lock:
            return [self._data.get(key) for key in keys]

    @_over_the_link
    def insertData(self, key: str, value: Any) -> None:
        self.set_value(key, value)

    @_over_the_link
    def raiseEvent(self, key: str, value: Any) -> None:
        self.raise_event(key, value)

    def subscriber(self, key: str) -> _Subscriber:
        with self._lock:
            if key not in self._subscribers:
                self._subscribers[key] = _Subscriber(self._qi)
            return self._subscribers[key]


class MotionService:
    """ALMotion: non-blocking setAngles, stiffness, wakeUp and rest, the fall manager."""

    __qi_threading__ = "multi"

    def __init__(self, emulator: Emulator):
        self._emulator = emulator

    @_over_the_link
    def setAngles(self, names: Any, angles: Any, fractionMaxSpeed: float) -> None:
        fraction = float(fractionMaxSpeed)
        body_names = resolve_body_names(names)
        values = broadcast(angles, len(body_names), "angles")
        if not 0.0 < fraction <= 1.0:
            raise RuntimeError(f"ALMotion.setAngles: fractionMaxSpeed must be in (0, 1], got {fraction}")
        self._emulator.record_command("ALMotion.setAngles", body_names, tuple(values), fraction)
        self._emulator.body.set_targets(body_names, values, fraction)

    @_over_the_link
    def getAngles(self, names: Any, useSensors: bool) -> list[float]:
        return self._emulator.body.angles(resolve_body_names(names), bool(useSensors))

    @_over_the_link
    def setStiffnesses(self, names: Any, stiffnesses: Any) -> None:
        body_names = resolve_body_names(names)
        values = broadcast(stiffnesses, len(body_names), "stiffnesses")
        self._emulator.mark_used()
        self._emulator.body.set_stiffnesses(body_names, values)

    @_over_the_link
    def getStiffnesses(self, names: Any) -> list[float]:
        return self._emulator.body.stiffnesses(resolve_body_names(names))

    @_over_the_link
    def stiffnessInterpolation(self, names: Any, stiffnessLists: Any, timeLists: Any) -> None:
        body_names = resolve_body_names(names)
        stiffness = float(stiffnessLists if isinstance(stiffnessLists, (int, float)) else np.ravel(stiffnessLists)[-1])
        duration_s = float(timeLists if isinstance(timeLists, (int, float)) else np.ravel(timeLists)[-1])
        self._emulator.mark_used()
        self._emulator.ramp_stiffness(body_names, min(1.0, max(0.0, stiffness)), max(0.0, duration_s))

    @_over_the_link
    def wakeUp(self) -> None:
        self._emulator.mark_used()
        self._emulator.stand()

    @_over_the_link
    def rest(self) -> None:
        self._emulator.mark_used()
        self._emulator.rest()

    @_over_the_link
    def robotIsWakeUp(self) -> bool:
        body = self._emulator.body
        with body.lock:
            return bool(body.awake)

    @_over_the_link
    def getBodyNames(self, name: str) -> list[str]:
        return list(resolve_body_names(name))

    @_over_the_link
    def setFallManagerEnabled(self, enabled: bool) -> None:
        self._emulator.mark_used()
        self._emulator.fall_manager_enabled = bool(enabled)
        _LOG.info("emulated fall manager %s", "enabled" if enabled else "disabled")

    @_over_the_link
    def getFallManagerEnabled(self) -> bool:
        return bool(self._emulator.fall_manager_enabled)


class DcmService:
    """DCM: time, aliases of joint position actuators, timed 'ClearAll' commands."""

    __qi_threading__ = "multi"

    def __init__(self, emulator: Emulator):
        self._emulator = emulator
        self._aliases: dict[str, tuple[str, ...]] = {}

    @_over_the_link
    def getTime(self, delay: int) -> int:
        # DCM time is integer milliseconds; ours is the emulator's clock.
        return int(self._emulator.now_ns() // 1_000_000 + int(delay))

    @_over_the_link
    def createAlias(self, alias: list[Any]) -> list[Any]:
        name, keys = str(alias[0]), [str(k) for k in alias[1]]
        joints = []
        for key in keys:
            parts = key.split("/")
            if len(parts) != 6 or parts[3] != "Position" or parts[4] != "Actuator" or parts[2] not in names_.BODY_NAMES:
                raise RuntimeError(f"DCM.createAlias: the emulator supports joint position actuators only, not '{key}'")
            joints.append(parts[2])
        self._aliases[name] = tuple(joints)
        return [name, keys]

    @_over_the_link
    def setAlias(self, command: list[Any]) -> None:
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
        self._emulator.record_command("DCM.setAlias", joints, tuple(row[-1] for row in values), math.nan)
        body = self._emulator.body
        now_ms = self._emulator.now_ns() / 1e6
        body.set_dcm_targets(joints, [row[-1] for row in values], now_ms, times_ms[-1])


class BatteryService:
    """ALBattery: the charge [%]."""

    __qi_threading__ = "multi"

    def __init__(self, emulator: Emulator):
        self._emulator = emulator

    def getBatteryCharge(self) -> int:
        return int(round(self._emulator.battery_percent))


class SystemService:
    """ALSystem: the version and the robot's name."""

    __qi_threading__ = "multi"

    def systemVersion(self) -> str:
        return EMULATOR_VERSION

    def robotName(self) -> str:
        return "nao-lab-emulator"


class PostureService:
    """ALRobotPosture: StandInit (and Stand, the same here), and what the robot stands in."""

    __qi_threading__ = "multi"

    def __init__(self, emulator: Emulator):
        self._emulator = emulator

    def goToPosture(self, postureName: str, maxSpeedFraction: float) -> bool:
        if postureName not in (names_.STAND_POSTURE, "Stand"):
            _LOG.warning("the emulator knows only the StandInit posture (Stand is the same), not %s", postureName)
            return False
        self._emulator.mark_used()
        return self._emulator.stand(float(maxSpeedFraction))

    def getPosture(self) -> str:
        return self._emulator.posture()[0]

    def getPostureFamily(self) -> str:
        return self._emulator.posture()[1]


class AutonomousLifeService:
    """ALAutonomousLife: its state, "solitary" after boot until set otherwise."""

    __qi_threading__ = "multi"

    def __init__(self, emulator: Emulator):
        self._emulator = emulator

    def getState(self) -> str:
        return self._emulator.life_state

    def setState(self, state: str) -> None:
        self._emulator.mark_used()
        self._emulator.life_state = str(state)


class WorldService:
    """NaoLabWorld: the backing robot's ground truth, for the synthetic camera of a client."""

    __qi_threading__ = "multi"

    def __init__(self, emulator: Emulator):
        self._emulator = emulator

    def worldState(self) -> dict[str, Any]:
        state = self._emulator.world_state()
        if state is None:
            raise RuntimeError("NaoLabWorld: the backing robot publishes no world state")
        return world_state_to_wire(state)

    def clockNs(self) -> int:
        """The emulator's clock now [ns], which its world states are stamped on: a client
        measures its offset (nao_lab.naoqi.wire.clock_offset_ns)."""
        return int(self._emulator.now_ns())


class ControlService:
    """NaoLabEmulator: received commands, fault injection, the world's reset."""

    __qi_threading__ = "multi"

    def __init__(self, emulator: Emulator):
        self._emulator = emulator

    def commandLog(self, clear: bool) -> list[list[Any]]:
        """Received joint commands as [stamp_ns, method, names, values, fraction] rows."""
        return [[c.stamp_ns, c.method, list(c.names), list(c.values), c.fraction] for c in self._emulator.received_commands(clear=bool(clear))]

    def setJointTemperature(self, joint: str, temperatureC: float, state: int) -> None:
        self._emulator.set_joint_temperature(str(joint), float(temperatureC), int(state))

    def simulateFall(self) -> None:
        self._emulator.simulate_fall()

    def tipOver(self, rateRadS: float, axis: str) -> None:
        self._emulator.tip_over(float(rateRadS), str(axis))

    def setReplyDelay(self, delayS: float) -> None:
        self._emulator.set_reply_delay(float(delayS))

    def delayNextReplies(self, delayS: float, count: int) -> None:
        self._emulator.delay_next_replies(float(delayS), int(count))

    def stall(self, durationS: float) -> None:
        self._emulator.stall(float(durationS))

    def resetWorld(self) -> None:
        self._emulator.reset_world()

    def stiffnesses(self) -> list[float]:
        body = self._emulator.body
        with body.lock:
            return [float(s) for s in body.stiffness]

    def cycleOverruns(self) -> int:
        return int(self._emulator.cycle_overruns)
