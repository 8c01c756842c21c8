"""The kinematic mock's body sensors on their own (nao_lab.robot.mock_sensors): the inertial
unit's angles are the torso's roll and pitch whatever its yaw, and the FSR totals split the
weight borne by the other sole's share."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao_lab.model.pin import pin
from nao_lab.robot.mock_sensors import fsr_foot_weights_kg, inertial_torso_angles_rad


@pytest.mark.parametrize("yaw_rad", [0.0, 0.7, -2.5, math.pi])
def test_the_inertial_unit_reads_roll_and_pitch_whatever_the_yaw(yaw_rad):
    roll_rad, pitch_rad = 0.05, -0.12
    torso = np.eye(4)
    # Z-Y-X: yaw, then pitch, then roll
    torso[:3, :3] = pin.utils.rotate("z", yaw_rad) @ pin.utils.rotate("y", pitch_rad) @ pin.utils.rotate("x", roll_rad)
    torso[:3, 3] = (1.0, -2.0, 0.3)
    angles = inertial_torso_angles_rad(torso)
    assert all(type(angle) is float for angle in angles)
    np.testing.assert_allclose(angles, (roll_rad, pitch_rad), atol=1e-12)


@pytest.mark.parametrize("share", [0.0, 0.2, 0.5, 0.83, 1.0])
def test_the_feet_bear_the_weight_split_by_the_other_soles_share(share):
    mass_kg = 5.3
    left_kg, right_kg = fsr_foot_weights_kg("left", share, mass_kg)
    assert left_kg + right_kg == pytest.approx(mass_kg, rel=1e-12)
    assert right_kg == pytest.approx(share * mass_kg) and left_kg == pytest.approx((1.0 - share) * mass_kg)
    # the right foot the stance: the same split, mirrored
    assert fsr_foot_weights_kg("right", share, mass_kg) == (right_kg, left_kg)


def test_a_robot_lying_on_the_floor_weighs_nothing_on_its_feet():
    assert fsr_foot_weights_kg("left", 0.0, 0.0) == (0.0, 0.0)
    assert fsr_foot_weights_kg("right", 0.0, 5.3) == (0.0, 5.3)
