"""Whether a robot stands: both soles down and flat, stiffness on, from its own sensors.

A safe stop is only reported as safe when this says so; a start only calls a robot
"standing already" when this says so. It reads what the robot itself reports (the joint
encoders through the model's kinematics, the inertial unit, the foot pressure sensors where
present, the stiffness), never a simulator's ground truth, so that it means the same on a
real NAO.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_lab.math.rotations import matrix_from_rpy
from nao_lab.model.nao_model import NaoModel
from nao_lab.robot.robot import JointState

#: Largest height of one sole above the other, along the lower one's normal, of a robot on
#: both feet [m]. A stand posture puts them level; NAO's link tolerances and encoder offsets
#: make the nominal kinematics disagree by a few millimetres, a lifted swing foot by 1-2 cm.
MAX_SOLE_HEIGHT_GAP_M = 0.008
#: Largest angle between the two soles' planes [rad].
MAX_SOLE_TILT_RAD = math.radians(4.0)
#: Largest tilt of either sole from the horizontal by the inertial unit [rad]: it catches a
#: robot lying or tipping on both feet; a unit's bias, and a peer that reports the torso's
#: angles by its own convention (a StandInit read as 11.5 deg), stay within it.
MAX_SOLE_TILT_BY_INERTIAL_RAD = math.radians(20.0)
#: Stiffness below which the joints cannot hold the robot up.
MIN_STIFFNESS = 0.5
#: A foot bearing less than this is off the floor [kg]; FSR totals of both feet below
#: ``MIN_FSR_TOTAL_KG`` are no reading (a peer that does not simulate them).
MIN_FOOT_WEIGHT_KG = 0.4
MIN_FSR_TOTAL_KG = 1.5


@dataclass(frozen=True)
class StandCheck:
    """The answer.

    Attributes:
        standing: True: both soles down and flat and stiffness on; False: not; None: the
            robot could not be read.
        detail: What was found, for a person ("both soles down and flat, stiffness 1.00").
    """

    standing: bool | None
    detail: str


def _tilt_rad(z_axis: np.ndarray) -> float:
    return float(math.acos(float(np.clip(z_axis[2], -1.0, 1.0))))


def check_standing(model: NaoModel, joint_state: JointState) -> StandCheck:
    """Both soles down and flat, and stiffness on, by the robot's own readings.

    Args:
        model: The robot's kinematics (nominal: the check's bounds allow for its errors).
        joint_state: A fresh reading (``robot.read(stiffness=True)``), with the inertial unit,
            the FSR and the legs' stiffness where the robot has them.
    """
    stiffness = joint_state.stiffness
    q = joint_state.positions_rad
    left = model.transform_sole_to_torso("left", q)
    right = model.transform_sole_to_torso("right", q)
    problems = []
    # the higher sole's height above the lower one, along the lower one's normal
    right_in_left = np.linalg.inv(left) @ right
    gap_m = float(right_in_left[2, 3])
    if abs(gap_m) > MAX_SOLE_HEIGHT_GAP_M:
        higher, lower = ("right", "left") if gap_m > 0 else ("left", "right")
        problems.append(f"the {higher} sole is {1000 * abs(gap_m):.1f} mm above the {lower} one")
    between_rad = _tilt_rad(right_in_left[:3, 2])
    if between_rad > MAX_SOLE_TILT_RAD:
        problems.append(f"the soles are {math.degrees(between_rad):.1f} deg apart")
    if joint_state.torso_angles_rad is not None:
        roll, pitch = joint_state.torso_angles_rad
        torso_in_world = matrix_from_rpy(roll, pitch, 0.0)
        for side, sole in (("left", left), ("right", right)):
            tilt = _tilt_rad(torso_in_world @ sole[:3, 2])
            if tilt > MAX_SOLE_TILT_BY_INERTIAL_RAD:
                problems.append(f"the {side} sole is tilted {math.degrees(tilt):.1f} deg")
    weights = joint_state.foot_weight_kg
    if weights is not None and sum(weights) >= MIN_FSR_TOTAL_KG:
        for side, weight in zip(("left", "right"), weights):
            if weight < MIN_FOOT_WEIGHT_KG:
                problems.append(f"the {side} foot bears {weight:.1f} kg (off the floor)")
    if stiffness is not None and stiffness < MIN_STIFFNESS:
        problems.append(f"the leg stiffness is {stiffness:.2f}")
    if problems:
        return StandCheck(False, "; ".join(problems))
    sensed = "kinematics" + (", inertial unit" if joint_state.torso_angles_rad is not None else "")
    if weights is not None and sum(weights) >= MIN_FSR_TOTAL_KG:
        sensed += ", foot pressure"
    stiff = "stiffness not reported" if stiffness is None else f"stiffness {stiffness:.2f}"
    return StandCheck(True, f"both soles down and flat ({sensed}), {stiff}")
