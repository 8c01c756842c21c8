"""The NAO in pinocchio: a free-flyer base at the torso and the paper's 24 joints.

:class:`NaoModel` owns one pinocchio model and its data, and speaks in NAOqi joint order
(:data:`nao_lab.model.joints.JOINT_NAMES`) and 4x4 homogeneous transforms. Configuration
vectors ``q`` are pinocchio's: ``[x, y, z, qx, qy, qz, qw, joints in pinocchio order]``
(nq = 31, nv = 30). Not thread-safe: each user owns its NaoModel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nao_lab.errors import FrameNotFoundError
from nao_lab.model.joints import HIP_COUPLING, JOINT_NAMES, LEG_JOINTS, joint_index
from nao_lab.model.params import RobotParams, robot_params
from nao_lab.model.pin import pin
from nao_lab.model.urdf import SOLE_LINKS, urdf_from_params

#: Sole frame per side.
SOLE_FRAMES = {side: sole for side, (sole, _ankle) in SOLE_LINKS.items()}
#: Foot-tag frame per side.
TAG_FRAMES = {"left": "l_foot_tag", "right": "r_foot_tag"}
TORSO_FRAME = "torso"
#: pinocchio's (x, y, z, qx, qy, qz, qw) of the identity pose: SE3ToXYZQUAT(SE3.Identity()), exactly.
IDENTITY_BASE_XYZQUAT = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
IDENTITY_BASE_XYZQUAT.flags.writeable = False


@dataclass(frozen=True)
class FootTagMounting:
    """Where a foot's AprilTag sits, in the sole frame.

    Attributes:
        offset_m: Tag centre (x forward, y left) in the sole frame [m].
        height_m: Tag centre above the sole plane (the floor, when the foot is flat) [m].
        yaw_rad: From the sole's x axis to the tag's x axis [rad].
    """

    offset_m: tuple[float, float] = (0.02, 0.0)
    height_m: float = 0.045
    yaw_rad: float = 0.0

    def transform_tag_to_sole(self) -> np.ndarray:
        """4x4 pose of the tag frame (x, y in the tag plane, z up) in the sole frame."""
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        transform = np.eye(4)
        transform[:2, :2] = [[c, -s], [s, c]]
        transform[:3, 3] = [self.offset_m[0], self.offset_m[1], self.height_m]
        return transform


def se3_from_matrix(transform: np.ndarray) -> pin.SE3:
    """A pinocchio SE3 from a 4x4 homogeneous transform."""
    return pin.SE3(np.ascontiguousarray(transform[:3, :3]), np.ascontiguousarray(transform[:3, 3]))


class NaoModel:
    """Kinematics and dynamics of one NAO version.

    Args:
        params: The parameter table; V6 when omitted.
        tag_mountings: Foot-tag mounting per side ("left", "right"); the default mounting
            when omitted.
    """

    def __init__(
        self,
        params: RobotParams | None = None,
        tag_mountings: dict[str, FootTagMounting] | None = None,
    ):
        self.params = params if params is not None else robot_params("V6")
        self.model = pin.buildModelFromXML(urdf_from_params(self.params), pin.JointModelFreeFlyer())
        mountings = tag_mountings or {}
        self.tag_mountings = {side: mountings.get(side, FootTagMounting()) for side in ("left", "right")}
        for side, frame_name in TAG_FRAMES.items():
            sole_id = self.model.getFrameId(SOLE_FRAMES[side])
            sole = self.model.frames[sole_id]
            placement = sole.placement * se3_from_matrix(self.tag_mountings[side].transform_tag_to_sole())
            self.model.addFrame(pin.Frame(frame_name, sole.parentJoint, sole_id, placement, pin.FrameType.OP_FRAME))
        self.data = self.model.createData()

        self.joint_names: tuple[str, ...] = JOINT_NAMES
        ids = [self.model.getJointId(name) for name in JOINT_NAMES]
        #: Index of each joint of JOINT_NAMES in q and in v.
        self.q_index = np.array([self.model.joints[i].idx_q for i in ids])
        self.v_index = np.array([self.model.joints[i].idx_v for i in ids])
        table = {joint.name: joint for joint in self.params.joints}
        self.lower_rad = np.array([table[n].lower_rad for n in JOINT_NAMES])
        self.upper_rad = np.array([table[n].upper_rad for n in JOINT_NAMES])
        self.velocity_limit_rad_s = np.array([table[n].velocity_limit_rad_s for n in JOINT_NAMES])
        self.effort_limit_nm = np.array([table[n].effort_limit_nm for n in JOINT_NAMES])
        self.mass_kg = float(sum(inertia.mass for inertia in self.model.inertias))
        self._frame_ids = {frame.name: i for i, frame in enumerate(self.model.frames)}
        self.hip_coupling_index = (joint_index(HIP_COUPLING[0]), joint_index(HIP_COUPLING[1]))

    # ---------------------------------------------------------------- configurations
    @property
    def nq(self) -> int:
        """Size of a configuration vector (31)."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Size of a velocity vector (30)."""
        return self.model.nv

    def configuration(self, transform_torso_to_world: np.ndarray, joint_positions_rad: np.ndarray) -> np.ndarray:
        """The pinocchio configuration for a torso pose and joint angles (JOINT_NAMES order)."""
        return self._configuration_from_base(pin.SE3ToXYZQUAT(se3_from_matrix(transform_torso_to_world)), joint_positions_rad)

    def _configuration_from_base(self, base_xyzquat: np.ndarray, joint_positions_rad: np.ndarray) -> np.ndarray:
        """The configuration for a base given as pinocchio's (x, y, z, qx, qy, qz, qw) and joint angles."""
        q = np.empty(self.model.nq)
        q[:7] = base_xyzquat
        q[self.q_index] = joint_positions_rad
        return q

    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """Joint angles [rad] in JOINT_NAMES order from a configuration."""
        return q[self.q_index].copy()

    def neutral_joints(self) -> np.ndarray:
        """All joints at zero (legs straight, arms pointing forward) [rad]."""
        return np.zeros(len(JOINT_NAMES))

    def clamp_joints(self, joint_positions_rad: np.ndarray, margin_rad: float = 0.0) -> np.ndarray:
        """Joint angles clamped into [lower + margin, upper - margin]."""
        return np.clip(joint_positions_rad, self.lower_rad + margin_rad, self.upper_rad - margin_rad)

    # ---------------------------------------------------------------- frames
    def frame_id(self, name: str) -> int:
        """pinocchio index of frame ``name``. Raises FrameNotFoundError."""
        try:
            return self._frame_ids[name]
        except KeyError:
            raise FrameNotFoundError(name, tuple(self._frame_ids)) from None

    def forward_kinematics(self, q: np.ndarray) -> None:
        """Update every joint and frame placement for configuration ``q``."""
        pin.framesForwardKinematics(self.model, self.data, q)

    def frame_transform(self, name: str) -> np.ndarray:
        """4x4 world pose of frame ``name`` after :meth:`forward_kinematics`."""
        return self.data.oMf[self.frame_id(name)].homogeneous

    def transform_frame_to_world(self, q: np.ndarray, name: str) -> np.ndarray:
        """4x4 world pose of frame ``name`` at configuration ``q``."""
        self.forward_kinematics(q)
        return self.frame_transform(name)

    def transform_sole_to_torso(self, side: str, joint_positions_rad: np.ndarray) -> np.ndarray:
        """4x4 pose of the ``side`` sole in the torso frame, for joint angles in JOINT_NAMES order."""
        # The torso at the world's origin: a constant base, not converted from a 4x4 on every call
        # (the controller and the simulated robot ask for this many times per tick).
        return self.transform_frame_to_world(self._configuration_from_base(IDENTITY_BASE_XYZQUAT, joint_positions_rad), SOLE_FRAMES[side])

    def transform_torso_to_world_from_stance(self, side: str, transform_sole_to_world: np.ndarray, joint_positions_rad: np.ndarray) -> np.ndarray:
        """Torso pose implied by the ``side`` sole's world pose and the joint angles.

        This is the paper's Section V base estimate when the sole pose comes from vision.
        """
        return transform_sole_to_world @ np.linalg.inv(self.transform_sole_to_torso(side, joint_positions_rad))

    def configuration_from_stance(self, side: str, transform_sole_to_world: np.ndarray, joint_positions_rad: np.ndarray) -> np.ndarray:
        """The full configuration with the ``side`` sole at ``transform_sole_to_world``."""
        torso = self.transform_torso_to_world_from_stance(side, transform_sole_to_world, joint_positions_rad)
        return self.configuration(torso, joint_positions_rad)

    def frame_jacobian(self, q: np.ndarray, name: str, reference: pin.ReferenceFrame = pin.LOCAL_WORLD_ALIGNED) -> np.ndarray:
        """6 x nv Jacobian [linear; angular] of frame ``name`` at ``q``."""
        return pin.computeFrameJacobian(self.model, self.data, q, self.frame_id(name), reference)

    def center_of_mass(self, q: np.ndarray) -> np.ndarray:
        """Whole-body centre of mass in the world [m]."""
        return pin.centerOfMass(self.model, self.data, q).copy()

    def sole_outline(self, side: str) -> np.ndarray:
        """Sole outline polygon (x, y) in the ``side`` sole frame [m] (the right sole mirrors the left)."""
        outline = np.array(self.params.left_sole_outline_m)
        return outline if side == "left" else outline * [1.0, -1.0]

    def leg_joint_indices(self, side: str) -> np.ndarray:
        """Indices of the ``side`` leg joints in JOINT_NAMES order, hip to ankle."""
        return np.array([joint_index(n) for n in LEG_JOINTS[side]])
