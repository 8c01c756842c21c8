"""The NAOqi backend's commands: the target policy at the hardware edge, and the two command
modes that send the targets (ALMotion.setAngles every tick, or DCM timed commands).

The policy clamps rather than raises mid-step: targets are clamped to the joint limits of
the parameter table, NaN targets are dropped (the joint keeps its previous target), both with
a rate-limited warning; LHipYawPitch and RHipYawPitch are one motor: both are always sent,
equal, and LHipYawPitch wins (as on the robot) when both are given.
"""

from __future__ import annotations

import collections
import logging
import math
import time
from collections.abc import Callable

import numpy as np

from nao_lab.errors import UnknownJointError
from nao_lab.model.joints import HIP_COUPLING
from nao_lab.model.params import RobotParams
from nao_lab.naoqi import names as names_
from nao_lab.naoqi.calls import CallInFlight
from nao_lab.naoqi.session import SLOW_CALL_DEADLINE_S, NaoqiSession, first_line

_LOG = logging.getLogger(__name__)

#: Command modes: ALMotion.setAngles every tick, or DCM timed commands.
COMMAND_MODES = ("almotion", "dcm")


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


class TargetPolicy:
    """What may be sent: finite targets within the joint limits, the hips equal.

    Args:
        joint_names: The joints commanded, in the backend's order.
        params: The parameter table whose joint limits clamp the targets.
    """

    def __init__(self, joint_names: tuple[str, ...], params: RobotParams):
        self._joint_names = joint_names
        self._index = {name: i for i, name in enumerate(joint_names)}
        self._lower_rad = np.array([params.joint(n).lower_rad for n in joint_names])
        self._upper_rad = np.array([params.joint(n).upper_rad for n in joint_names])
        self._clamp_warning = _RateLimitedWarning()
        self._nan_warning = _RateLimitedWarning()
        #: Targets clamped to the joint limits, and non-finite targets dropped, so far.
        self.clamped_count = 0
        self.nan_count = 0

    def sanitize(self, names: tuple[str, ...], positions_rad: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
        """See :meth:`nao_lab.naoqi.backend.NaoqiRobot.sanitize_targets`."""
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


class CommandSender:
    """Sends sanitized targets in one of :data:`COMMAND_MODES`, without waiting for replies;
    the replies are collected on later ticks.

    Args:
        session: The link.
        joint_names: The joints commanded, in the backend's order.
        mode: "almotion" or "dcm".
        fraction_max_speed: ALMotion.setAngles' speed fraction.
        dcm_delay_s: How far in the future DCM commands are timed [s].
        measured_rad: The newest measured angles [rad] (None before the first reading): a
            DCM command sets every joint, and a joint never commanded holds its angle.
    """

    def __init__(
        self,
        session: NaoqiSession,
        joint_names: tuple[str, ...],
        mode: str,
        fraction_max_speed: float,
        dcm_delay_s: float,
        measured_rad: Callable[[], np.ndarray | None],
    ):
        self._session = session
        self._joint_names = joint_names
        self._index = {name: i for i, name in enumerate(joint_names)}
        self.mode = mode
        self.fraction_max_speed = fraction_max_speed
        self.dcm_delay_s = dcm_delay_s
        self._measured_rad = measured_rad
        self.sends: collections.deque[CallInFlight] = collections.deque()
        self._last_sent_rad: np.ndarray | None = None
        self._dcm_offset_ms = 0

    def prepare(self) -> None:
        """What the mode needs once connected (DCM: its alias and its clock's offset)."""
        if self.mode != "dcm":
            return
        keys = [names_.joint_position_actuator_key(n) for n in self._joint_names]
        self._session.call("DCM", "createAlias", [names_.DCM_ALIAS, keys], deadline_s=SLOW_CALL_DEADLINE_S)
        # DCM time is in integer ms on the robot's clock: measure its offset once so that each
        # tick costs one call, not two.
        start_ms = time.monotonic_ns() // 1_000_000
        dcm_ms = int(self._session.call("DCM", "getTime", 0, deadline_s=SLOW_CALL_DEADLINE_S))
        end_ms = time.monotonic_ns() // 1_000_000
        self._dcm_offset_ms = dcm_ms - (start_ms + end_ms) // 2

    def send(self, out_names: tuple[str, ...], values: np.ndarray) -> None:
        """Send sanitized targets [rad] (after collecting the replies that arrived)."""
        self.collect()
        if self.mode == "dcm":
            self._send_dcm(out_names, values)
        else:
            # qi transports plain Python floats, not numpy scalars; the reply is collected later
            self.sends.append(self._session.start_call("ALMotion", "setAngles", list(out_names), [float(v) for v in values], self.fraction_max_speed))
        if self._last_sent_rad is None:
            self._last_sent_rad = np.full(len(self._joint_names), np.nan)
        self._last_sent_rad[[self._index[n] for n in out_names]] = values

    def last_sent_rad(self) -> np.ndarray | None:
        """The last target sent per joint [rad] (NaN for joints never commanded), or None."""
        return None if self._last_sent_rad is None else self._last_sent_rad.copy()

    def _send_dcm(self, out_names: tuple[str, ...], values: np.ndarray) -> None:
        # The alias covers every joint: joints not commanded this tick keep their last target,
        # or their measured angle before the first command.
        full = self._last_sent_rad.copy() if self._last_sent_rad is not None else np.full(len(self._joint_names), np.nan)
        full[[self._index[n] for n in out_names]] = values
        measured_rad = self._measured_rad()
        if np.isnan(full).any() and measured_rad is not None:
            full = np.where(np.isnan(full), measured_rad, full)
        command_ms = time.monotonic_ns() // 1_000_000 + self._dcm_offset_ms + int(round(self.dcm_delay_s * 1000))
        self.sends.append(
            self._session.start_call(
                "DCM",
                "setAlias",
                [names_.DCM_ALIAS, "ClearAll", "time-separate", 0, [int(command_ms)], [[float(v)] for v in full]],
            )
        )

    def collect(self) -> None:
        """Record the commands whose replies arrived; a command the peer rejected is a fault."""
        while self.sends and self.sends[0].finished:
            call = self.sends.popleft()
            self._session.record_in_flight(call, ok=call.on_time())
            if call.future.hasError() and not self._session.closing:
                raise self._session.call_error(call.method, first_line(RuntimeError(call.future.error())))
