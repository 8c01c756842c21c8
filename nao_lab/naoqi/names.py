"""NAOqi names the NAOqi backend and its emulator share: services, memory keys, events.

Our own table of public NAOqi conventions (ALMotion, ALMemory and DCM documentation). The
joint names themselves are :data:`nao_lab.model.joints.JOINT_NAMES`.
"""

from __future__ import annotations

# The joint temperature states ALMemory reports (``.../Temperature/Sensor/Status``) are those
# of every robot that reports temperatures, the physics NAO too: they live with the robots.
from nao_lab.robot.temperatures import HOT_TEMPERATURE_STATE, TEMPERATURE_STATE_NAMES, temperature_state_name  # noqa: F401

#: NAOqi's default port.
DEFAULT_PORT = 9559

#: Default NAOqi address of a robot (or emulator) on this machine.
DEFAULT_URL = f"tcp://127.0.0.1:{DEFAULT_PORT}"

#: ALMotion's cycle: it interpolates setAngles targets every 20 ms (50 Hz).
ALMOTION_CYCLE_S = 0.020

#: The DCM's cycle on NAO V4/V5/V6 [s].
DCM_CYCLE_S = 0.010

#: Body names in ``ALMotion.getBodyNames("Body")`` order (26 names, 25 DOF: the hips share a motor).
BODY_NAMES: tuple[str, ...] = (
    "HeadYaw",
    "HeadPitch",
    "LShoulderPitch",
    "LShoulderRoll",
    "LElbowYaw",
    "LElbowRoll",
    "LWristYaw",
    "LHand",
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
    "RHand",
)

#: ALMemory events of the fall manager, and the RobotEvent kind each becomes.
FALL_EVENTS: dict[str, str] = {
    "ALMotion/RobotIsFalling": "falling",
    "robotHasFallen": "fallen",
}

#: ALMemory key of the robot's body identifier (the chest board's serial).
BODY_ID_KEY = "Device/DeviceList/ChestBoard/BodyId"

#: ALMemory key of the battery charge, in [0, 1].
BATTERY_CHARGE_KEY = "Device/SubDeviceList/Battery/Charge/Sensor/Value"

#: Posture family ALRobotPosture reports for a standing robot (StandInit, Stand, ...).
STANDING_FAMILY = "Standing"

#: Posture that ALRobotPosture reaches for a stand ready to walk.
STAND_POSTURE = "StandInit"

#: Alias name the backend creates in the DCM for timed joint commands.
DCM_ALIAS = "nao_lab_joint_positions"


def joint_position_sensor_key(joint: str) -> str:
    """ALMemory key of a joint's measured angle [rad]."""
    return f"Device/SubDeviceList/{joint}/Position/Sensor/Value"


def joint_position_actuator_key(joint: str) -> str:
    """ALMemory and DCM key of a joint's commanded angle [rad]."""
    return f"Device/SubDeviceList/{joint}/Position/Actuator/Value"


def joint_stiffness_actuator_key(joint: str) -> str:
    """ALMemory and DCM key of a joint's stiffness (torque limit, 0..1)."""
    return f"Device/SubDeviceList/{joint}/Hardness/Actuator/Value"


def joint_temperature_key(joint: str) -> str:
    """ALMemory key of a joint motor's temperature [deg C]."""
    return f"Device/SubDeviceList/{joint}/Temperature/Sensor/Value"


def joint_temperature_state_key(joint: str) -> str:
    """ALMemory key of a joint motor's temperature state (0 regular .. 3 critically hot)."""
    return f"Device/SubDeviceList/{joint}/Temperature/Sensor/Status"


#: ALMemory keys of the inertial unit's torso angles [rad]: AngleX (roll) and AngleY (pitch).
TORSO_ANGLE_KEYS: tuple[str, str] = (
    "Device/SubDeviceList/InertialSensor/AngleX/Sensor/Value",
    "Device/SubDeviceList/InertialSensor/AngleY/Sensor/Value",
)

#: ALMemory keys of the left and right foot pressure totals [kg].
FOOT_WEIGHT_KEYS: tuple[str, str] = (
    "Device/SubDeviceList/LFoot/FSR/TotalWeight/Sensor/Value",
    "Device/SubDeviceList/RFoot/FSR/TotalWeight/Sensor/Value",
)


def foot_weight_key(side: str) -> str:
    """ALMemory key of the ``side`` ("left" or "right") foot's FSR total weight [kg]."""
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    return FOOT_WEIGHT_KEYS[0 if side == "left" else 1]
