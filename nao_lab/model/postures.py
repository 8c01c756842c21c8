"""NAO's named postures, as joint angles (NAOqi names, radians).

StandInit is the posture ``ALRobotPosture.goToPosture("StandInit", ...)`` reaches and the one
a NAO stands in after ``ALMotion.wakeUp``: feet together under the hips (hip roll 0), knees
bent about 40 deg, the torso leaning slightly forward, the arms hanging in front. The values
are those of NAOqi's posture library to about a degree; ALRobotPosture itself recognises a
posture within a tolerance, so a lab's robot will stand within a degree or two of them.
"""

from __future__ import annotations

import numpy as np

from nao_lab.model.joints import JOINT_NAMES

#: StandInit [rad]; joints not listed are 0.
STAND_INIT_RAD: dict[str, float] = {
    "LShoulderPitch": 1.40,
    "LShoulderRoll": 0.30,
    "LElbowYaw": -1.39,
    "LElbowRoll": -1.00,
    "RShoulderPitch": 1.40,
    "RShoulderRoll": -0.30,
    "RElbowYaw": 1.39,
    "RElbowRoll": 1.00,
    "LHipPitch": -0.45,
    "LKneePitch": 0.70,
    "LAnklePitch": -0.35,
    "RHipPitch": -0.45,
    "RKneePitch": 0.70,
    "RAnklePitch": -0.35,
}


def stand_init_joints() -> np.ndarray:
    """StandInit as a joint vector in JOINT_NAMES order [rad]."""
    return np.array([STAND_INIT_RAD.get(name, 0.0) for name in JOINT_NAMES])
