"""The NAOqi backend's sensor reads: asynchronous, requested ahead of the control tick.

A read is started a few milliseconds before a tick (:meth:`SensorReads.request`) and
collected by the tick; a reply not there yet leaves the previous reading in place. A tick at
which a read or a command waited past the call deadline counts a missed deadline.
"""

from __future__ import annotations

import collections
import logging
from typing import Any

import numpy as np

from nao_lab.errors import RobotConnectionError
from nao_lab.naoqi import names as names_
from nao_lab.naoqi.calls import CallInFlight
from nao_lab.naoqi.commands import CommandSender
from nao_lab.naoqi.session import SLOW_CALL_DEADLINE_S, NaoqiSession, first_line, is_number
from nao_lab.robot.robot import JointState

_LOG = logging.getLogger(__name__)

#: Reads a tick may leave in flight before it stops starting new ones.
MAX_READS_IN_FLIGHT = 3

#: Longest a tick waits for a sensor reply that has not arrived yet [s]: a reply requested
#: ahead of the tick is normally there; one that is not is used by a later tick.
READ_WAIT_S = 0.005


class SensorReads:
    """The joint angles, the inertial unit and the FSR totals, read in one call a tick.

    Args:
        session: The link.
        joint_names: The joints read, in the backend's order.
        commands: The commands in flight, whose late replies count as missed deadlines too.
        max_missed_deadlines: Ticks in a row with a missed deadline before the link counts
            as lost.
    """

    def __init__(self, session: NaoqiSession, joint_names: tuple[str, ...], commands: CommandSender, max_missed_deadlines: int):
        self._session = session
        self._joint_names = joint_names
        self._commands = commands
        self._max_missed_deadlines = max_missed_deadlines
        self._sensor_keys: list[str] = []
        self._joints_from_memory = False
        self.reads: collections.deque[tuple[CallInFlight, CallInFlight | None]] = collections.deque()
        #: The newest reading, or None before the first.
        self.latest: JointState | None = None
        self._missed_in_a_row = 0

    def choose(self) -> None:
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
        self.latest = None
        self.latest = self.read()

    def _memory_has(self, keys: list[str]) -> bool:
        """Whether ALMemory answers ``getListData(keys)`` with a number for every key (NAOqi
        raises for a key it does not know; some peers answer None)."""
        if not self._session.has("ALMemory"):
            return False
        try:
            values = self._session.call("ALMemory", "getListData", keys, deadline_s=SLOW_CALL_DEADLINE_S)
        except RobotConnectionError as error:
            if self._session.lost:
                raise
            _LOG.info("ALMemory does not read %s...: %s", keys[0], error)
            return False
        return values is not None and len(values) == len(keys) and all(is_number(v) for v in values)

    @property
    def reads_body_sensors(self) -> bool:
        """Whether joint states carry the inertial unit's angles and the FSR totals."""
        return names_.TORSO_ANGLE_KEYS[0] in self._sensor_keys

    def request(self) -> None:
        """Start reading the sensors now, for the next :meth:`read`. Never waits."""
        if sum(1 for calls in self.reads if not all(c is None or c.finished for c in calls)) >= MAX_READS_IN_FLIGHT:
            return  # the peer is behind: do not pile up more
        memory_read = self._session.start_call("ALMemory", "getListData", self._sensor_keys) if self._sensor_keys else None
        motion_read = None
        if not self._joints_from_memory:
            motion_read = self._session.start_call("ALMotion", "getAngles", list(self._joint_names), True)
        first = motion_read if motion_read is not None else memory_read
        self.reads.append((first, memory_read if motion_read is not None else None))

    def read(self) -> JointState:
        """See :meth:`nao_lab.naoqi.backend.NaoqiRobot.read`."""
        self._session.check_link("read")
        call_deadline_s = self._session.call_deadline_s
        if not self.reads or self.reads[-1][0].age_s() > call_deadline_s:
            self.request()  # nothing requested for this tick (or only long ago)
        # the first reading is waited for (a connect); later ones at most READ_WAIT_S: a reply
        # that comes later is used by the next tick
        wait_s = SLOW_CALL_DEADLINE_S if self.latest is None else READ_WAIT_S
        for call in self.reads[-1]:
            if call is not None:
                call.wait(min(wait_s, max(call.deadline_s, wait_s) - call.age_s()))
        while self.reads and all(c is None or c.finished for c in self.reads[0]):
            self.latest = self._decode(*self.reads.popleft())
        self._commands.collect()
        sends = self._commands.sends
        # a miss: a call still waiting past its deadline (a slow link's replies that come
        # within it are no miss, even when a tick has moved on)
        late = any(c is not None and c.overdue() for calls in self.reads for c in calls) or any(call.overdue() for call in sends)
        self._missed_in_a_row = self._missed_in_a_row + 1 if late else 0
        if self._missed_in_a_row >= self._max_missed_deadlines or self.latest is None:
            waited_s = max([c.age_s() for pair in self.reads for c in pair if c is not None] + [c.age_s() for c in sends] + [0.0])
            # not marked lost: a robot that stalls may answer again, and the safe stop must try it
            raise RobotConnectionError(
                f"no reply from NAOqi within the {call_deadline_s * 1000:.0f} ms deadline for {self._missed_in_a_row} "
                f"control ticks in a row (the oldest call has waited {waited_s:.2f} s): the robot does not answer",
                self._session.url,
            )
        return self.latest

    def _decode(self, first: CallInFlight, second: CallInFlight | None) -> JointState:
        """A JointState from a finished read (getListData alone, or getAngles and getListData)."""
        values = {}
        for call in (first, second):
            if call is None:
                continue
            ok = call.on_time()
            self._session.record_in_flight(call, ok=ok)
            if call.future.hasError():
                raise self._session.call_error(call.method, first_line(RuntimeError(call.future.error())))
            values[call.method] = call.future.value()
        count = len(self._joint_names)
        memory = dict(zip(self._sensor_keys, values.get("ALMemory.getListData", [])))
        joints = memory_values(memory, self._sensor_keys[:count]) if self._joints_from_memory else values.get("ALMotion.getAngles", [])
        positions_rad = np.array(joints, dtype=float)
        if positions_rad.shape != (count,) or not np.all(np.isfinite(positions_rad)):
            raise RobotConnectionError(f"the NAOqi peer returned {positions_rad.size} joint angles for {count} joints, or non-finite ones", self._session.url)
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


def memory_values(memory: dict[str, Any], keys) -> list[float] | None:
    """The values of ``keys`` in a decoded ALMemory reply, as floats; None if one is missing."""
    values = [memory.get(key) for key in keys]
    return [float(v) for v in values] if all(is_number(v) for v in values) else None
