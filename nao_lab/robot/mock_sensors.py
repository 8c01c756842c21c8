"""The kinematic mock's body sensors: what NAO's inertial unit and foot pressure sensors
would report, from the true bodies.

A real NAO reads its torso's roll and pitch in the world from its inertial unit (AngleX,
AngleY) and the weight on each foot from the FSRs under its soles. The mock has no forces, so
it models both from its true state: the angles are the true torso's, and the weight on the
feet is the robot's mass split by the share the other sole bears (where the centre of mass
lies between the soles, :meth:`nao_lab.robot.mock_support.MockSupport.bodies`). The trial's
fall and landing checks read these as they would a real robot's.
"""

from __future__ import annotations

import numpy as np

from nao_lab.math.rotations import rpy_from_matrix


def inertial_torso_angles_rad(transform_torso_to_world: np.ndarray) -> tuple[float, float]:
    """The torso's (roll, pitch) in the world [rad], from its 4x4 world pose: an inertial
    unit's AngleX and AngleY (Z-Y-X angles, whatever the yaw)."""
    roll, pitch, _ = rpy_from_matrix(transform_torso_to_world[:3, :3])
    return float(roll), float(pitch)


def fsr_foot_weights_kg(stance: str, other_share: float, borne_kg: float) -> tuple[float, float]:
    """The weight each sole bears (left, right) [kg]: what the FSRs total.

    Args:
        stance: The side of the stance sole ("left" or "right").
        other_share: The share of the weight the other sole bears [-], in [0, 1].
        borne_kg: The weight the feet bear together [kg]: the robot's mass while it stands,
            0 once it lies on the floor.
    """
    stance_kg, other_kg = (1.0 - other_share) * borne_kg, other_share * borne_kg
    left_kg, right_kg = (stance_kg, other_kg) if stance == "left" else (other_kg, stance_kg)
    return float(left_kg), float(right_kg)
