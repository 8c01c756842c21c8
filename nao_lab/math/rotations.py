"""Roll-pitch-yaw angles (Z-Y-X: R = Rz(yaw) Ry(pitch) Rx(roll)), planar poses and quaternions."""

from __future__ import annotations

import math

import numpy as np


def rpy_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) [rad] of a rotation matrix, Z-Y-X convention."""
    r = rotation
    return np.array(
        [
            math.atan2(r[2, 1], r[2, 2]),
            math.atan2(-r[2, 0], math.hypot(r[2, 1], r[2, 2])),
            math.atan2(r[1, 0], r[0, 0]),
        ]
    )


def matrix_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation matrix Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rpy_rate_from_angular_velocity(rpy: np.ndarray) -> np.ndarray:
    """3x3 matrix mapping a world-frame angular velocity to (roll, pitch, yaw) rates.

    Inverse of omega_world = E(rpy) @ rpy_dot with
    E = [[cy cp, -sy, 0], [sy cp, cy, 0], [-sp, 0, 1]]; singular only at pitch = +-90 deg,
    far from any walking posture.
    """
    _, pitch, yaw = rpy
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy / cp, sy / cp, 0.0],
            [-sy, cy, 0.0],
            [cy * sp / cp, sy * sp / cp, 1.0],
        ]
    )


def tilt_from_roll_pitch(roll_rad: float, pitch_rad: float) -> float:
    """Tilt from vertical [rad] of a body with these roll and pitch angles (R = Rz Ry Rx): the
    angle between its z axis and the world's, whatever its yaw. An inertial unit's AngleX and
    AngleY are such angles."""
    return math.acos(max(-1.0, min(1.0, math.cos(roll_rad) * math.cos(pitch_rad))))


def wrap_angle(angle_rad: float | np.ndarray) -> float | np.ndarray:
    """Angle wrapped into [-pi, pi)."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi


def planar_transform(x_m: float, y_m: float, yaw_rad: float, z_m: float = 0.0) -> np.ndarray:
    """4x4 transform of a frame at (x, y, z) rotated by yaw about the world z axis."""
    transform = np.eye(4)
    transform[:3, :3] = matrix_from_rpy(0.0, 0.0, yaw_rad)
    transform[:3, 3] = [x_m, y_m, z_m]
    return transform


def rigid_inverse(transform: np.ndarray) -> np.ndarray:
    """The inverse of a 4x4 rigid transform: (R, p) -> (R^T, -R^T p), exact where a general
    inverse would round."""
    inverse = np.eye(4)
    rotation = transform[:3, :3]
    inverse[:3, :3] = rotation.T
    inverse[:3, 3] = -rotation.T @ transform[:3, 3]
    return inverse


def planar_pose(transform: np.ndarray) -> tuple[float, float, float]:
    """(x, y, yaw) of a 4x4 transform projected on the floor [m, m, rad]."""
    return float(transform[0, 3]), float(transform[1, 3]), float(math.atan2(transform[1, 0], transform[0, 0]))


def quaternion_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) with w >= 0 of a 3x3 rotation matrix.

    Shepperd's method: it picks the largest of the four squared components first, so the result
    stays accurate near 180 degree rotations where the trace-only formula loses precision.
    In plain floats: the log converts a dozen rotations each tick, and numpy's per-element
    indexing costs more than the arithmetic.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(rotation, dtype=float).reshape(3, 3).tolist()
    trace = r00 + r11 + r22
    candidates = (trace, r00, r11, r22)
    largest = candidates.index(max(candidates))
    if largest == 0:
        w = 0.5 * math.sqrt(max(0.0, 1.0 + trace))
        f = 0.25 / w
        x, y, z = (r21 - r12) * f, (r02 - r20) * f, (r10 - r01) * f
    elif largest == 1:
        x = 0.5 * math.sqrt(max(0.0, 1.0 + r00 - r11 - r22))
        f = 0.25 / x
        w, y, z = (r21 - r12) * f, (r01 + r10) * f, (r02 + r20) * f
    elif largest == 2:
        y = 0.5 * math.sqrt(max(0.0, 1.0 - r00 + r11 - r22))
        f = 0.25 / y
        w, x, z = (r02 - r20) * f, (r01 + r10) * f, (r12 + r21) * f
    else:
        z = 0.5 * math.sqrt(max(0.0, 1.0 - r00 - r11 + r22))
        f = 0.25 / z
        w, x, y = (r10 - r01) * f, (r02 + r20) * f, (r12 + r21) * f
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    sign = -1.0 if w < 0.0 else 1.0  # q and -q are the same rotation; w >= 0 makes the output unique
    return np.array([x, y, z, w]) * (sign / norm)


def rotation_from_quaternion(quaternion: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a quaternion (x, y, z, w), normalised first."""
    q = np.asarray(quaternion, dtype=float).reshape(4)
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
