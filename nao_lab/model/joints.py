"""Joint names, groups and the left-right mirror of the paper's 24-joint NAO.

Joint vectors in nao-lab are ordered as :data:`JOINT_NAMES` (NAOqi body order without the
hands) unless a name tuple travels with them.
"""

from __future__ import annotations

import numpy as np

from nao_lab.errors import UnknownJointError

#: The 24 joints of the paper's model, in NAOqi body order (hands excluded: they are fixed).
JOINT_NAMES: tuple[str, ...] = (
    "HeadYaw",
    "HeadPitch",
    "LShoulderPitch",
    "LShoulderRoll",
    "LElbowYaw",
    "LElbowRoll",
    "LWristYaw",
    "LHipYawPitch",
    "LHipRoll",
    "LHipPitch",
    "LKneePitch",
    "LAnklePitch",
    "LAnkleRoll",
    "RHipYawPitch",
    "RHipRoll",
    "RHipPitch",
    "RKneePitch",
    "RAnklePitch",
    "RAnkleRoll",
    "RShoulderPitch",
    "RShoulderRoll",
    "RElbowYaw",
    "RElbowRoll",
    "RWristYaw",
)

#: Leg joints per side, from hip to ankle.
LEG_JOINTS: dict[str, tuple[str, ...]] = {
    "left": ("LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll"),
    "right": ("RHipYawPitch", "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll"),
}

#: The paper's q_upper (n_upper = 12): head and both arms, in NAOqi order.
UPPER_JOINTS: tuple[str, ...] = tuple(n for n in JOINT_NAMES if n not in LEG_JOINTS["left"] + LEG_JOINTS["right"])

#: Sides and their opposites.
OTHER_SIDE = {"left": "right", "right": "left"}

#: The coupled hip motor: RHipYawPitch always equals LHipYawPitch.
HIP_COUPLING = ("LHipYawPitch", "RHipYawPitch")


def joint_index(name: str) -> int:
    """Index of ``name`` in :data:`JOINT_NAMES`. Raises UnknownJointError for other names."""
    try:
        return JOINT_NAMES.index(name)
    except ValueError:
        raise UnknownJointError(name, JOINT_NAMES) from None


def mirror_joint_name(name: str) -> str:
    """The name of the joint that mirrors ``name`` across the sagittal plane (L <-> R)."""
    joint_index(name)
    if name.startswith("L"):
        return "R" + name[1:]
    if name.startswith("R"):
        return "L" + name[1:]
    return name


def mirror_joint_sign(name: str) -> float:
    """+1 or -1: the sign a mirrored angle takes.

    Mirroring in y flips rotations about x (roll) and z (yaw) and keeps those about y
    (pitch). The HipYawPitch axes are themselves mirror images, (0, 1, -1) and (0, 1, 1),
    so their angles keep their sign.
    """
    joint_index(name)
    if name.endswith("HipYawPitch"):
        return 1.0
    return -1.0 if (name.endswith("Roll") or name.endswith("Yaw")) else 1.0


_MIRROR_PERMUTATION = np.array([joint_index(mirror_joint_name(n)) for n in JOINT_NAMES])
_MIRROR_SIGNS = np.array([mirror_joint_sign(n) for n in JOINT_NAMES])


def mirror_joint_vector(positions_rad: np.ndarray) -> np.ndarray:
    """The mirror image of a joint vector in :data:`JOINT_NAMES` order."""
    positions_rad = np.asarray(positions_rad, dtype=float)
    return _MIRROR_SIGNS * positions_rad[_MIRROR_PERMUTATION]
