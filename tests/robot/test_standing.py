"""The standing check: a stand posture passes; a lifted foot, a tilted body, an unloaded foot
and a limp robot do not, each named with its number."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao_lab.model.joints import JOINT_NAMES
from nao_lab.model.postures import stand_init_joints
from nao_lab.robot.robot import JointState
from nao_lab.robot.standing import check_standing


@pytest.fixture(scope="module")
def standing_joints() -> np.ndarray:
    """NAO's StandInit, both soles on the floor."""
    return stand_init_joints()


def _state(joints, torso=(0.0, 0.0), weights=(2.7, 2.7), stiffness=1.0) -> JointState:
    return JointState(0, JOINT_NAMES, np.asarray(joints, dtype=float), torso, weights, stiffness=stiffness)


def test_a_stand_posture_is_standing(model, standing_joints):
    found = check_standing(model, _state(standing_joints))
    assert found.standing is True and "both soles down and flat" in found.detail and "foot pressure" in found.detail


def test_a_foot_lifted_by_the_knee_is_not_standing_and_its_height_is_said(model, standing_joints):
    lifted = standing_joints.copy()
    for joint, delta in (("RHipPitch", -0.2), ("RKneePitch", 0.4), ("RAnklePitch", -0.2)):
        lifted[JOINT_NAMES.index(joint)] += delta
    found = check_standing(model, _state(lifted))
    right = model.transform_sole_to_torso("right", lifted)
    left = model.transform_sole_to_torso("left", lifted)
    height_mm = 1000 * (np.linalg.inv(left) @ right)[2, 3]
    assert found.standing is False and height_mm > 8.0
    assert f"the right sole is {height_mm:.1f} mm above the left one" in found.detail


@pytest.mark.parametrize(
    ("torso", "weights", "stiffness", "expected"),
    [
        ((math.radians(25.0), 0.0), (2.7, 2.7), 1.0, "the left sole is tilted 25."),  # (StandInit leans 0.6 deg)
        ((0.0, 0.0), (5.3, 0.1), 1.0, "the right foot bears 0.1 kg (off the floor)"),
        ((0.0, 0.0), (2.7, 2.7), 0.0, "the leg stiffness is 0.00"),
    ],
)
def test_what_the_sensors_say_against_a_stand(model, standing_joints, torso, weights, stiffness, expected):
    found = check_standing(model, _state(standing_joints, torso, weights, stiffness))
    assert found.standing is False and expected in found.detail


def test_fsr_totals_no_robot_could_stand_on_are_no_reading(model, standing_joints):
    # a peer that does not simulate the foot pressure answers zeros: the kinematics decide
    assert check_standing(model, _state(standing_joints, weights=(0.0, 0.0), stiffness=None)).standing is True
