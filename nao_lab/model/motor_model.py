"""NAO's joint motors as a servo sees them: the torque-speed line, the current limit that
stiffness scales, and the winding's heating.

A brushed DC motor driven by a voltage gives its stall torque at rest and none at its
no-load speed; through the gearbox, a joint gets the motor's torque times the ratio times
the gearbox efficiency (:data:`nao_lab.model.params.GEARBOX_EFFICIENCY`: Aldebaran's stall
torques leave it out). NAO's motor boards also limit the current, and the stiffness (0..1)
is the share of that limit a joint may use: the torque a joint gets is the smaller of the
current limit's and the torque-speed line's.

The current heats the winding (I^2 R). Each motor is one thermal pole: its temperature
rises towards ambient + (I / I_continuous)^2 x the rise at the continuous torque, with the
motor's thermal time constant, and cools towards ambient when the current stops. Past its
'hot' temperature a motor's current limit falls, as NAOqi lowers a hot joint's stiffness
(the constants are in :mod:`nao_lab.model.params`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from nao_lab.model.params import (
    AMBIENT_TEMPERATURE_C,
    GEARBOX_EFFICIENCY,
    HOT_CURRENT_SHARES,
    HOT_TEMPERATURES_C,
    MOTOR_THERMAL_TIME_CONSTANT_S,
    WINDING_RISE_AT_CONTINUOUS_TORQUE_K,
    MotorParams,
)


def line_stall_torque_nm(motor: MotorParams, efficiency: float = GEARBOX_EFFICIENCY) -> float:
    """The joint's stall torque through a gearbox of ``efficiency`` [N m]."""
    return efficiency * motor.stall_torque_nm


def back_emf_damping_nm_s_rad(motor: MotorParams, efficiency: float = GEARBOX_EFFICIENCY) -> float:
    """Slope of the joint's torque-speed line [N m s/rad]: the stall torque through the
    gearbox over the no-load speed (the gearbox loses torque, not speed)."""
    return line_stall_torque_nm(motor, efficiency) / motor.no_load_speed_rad_s


def torque_speed_limit_nm(motor: MotorParams, speed_rad_s: float, efficiency: float = GEARBOX_EFFICIENCY) -> float:
    """The largest torque the joint gets driving at ``speed_rad_s`` with the full voltage [N m]:
    the stall torque at rest, none at the no-load speed and beyond."""
    return line_stall_torque_nm(motor, efficiency) * max(1.0 - abs(speed_rad_s) / motor.no_load_speed_rad_s, 0.0)


def joint_torque_limit_nm(
    motor: MotorParams, current_limit_share: float, stiffness: float, speed_rad_s: float = 0.0, efficiency: float = GEARBOX_EFFICIENCY
) -> float:
    """The torque the joint gets [N m]: the current limit's (``current_limit_share`` of the
    stall current, times ``stiffness``) or the torque-speed line's, the smaller."""
    current_nm = stiffness * current_limit_share * line_stall_torque_nm(motor, efficiency)
    return min(current_nm, torque_speed_limit_nm(motor, speed_rad_s, efficiency))


def current_ratio(motor: MotorParams, joint_torque_nm: float, efficiency: float = GEARBOX_EFFICIENCY) -> float:
    """The motor's current over its continuous current [-]: its torque (the joint's over ratio
    and efficiency) over its continuous torque; the current is proportional to the torque."""
    motor_torque_nm = abs(joint_torque_nm) / (motor.gear_ratio * efficiency)
    return motor_torque_nm / motor.continuous_torque_motor_nm


def temperature_state(temperature_c: float) -> int:
    """NAOqi's temperature state of a motor at ``temperature_c`` (0 regular .. 3 critically hot)."""
    return int(sum(temperature_c >= threshold for threshold in HOT_TEMPERATURES_C))


def hot_current_share(temperature_c: float) -> float:
    """Share of its current limit a motor at ``temperature_c`` keeps [-]: 1 below 'hot',
    then falling linearly through the thresholds to 0 at 'critically hot'."""
    return float(np.interp(temperature_c, HOT_TEMPERATURES_C, HOT_CURRENT_SHARES))


class MotorThermals:
    """The temperatures of a set of motors, each a first-order thermal pole.

    Args:
        motors: The motors, one per temperature.
        efficiency: Gearbox efficiency (a joint torque's share of the motor's, times the ratio).
        ambient_c: Temperature the motors cool towards [deg C].
        initial_c: Temperature they start at [deg C] (None: ambient).
        time_constant_s: Thermal time constant [s].
        rise_at_continuous_k: Steady rise at the continuous current [K].
    """

    def __init__(
        self,
        motors: Sequence[MotorParams],
        efficiency: float = GEARBOX_EFFICIENCY,
        ambient_c: float = AMBIENT_TEMPERATURE_C,
        initial_c: float | None = None,
        time_constant_s: float = MOTOR_THERMAL_TIME_CONSTANT_S,
        rise_at_continuous_k: float = WINDING_RISE_AT_CONTINUOUS_TORQUE_K,
    ):
        self.ambient_c = ambient_c
        self.time_constant_s = time_constant_s
        self.rise_at_continuous_k = rise_at_continuous_k
        # the joint torque of a motor's continuous current
        self._continuous_nm = np.array([m.continuous_torque_motor_nm * m.gear_ratio * efficiency for m in motors])
        self.temperatures_c = np.full(len(motors), ambient_c if initial_c is None else initial_c, dtype=float)

    def step(self, joint_torques_nm: np.ndarray, dt_s: float) -> None:
        """Advance by ``dt_s`` with the joints applying ``joint_torques_nm`` over it."""
        steady_c = self.ambient_c + self.rise_at_continuous_k * (np.asarray(joint_torques_nm, dtype=float) / self._continuous_nm) ** 2
        # exact for a torque held over dt_s
        self.temperatures_c = steady_c + (self.temperatures_c - steady_c) * np.exp(-dt_s / self.time_constant_s)

    def states(self) -> np.ndarray:
        """Each motor's temperature state (0..3)."""
        return np.array([temperature_state(t) for t in self.temperatures_c], dtype=int)

    def current_shares(self) -> np.ndarray:
        """Share of its current limit each motor keeps at its temperature [-]."""
        return np.interp(self.temperatures_c, HOT_TEMPERATURES_C, HOT_CURRENT_SHARES)
