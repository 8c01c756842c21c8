"""Roll-pitch-yaw angles (Z-Y-X: R = Rz(yaw) Ry(pitch) Rx(roll)) and planar poses."""

from __future__ import annotations

import math

import numpy as np


def rpy_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) [rad] of a rotation matrix, Z-Y-X convention."""
    r = rotation
    return np.array([
        math.atan2(r[2, 1], r[2, 2]),
        math.atan2(-r[2, 0], math.hypot(r[2, 1], r[2, 2])),
        math.atan2(r[1, 0], r[0, 0]),
    ])


def matrix_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation matrix Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def rpy_rate_from_angular_velocity(rpy: np.ndarray) -> np.ndarray:
    """3x3 matrix mapping a world-frame angular velocity to (roll, pitch, yaw) rates.

    Inverse of omega_world = E(rpy) @ rpy_dot with
    E = [[cy cp, -sy, 0], [sy cp, cy, 0], [-sp, 0, 1]]; singular only at pitch = +-90 deg,
    far from any walking posture.
    """
    _, pitch, yaw = rpy
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy / cp, sy / cp, 0.0],
        [-sy, cy, 0.0],
        [cy * sp / cp, sy * sp / cp, 1.0],
    ])


def wrap_angle(angle_rad: float | np.ndarray) -> float | np.ndarray:
    """Angle wrapped into [-pi, pi)."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi


def planar_transform(x_m: float, y_m: float, yaw_rad: float, z_m: float = 0.0) -> np.ndarray:
    """4x4 transform of a frame at (x, y, z) rotated by yaw about the world z axis."""
    transform = np.eye(4)
    transform[:3, :3] = matrix_from_rpy(0.0, 0.0, yaw_rad)
    transform[:3, 3] = [x_m, y_m, z_m]
    return transform


def planar_pose(transform: np.ndarray) -> tuple[float, float, float]:
    """(x, y, yaw) of a 4x4 transform projected on the floor [m, m, rad]."""
    return float(transform[0, 3]), float(transform[1, 3]), float(math.atan2(transform[1, 0], transform[0, 0]))
