"""The emulated body: the joint state ALMotion, DCM and ALMemory share, and its ALMotion cycle.

One :class:`EmulatedBody` holds, for one backing robot, what the joints were commanded
(setAngles targets, DCM timed segments, stiffness and its ramps), what they measure, and
whether the robot has fallen; every access holds its ``lock``. A world reset makes a new one.
It moves nothing itself: the emulator's cycle (:mod:`nao_lab.naoqi.emulator`) advances it and
sends its commands to the backing robot.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from nao_lab.model.joints import HIP_COUPLING, JOINT_NAMES
from nao_lab.model.params import robot_params
from nao_lab.model.postures import stand_init_joints
from nao_lab.naoqi import names as names_
from nao_lab.robot.robot import Robot

#: Chain names ALMotion accepts, expanded to body names.
CHAINS: dict[str, tuple[str, ...]] = {
    "Body": names_.BODY_NAMES,
    "JointActuators": names_.BODY_NAMES,
    "Joints": names_.BODY_NAMES,
    "Head": names_.BODY_NAMES[0:2],
    "LArm": names_.BODY_NAMES[2:8],
    "LLeg": names_.BODY_NAMES[8:14],
    "RLeg": names_.BODY_NAMES[14:20],
    "RArm": names_.BODY_NAMES[20:26],
}

#: The hands: body names ALMotion accepts that the backing robot does not have.
HANDS = ("LHand", "RHand")


def resolve_body_names(names: Any) -> tuple[str, ...]:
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


def broadcast(values: Any, count: int, what: str) -> list[float]:
    """ALMotion's value argument: one number for all names, or one per name."""
    if isinstance(values, (int, float)):
        return [float(values)] * count
    values = [float(v) for v in values]
    if len(values) == 1 and count > 1:
        return values * count
    if len(values) != count:
        raise RuntimeError(f"ALMotion: {len(values)} {what} for {count} joint names")
    return values


def _hips_coupled(targets: dict[str, float]) -> dict[str, float]:
    """``targets`` with LHipYawPitch's also RHipYawPitch's: one motor drives both, and
    LHipYawPitch wins a conflict."""
    left, right = HIP_COUPLING
    if left in targets:
        targets[right] = targets[left]
    return targets


class Ramp:
    """A linear ramp of one value from ``start`` at ``start_s`` to ``end`` at ``end_s``."""

    def __init__(self, start: float, end: float, start_s: float, end_s: float):
        self.start, self.end, self.start_s, self.end_s = start, end, start_s, end_s

    def at(self, now_s: float) -> float:
        if now_s >= self.end_s or self.end_s <= self.start_s:
            return self.end
        alpha = max(0.0, (now_s - self.start_s) / (self.end_s - self.start_s))
        return self.start + alpha * (self.end - self.start)


