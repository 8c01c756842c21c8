"""nao_lab.math.rotations against pinocchio's own functions (math/ sits below the model and
may not import pinocchio; these tests hold it to pinocchio's results instead)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao_lab.math import rotations
from nao_lab.model.pin import pin

RNG = np.random.default_rng(20261224)
#: Roll-pitch-yaw triples: random ones, a walking posture's, and near pitch +-90 deg.
RPYS = [RNG.uniform([-math.pi, -1.5, -math.pi], [math.pi, 1.5, math.pi]) for _ in range(50)] + [
    np.array([0.02, -0.05, 1.2]),
    np.array([0.3, 1.55, -2.0]),
    np.array([-0.3, -1.55, 2.5]),
]


def _random_rotations(count: int) -> list[np.ndarray]:
    rotations_ = [pin.Quaternion(*RNG.normal(size=4)).normalized().matrix() for _ in range(count)]
    # near 180 deg about each axis: where a trace-only quaternion formula loses precision
    for axis in np.eye(3):
        rotations_.append(pin.AngleAxis(math.pi - 1e-9, axis).matrix())
        rotations_.append(pin.AngleAxis(math.pi, axis).matrix())
    return rotations_


@pytest.mark.parametrize("rpy", RPYS)
def test_rpy_and_matrix_match_pinocchio(rpy):
    np.testing.assert_allclose(rotations.matrix_from_rpy(*rpy), pin.rpy.rpyToMatrix(*rpy), atol=1e-12)
    rotation = pin.rpy.rpyToMatrix(*rpy)
    np.testing.assert_allclose(rotations.rpy_from_matrix(rotation), pin.rpy.matrixToRpy(rotation), atol=1e-9)


@pytest.mark.parametrize("rpy", RPYS[:-2])  # the rate map is singular at pitch = +-90 deg
def test_rpy_rates_invert_pinocchios_world_jacobian(rpy):
    jacobian = pin.rpy.computeRpyJacobian(rpy, pin.ReferenceFrame.WORLD)  # omega_world = J rpy_dot
    np.testing.assert_allclose(rotations.rpy_rate_from_angular_velocity(rpy), np.linalg.inv(jacobian), atol=1e-9)


def test_quaternions_match_pinocchio_also_near_180_degrees():
    for rotation in _random_rotations(50):
        q = rotations.quaternion_from_rotation(rotation)
        expected = pin.Quaternion(rotation).coeffs()  # (x, y, z, w)
        expected = expected if expected[3] >= 0 else -expected
        if abs(expected[3]) < 1e-12:  # w = 0: q and -q are both w >= 0
            expected = expected if np.dot(expected, q) >= 0 else -expected
        np.testing.assert_allclose(q, expected, atol=1e-9)
        assert q[3] >= 0.0 and np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(rotations.rotation_from_quaternion(q), rotation, atol=1e-9)
        np.testing.assert_allclose(rotations.rotation_from_quaternion(2.5 * q), rotation, atol=1e-9)  # normalised first


def test_tilt_is_the_angle_between_the_z_axes_whatever_the_yaw():
    for roll, pitch, yaw in RPYS:
        z_axis = pin.rpy.rpyToMatrix(roll, pitch, yaw)[:, 2]
        assert rotations.tilt_from_roll_pitch(roll, pitch) == pytest.approx(math.acos(np.clip(z_axis[2], -1.0, 1.0)), abs=1e-9)


def test_planar_poses_round_trip_and_wrap():
    for x, y, yaw in RNG.uniform([-2, -2, -math.pi], [2, 2, math.pi], size=(20, 3)):
        transform = rotations.planar_transform(x, y, yaw, 0.3)
        np.testing.assert_allclose(transform[:3, :3], pin.rpy.rpyToMatrix(0.0, 0.0, yaw), atol=1e-12)
        assert rotations.planar_pose(transform) == pytest.approx((x, y, yaw))
    assert rotations.wrap_angle(math.pi) == pytest.approx(-math.pi)
    np.testing.assert_allclose(rotations.wrap_angle(np.array([3 * math.pi / 2, -3 * math.pi / 2, 0.1])), [-math.pi / 2, math.pi / 2, 0.1])


def test_a_rigid_inverse_is_pinocchios_and_undoes_the_transform():
    rng = np.random.default_rng(3)
    for _ in range(20):
        placement = pin.SE3.Random()
        transform = placement.homogeneous
        inverse = rotations.rigid_inverse(transform)
        np.testing.assert_allclose(inverse, placement.inverse().homogeneous, atol=1e-12)
        np.testing.assert_allclose(inverse @ transform, np.eye(4), atol=1e-12)
        points = rng.normal(size=(5, 3))
        moved = points @ transform[:3, :3].T + transform[:3, 3]
        np.testing.assert_allclose(moved @ inverse[:3, :3].T + inverse[:3, 3], points, atol=1e-12)
