"""The base position estimate of the paper's Section V.

p_b = (stance sole pose in the world, from vision) composed with the forward kinematics
from the stance sole to the torso at the measured joint angles.

The stance sole does not move during a step, so its pose is the running mean of every
observation since it landed: noise falls with each frame, with no lag. Right after a
switch, before the camera has seen the new stance foot, the pose predicted by the
kinematics (old stance pose plus the legs' FK) stands in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_lab.math.rotations import planar_pose, planar_transform
from nao_lab.model.nao_model import NaoModel


@dataclass(frozen=True)
class PlanarPose:
    """A sole's pose on the floor in the world frame.

    Attributes:
        x_m: Position along X_W [m].
        y_m: Position along Y_W [m].
        yaw_rad: Heading from X_W [rad].
    """

    x_m: float
    y_m: float
    yaw_rad: float

    def transform(self) -> np.ndarray:
        """4x4 pose (z = 0, flat)."""
        return planar_transform(self.x_m, self.y_m, self.yaw_rad)


@dataclass(frozen=True)
class BaseEstimate:
    """The estimator's output at one instant.

    Attributes:
        stamp_ns: Stamp of the data it derives from [ns].
        stance: Stance side the estimate assumes.
        transform_stance_sole_to_world: Estimated stance sole pose (4x4).
        transform_torso_to_world: Estimated torso pose (4x4); p_b is its translation.
        stance_samples: Observations averaged into the stance pose (0: kinematic prediction).
    """

    stamp_ns: int
    stance: str
    transform_stance_sole_to_world: np.ndarray
    transform_torso_to_world: np.ndarray
    stance_samples: int

    @property
    def position_base_in_world(self) -> np.ndarray:
        """p_b = (x_b, y_b, z_b) [m]."""
        return self.transform_torso_to_world[:3, 3]


class BaseEstimator:
    """Stance-sole pose averaging and FK composition.

    Args:
        model: Robot model (uses its own pinocchio data: give it its own model).
        stance: Initial stance side.
        initial_stance_pose: Where the stance sole starts (the start mark on the floor).
    """

    def __init__(self, model: NaoModel, stance: str, initial_stance_pose: PlanarPose):
        self.model = model
        self._stance = stance
        self._seed = initial_stance_pose
        self._sum = np.zeros(4)  # x, y, cos(yaw), sin(yaw)
        self._count = 0
        self._last_joints: np.ndarray | None = None

    @property
    def stance(self) -> str:
        """Stance side of the current estimate."""
        return self._stance

    def stance_pose(self) -> PlanarPose:
        """The current estimate of the stance sole pose."""
        if self._count == 0:
            return self._seed
        x, y, c, s = self._sum / self._count
        return PlanarPose(float(x), float(y), math.atan2(s, c))

    def switch_stance(self, new_stance: str) -> None:
        """The other foot landed: seed its pose from the kinematics and restart the mean."""
        if new_stance == self._stance:
            return
        if self._last_joints is not None:
            old = self.stance_pose().transform()
            landing = old @ np.linalg.inv(self.model.transform_sole_to_torso(self._stance, self._last_joints)) @ self.model.transform_sole_to_torso(new_stance, self._last_joints)
            self._seed = PlanarPose(*planar_pose(landing))
        self._stance = new_stance
        self._sum[:] = 0.0
        self._count = 0

    def update(self, stamp_ns: int, joint_positions_rad: np.ndarray, stance_observation: PlanarPose | None) -> BaseEstimate:
        """Fold in a stance-sole observation (None when the tag is not seen) and estimate p_b.

        Args:
            stamp_ns: Stamp of the joint reading and observation [ns] (aligned by the caller).
            joint_positions_rad: Measured joint angles, JOINT_NAMES order.
            stance_observation: The stance sole's observed pose, if any.
        """
        self._last_joints = np.array(joint_positions_rad, dtype=float)
        if stance_observation is not None:
            o = stance_observation
            self._sum += [o.x_m, o.y_m, math.cos(o.yaw_rad), math.sin(o.yaw_rad)]
            self._count += 1
        stance_transform = self.stance_pose().transform()
        torso = self.model.transform_torso_to_world_from_stance(self._stance, stance_transform, self._last_joints)
        return BaseEstimate(stamp_ns, self._stance, stance_transform, torso, self._count)