class EmulatedBody:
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
        state = robot.read()
        self.measured_rad = self.to_own_order(state.names, state.positions_rad)
        self.commanded_rad = self.measured_rad.copy()
        self.target_rad = self.measured_rad.copy()
        self.fraction = np.full(len(self.joint_names), 0.1)
        # DCM timed commands: per joint (start_ms, start_rad, end_ms, end_rad), or None.
        self.dcm_segments: list[tuple[float, float, float, float] | None] = [None] * len(self.joint_names)
        # NAO boots with stiffness 0 (the joints are free).
        self.stiffness = np.zeros(len(self.joint_names))
        self.stiffness_ramps: list[Ramp | None] = [None] * len(self.joint_names)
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

    def to_own_order(self, names: tuple[str, ...], values: np.ndarray) -> np.ndarray:
        """``values`` of the joints ``names`` in this body's joint order."""
        lookup = dict(zip(names, np.asarray(values, dtype=float)))
        return np.array([lookup[n] for n in self.joint_names], dtype=float)

    def set_stiffness_ramp(self, body_names: tuple[str, ...], stiffness: float, duration_s: float) -> None:
        now_s = self.clock_ns() * 1e-9
        for name in body_names:
            i = self.index.get(name)
            if i is not None:
                self.stiffness_ramps[i] = Ramp(float(self.stiffness[i]), stiffness, now_s, now_s + duration_s)
            elif name in self.hand_stiffness:
                self.hand_stiffness[name] = stiffness

    def hold_measured(self) -> None:
        """Make the measured pose the command and the target (after postures and falls)."""
        self.commanded_rad = self.measured_rad.copy()
        self.target_rad = self.measured_rad.copy()
        self.dcm_segments = [None] * len(self.joint_names)

    def set_targets(self, body_names: tuple[str, ...], values: list[float], fraction: float) -> None:
        """ALMotion.setAngles' targets, clamped to the joint limits (nothing once fallen)."""
        with self.lock:
            if self.fallen:
                return
            for name, value in _hips_coupled(dict(zip(body_names, values))).items():
                if name in HANDS:
                    self.hands[name] = min(1.0, max(0.0, value))
                    continue
                i = self.index.get(name)
                if i is None:
                    continue
                if not math.isfinite(value):
                    raise RuntimeError(f"ALMotion.setAngles: non-finite angle for {name}")
                self.target_rad[i] = min(self.upper_rad[i], max(self.lower_rad[i], value))
                self.fraction[i] = fraction
                self.dcm_segments[i] = None

    def set_dcm_targets(self, joints: tuple[str, ...], end_values: list[float], now_ms: float, end_ms: float) -> None:
        """DCM's timed commands: each joint from its command now to its end value at ``end_ms``."""
        with self.lock:
            if self.fallen:
                return
            for joint, value in _hips_coupled(dict(zip(joints, end_values))).items():
                i = self.index.get(joint)
                if i is None:
                    continue
                value = min(self.upper_rad[i], max(self.lower_rad[i], value))
                self.dcm_segments[i] = (now_ms, float(self.commanded_rad[i]), end_ms, value)

    def angles(self, body_names: tuple[str, ...], use_sensors: bool) -> list[float]:
        """ALMotion.getAngles: measured or commanded angles [rad] (the hands' openings)."""
        with self.lock:
            source = self.measured_rad if use_sensors else self.commanded_rad
            return [float(self.hands[n]) if n in HANDS else float(source[self.index[n]]) for n in body_names if n in self.index or n in HANDS]

    def set_stiffnesses(self, body_names: tuple[str, ...], values: list[float]) -> None:
        """ALMotion.setStiffnesses: at once, ending any ramp of those joints."""
        with self.lock:
            for name, value in zip(body_names, values):
                i = self.index.get(name)
                if i is not None:
                    self.stiffness[i] = min(1.0, max(0.0, value))
                    self.stiffness_ramps[i] = None
                elif name in self.hand_stiffness:
                    self.hand_stiffness[name] = min(1.0, max(0.0, value))

    def stiffnesses(self, body_names: tuple[str, ...]) -> list[float]:
        """ALMotion.getStiffnesses."""
        with self.lock:
            return [float(self.stiffness[self.index[n]]) if n in self.index else float(self.hand_stiffness.get(n, 0.0)) for n in body_names]

    def free(self) -> bool:
        """The fall manager's reaction: kill the motion tasks, then free the joints. False
        when the robot had fallen already (nothing done)."""
        with self.lock:
            if self.fallen:
                return False
            self.fallen = True
            self.hold_measured()
            self.stiffness[:] = 0.0
            self.stiffness_ramps = [None] * len(self.joint_names)
            self.hand_stiffness = {name: 0.0 for name in HANDS}
            self.awake = False
        return True

    def advance(self, now_ns: int, dt_s: float) -> tuple[np.ndarray, bool]:
        """One ALMotion cycle of the commands: the stiffness ramps, the DCM segments, each
        joint toward its target at its speed; the command now and whether any joint is stiff."""
        now_s = now_ns * 1e-9
        now_ms = now_ns / 1e6
        with self.lock:
            for i, ramp in enumerate(self.stiffness_ramps):
                if ramp is not None:
                    self.stiffness[i] = ramp.at(now_s)
                    if now_s >= ramp.end_s:
                        self.stiffness_ramps[i] = None
            active = self.stiffness > 0.0
            step_rad = self.fraction * self.max_speed_rad_s * dt_s
            for i, segment in enumerate(self.dcm_segments):
                if segment is None:
                    continue
                start_ms, start_rad, end_ms, end_rad = segment
                if now_ms >= end_ms or end_ms <= start_ms:
                    self.target_rad[i] = end_rad
                else:
                    alpha = max(0.0, (now_ms - start_ms) / (end_ms - start_ms))
                    self.target_rad[i] = start_rad + alpha * (end_rad - start_rad)
                # The DCM follows its interpolated command at motor speed.
                step_rad[i] = self.max_speed_rad_s[i] * dt_s
            delta = np.clip(self.target_rad - self.commanded_rad, -step_rad, step_rad)
            self.commanded_rad = np.where(active, self.commanded_rad + delta, self.commanded_rad)
            # One motor drives both HipYawPitch joints.
            left, right = (self.index[n] for n in HIP_COUPLING)
            self.commanded_rad[right] = self.commanded_rad[left]
            return self.commanded_rad.copy(), bool(active.any())
