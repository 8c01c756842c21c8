"""The base estimate on a stance sole that tips over its edge: the inertial unit sees the
torso's tilt, the kinematics from a flat sole do not, and the estimate rotates the sole
about the edge it rests on by the tilt beyond the dead band."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao_lab.control.ik import bent_knee_joints
from nao_lab.estimation.base_estimator import TILT_DEADBAND_RAD, BaseEstimator, PlanarPose
from nao_lab.math.rotations import rpy_from_matrix
from nao_lab.model.pin import pin

STANCE_POSE = PlanarPose(0.30, 0.05, 0.1)


def _tipped_about_edge(model, side: str, roll_rad: float, pitch_rad: float = 0.0) -> np.ndarray:
    """The stance sole's true pose, tipped by (roll, pitch) in W about the lowest edge of its outline."""
    flat = STANCE_POSE.transform()
    rotation = pin.exp3(np.array([roll_rad, pitch_rad, 0.0]))
    outline = model.sole_outline(side)
    corners = (flat @ np.column_stack([outline, np.zeros(len(outline)), np.ones(len(outline))]).T)[:3].T
    heights = (corners @ rotation.T)[:, 2]
    pivot = corners[heights <= heights.min() + 1e-6].mean(axis=0)
    tip = np.eye(4)
    tip[:3, :3], tip[:3, 3] = rotation, pivot - rotation @ pivot
    return tip @ flat


def _imu(model, side: str, sole_to_world: np.ndarray, joints: np.ndarray) -> tuple[float, float]:
    roll, pitch, _ = rpy_from_matrix(model.transform_torso_to_world_from_stance(side, sole_to_world, joints)[:3, :3])
    return float(roll), float(pitch)


@pytest.mark.parametrize(
    ("side", "roll_deg", "pitch_deg"), [("left", 7.0, 0.0), ("left", -6.0, 0.0), ("right", -7.0, 0.0), ("left", 0.0, 8.0), ("right", 4.0, -5.0)]
)
def test_with_no_dead_band_the_estimate_is_the_true_torso_of_a_sole_tipped_over_its_edge(model, side, roll_deg, pitch_deg):
    joints = bent_knee_joints(model)
    truth_sole = _tipped_about_edge(model, side, math.radians(roll_deg), math.radians(pitch_deg))
    truth = model.transform_torso_to_world_from_stance(side, truth_sole, joints)
    estimator = BaseEstimator(model, side, STANCE_POSE, tilt_deadband_rad=0.0)
    estimate = estimator.update(0, joints, torso_angles_rad=_imu(model, side, truth_sole, joints))
    np.testing.assert_allclose(estimate.position_base_in_world, truth[:3, 3], atol=1e-6)
    flat = model.transform_torso_to_world_from_stance(side, STANCE_POSE.transform(), joints)
    np.testing.assert_allclose(estimate.transform_tipped_sole_to_world, truth_sole, atol=1e-9)
    assert np.linalg.norm(truth[:3, 3] - flat[:3, 3]) > 0.02  # 7 degrees at the torso's height: centimetres
    # what the controller's IK holds stays the sole as the camera sees it, flat
    np.testing.assert_allclose(estimate.transform_stance_sole_to_world, STANCE_POSE.transform())


def test_a_tilt_inside_the_dead_band_leaves_the_estimate_on_the_flat_sole(model):
    joints = bent_knee_joints(model)
    truth_sole = _tipped_about_edge(model, "left", math.radians(1.5))
    estimator = BaseEstimator(model, "left", STANCE_POSE, tilt_deadband_rad=TILT_DEADBAND_RAD)
    estimate = estimator.update(0, joints, torso_angles_rad=_imu(model, "left", truth_sole, joints))
    flat = model.transform_torso_to_world_from_stance("left", STANCE_POSE.transform(), joints)
    np.testing.assert_allclose(estimate.position_base_in_world, flat[:3, 3])
    np.testing.assert_array_equal(estimate.transform_tipped_sole_to_world, STANCE_POSE.transform())


def test_beyond_the_dead_band_only_the_excess_tilts_the_estimate(model):
    joints = bent_knee_joints(model)
    band = math.radians(2.0)
    estimator = BaseEstimator(model, "left", STANCE_POSE, tilt_deadband_rad=band)
    imu = _imu(model, "left", _tipped_about_edge(model, "left", math.radians(6.0)), joints)
    expected = model.transform_torso_to_world_from_stance("left", _tipped_about_edge(model, "left", math.radians(4.0)), joints)
    np.testing.assert_allclose(estimator.update(0, joints, torso_angles_rad=imu).position_base_in_world, expected[:3, 3], atol=1e-6)


def test_without_an_inertial_unit_or_with_the_correction_off_the_sole_is_flat(model):
    joints = bent_knee_joints(model)
    imu = _imu(model, "left", _tipped_about_edge(model, "left", math.radians(8.0)), joints)
    flat = model.transform_torso_to_world_from_stance("left", STANCE_POSE.transform(), joints)[:3, 3]
    for estimator, angles in ((BaseEstimator(model, "left", STANCE_POSE), None), (BaseEstimator(model, "left", STANCE_POSE, tilt_deadband_rad=None), imu)):
        estimate = estimator.update(0, joints, torso_angles_rad=angles)
        np.testing.assert_allclose(estimate.position_base_in_world, flat)
        np.testing.assert_array_equal(estimate.transform_tipped_sole_to_world, STANCE_POSE.transform())


def test_a_landing_is_predicted_from_the_tipped_stance(model):
    joints = bent_knee_joints(model)
    truth_sole = _tipped_about_edge(model, "left", math.radians(6.0))
    estimator = BaseEstimator(model, "left", STANCE_POSE, tilt_deadband_rad=0.0)
    estimator.update(0, joints, torso_angles_rad=_imu(model, "left", truth_sole, joints))
    estimator.switch_stance("right", 0)
    landing = truth_sole @ np.linalg.inv(model.transform_sole_to_torso("left", joints)) @ model.transform_sole_to_torso("right", joints)
    seed = estimator.stance_pose()
    assert (seed.x_m, seed.y_m) == pytest.approx((landing[0, 3], landing[1, 3]), abs=1e-9)


def test_a_sole_tipped_past_the_largest_tip_is_followed_only_that_far(model):
    # a robot falling over its toes: the estimate stays where a 10 degree tip puts it, and the
    # safety envelope's tilt limit, not a tracking error, ends the trial
    from nao_lab.estimation.base_estimator import MAX_TIP_RAD

    joints = bent_knee_joints(model)
    estimator = BaseEstimator(model, "left", STANCE_POSE, tilt_deadband_rad=TILT_DEADBAND_RAD)
    imu = _imu(model, "left", _tipped_about_edge(model, "left", 0.0, math.radians(25.0)), joints)
    expected = model.transform_torso_to_world_from_stance("left", _tipped_about_edge(model, "left", 0.0, MAX_TIP_RAD), joints)
    np.testing.assert_allclose(estimator.update(0, joints, torso_angles_rad=imu).position_base_in_world, expected[:3, 3], atol=1e-6)
