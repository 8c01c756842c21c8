"""The NAO H25 parameter table: joints, links and soles, V6 by default and V5 selectable.

Our own transcription of public NAO facts (Aldebaran documentation and the Aldebaran-generated
URDFs): the numbers are the documented ones, the table layout is ours. Conventions:

- Frames follow NAOqi: x forward, y left, z up. At the zero pose (legs straight, arms pointing
  forward) every joint frame is parallel to the torso frame, so no joint has a rotation offset.
- ``origin_xyz_m`` is the joint's origin in its parent link frame [m]; ``axis`` is in that frame.
- Limits are the documented ranges [rad] (legs: the 6-decimal values of the joints page),
  velocity limits the URDF values [rad/s]: conservative, as they stem from the V3 motors.
- Link inertia is about the link's centre of mass, in link axes, URDF tensor convention
  ``(ixx, ixy, ixz, iyy, iyz, izz)`` [kg m^2]; the hand's mass is part of the wrist link.
- V5 and V6 share kinematics and every mass except the head.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from nao_lab.errors import ConfigError

#: Sole plane below the AnkleRoll axis [m] (documented FootHeight, V3.3 and later).
SOLE_BELOW_ANKLE_M = 0.04519

#: Robot versions the table describes.
VERSIONS = ("V6", "V5")


@dataclass(frozen=True)
class JointParams:
    """One revolute joint.

    Attributes:
        name: NAOqi joint name.
        parent_link: Link the joint is mounted on.
        child_link: Link the joint moves.
        origin_xyz_m: Joint origin in the parent link frame [m].
        axis: Unit rotation axis in the parent (= child at zero) frame.
        lower_rad: Lower position limit [rad].
        upper_rad: Upper position limit [rad].
        velocity_limit_rad_s: Speed limit [rad/s].
        effort_limit_nm: Torque limit [N m].
    """

    name: str
    parent_link: str
    child_link: str
    origin_xyz_m: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower_rad: float
    upper_rad: float
    velocity_limit_rad_s: float
    effort_limit_nm: float


@dataclass(frozen=True)
class LinkParams:
    """One rigid link.

    Attributes:
        name: Link name (the joint moving it is the joint whose child_link it is).
        mass_kg: Mass [kg].
        com_m: Centre of mass in the link frame [m].
        inertia_kgm2: Inertia about the CoM in link axes (ixx, ixy, ixz, iyy, iyz, izz) [kg m^2].
    """

    name: str
    mass_kg: float
    com_m: tuple[float, float, float]
    inertia_kgm2: tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class RobotParams:
    """The whole parameter table of one robot version.

    Attributes:
        version: "V6" or "V5".
        joints: The 24 joints of the paper's model (hands fixed), in NAOqi body order.
        links: The torso (floating base) and the 24 links the joints move.
        sole_below_ankle_m: Sole plane below the AnkleRoll axis [m].
        left_sole_outline_m: Left sole outline polygon (x, y) in the left sole frame [m];
            the right sole is its mirror in y.
    """

    version: str
    joints: tuple[JointParams, ...]
    links: tuple[LinkParams, ...]
    sole_below_ankle_m: float
    left_sole_outline_m: tuple[tuple[float, float], ...]

    @property
    def joint_names(self) -> tuple[str, ...]:
        """NAOqi names of the joints, in table order."""
        return tuple(joint.name for joint in self.joints)

    @property
    def total_mass_kg(self) -> float:
        """Sum of the link masses [kg]."""
        return sum(link.mass_kg for link in self.links)

    def joint(self, name: str) -> JointParams:
        """The joint called ``name``."""
        for joint in self.joints:
            if joint.name == name:
                return joint
        from nao_lab.errors import UnknownJointError

        raise UnknownJointError(name, self.joint_names)


# The HipYawPitch axes lie at 45 deg in the torso's y-z plane (the URDF rounds to 0.707106).
_HALF_SQRT2 = 0.5**0.5

_J = JointParams
_L = LinkParams

# name, parent link, child link, origin (m), axis, lower (rad), upper (rad), velocity (rad/s), effort (N m)
_JOINTS = (
    _J("HeadYaw", "torso", "Neck", (0.0, 0.0, 0.1265), (0.0, 0.0, 1.0), -2.085668, 2.085668, 8.26797, 1.547),
    _J("HeadPitch", "Neck", "Head", (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), -0.671952, 0.514872, 7.19407, 1.532),
    _J("LShoulderPitch", "torso", "LShoulder", (0.0, 0.098, 0.1), (0.0, 1.0, 0.0), -2.085668, 2.085668, 8.26797, 1.329),
    _J("LShoulderRoll", "LShoulder", "LBicep", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), -0.314159, 1.32645, 7.19407, 1.7835),
    _J("LElbowYaw", "LBicep", "LElbow", (0.105, 0.015, 0.0), (1.0, 0.0, 0.0), -2.085668, 2.085668, 8.26797, 1.547),
    _J("LElbowRoll", "LElbow", "LForeArm", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), -1.544616, -0.034907, 7.19407, 1.532),
    _J("LWristYaw", "LForeArm", "l_wrist", (0.05595, 0.0, 0.0), (1.0, 0.0, 0.0), -1.823869, 1.823869, 24.6229, 0.4075),
    _J("LHipYawPitch", "torso", "LPelvis", (0.0, 0.05, -0.085), (0.0, _HALF_SQRT2, -_HALF_SQRT2), -1.145303, 0.74081, 4.16174, 3.348),
    _J("LHipRoll", "LPelvis", "LHip", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), -0.379472, 0.790477, 4.16174, 3.348),
    _J("LHipPitch", "LHip", "LThigh", (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), -1.535889, 0.48409, 6.40239, 3.023),
    _J("LKneePitch", "LThigh", "LTibia", (0.0, 0.0, -0.1), (0.0, 1.0, 0.0), -0.092346, 2.112528, 6.40239, 3.023),
    _J("LAnklePitch", "LTibia", "LAnklePitch", (0.0, 0.0, -0.1029), (0.0, 1.0, 0.0), -1.189516, 0.922747, 6.40239, 3.023),
    _J("LAnkleRoll", "LAnklePitch", "l_ankle", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), -0.39788, 0.769001, 4.16174, 3.348),
    _J("RHipYawPitch", "torso", "RPelvis", (0.0, -0.05, -0.085), (0.0, _HALF_SQRT2, _HALF_SQRT2), -1.145303, 0.74081, 4.16174, 3.348),
    _J("RHipRoll", "RPelvis", "RHip", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), -0.790477, 0.379472, 4.16174, 3.348),
    _J("RHipPitch", "RHip", "RThigh", (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), -1.535889, 0.48409, 6.40239, 3.0226),
    _J("RKneePitch", "RThigh", "RTibia", (0.0, 0.0, -0.1), (0.0, 1.0, 0.0), -0.103083, 2.120198, 6.40239, 3.0226),
    _J("RAnklePitch", "RTibia", "RAnklePitch", (0.0, 0.0, -0.1029), (0.0, 1.0, 0.0), -1.186448, 0.932056, 6.40239, 3.0226),
    _J("RAnkleRoll", "RAnklePitch", "r_ankle", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), -0.768992, 0.397935, 4.16174, 3.348),
    _J("RShoulderPitch", "torso", "RShoulder", (0.0, -0.098, 0.1), (0.0, 1.0, 0.0), -2.085668, 2.085668, 8.26797, 1.329),
    _J("RShoulderRoll", "RShoulder", "RBicep", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), -1.32645, 0.314159, 7.19407, 1.783),
    _J("RElbowYaw", "RBicep", "RElbow", (0.105, -0.015, 0.0), (1.0, 0.0, 0.0), -2.085668, 2.085668, 8.26797, 1.547),
    _J("RElbowRoll", "RElbow", "RForeArm", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.034907, 1.544616, 7.19407, 1.532),
    _J("RWristYaw", "RForeArm", "r_wrist", (0.05595, 0.0, 0.0), (1.0, 0.0, 0.0), -1.823869, 1.823869, 24.6229, 0.4075),
)

# name, mass (kg), CoM (m), inertia about CoM (kg m^2)
_LINKS_V5 = (
    _L("torso", 1.04956, (-0.00413, 0.0, 0.04342), (0.00308361, 1.43116e-05, -3.30211e-05, 0.0028835, -2.70793e-05, 0.0015924)),
    _L("Neck", 0.07842, (-1e-05, 0.0, -0.02742), (1.60324e-05, 1.57e-09, 3.16276e-09, 1.70394e-05, -5.295e-08, 5.53372e-06)),
    _L("Head", 0.60533, (-0.00112, 0.0, 0.05258), (0.000957766, 8.78814e-06, 5.33702e-06, 0.000816836, -2.99579e-05, 0.000984976)),
    _L("LShoulder", 0.09304, (-0.00165, -0.02663, 0.00014), (1.83025e-05, 2.06011e-06, 1.88776e-09, 1.39005e-05, -3.66592e-07, 2.01862e-05)),
    _L("LBicep", 0.15777, (0.02455, 0.00563, 0.0033), (8.7181e-05, -2.53381e-05, -1.4213e-05, 0.000274712, 4.71439e-07, 0.000241812)),
    _L("LElbow", 0.06483, (-0.02744, 0.0, -0.00014), (5.59588e-06, 4.21e-09, 2.92241e-07, 2.66179e-05, -1.84e-09, 2.76294e-05)),
    _L("LForeArm", 0.07761, (0.02556, 0.00281, 0.00076), (2.46746e-05, 3.23152e-06, 1.58221e-06, 3.83837e-05, 1.39194e-07, 3.59708e-05)),
    _L("l_wrist", 0.18533, (0.03434, -0.00088, 0.00308), (6.86477e-05, 1.15465e-07, -2.87254e-06, 0.000135756, 2.67539e-06, 0.000133228)),
    _L("RShoulder", 0.09304, (-0.00165, 0.02663, 0.00014), (1.83025e-05, -2.06011e-06, 1.88776e-09, 1.39005e-05, 3.66592e-07, 2.01862e-05)),
    _L("RBicep", 0.15777, (0.02455, -0.00563, 0.0033), (0.000103401, 5.48849e-05, -1.32643e-05, 0.00027077, 9.16707e-06, 0.000254529)),
    _L("RElbow", 0.06483, (-0.02744, 0.0, -0.00014), (5.59588e-06, 4.21e-09, 2.92241e-07, 2.66179e-05, -1.84e-09, 2.76294e-05)),
    _L("RForeArm", 0.07761, (0.02556, -0.00281, 0.00076), (2.47331e-05, -3.2418e-06, 9.06451e-07, 3.84719e-05, -1.38804e-07, 3.59319e-05)),
    _L("r_wrist", 0.18533, (0.03434, 0.00088, 0.00308), (6.86477e-05, 1.13165e-05, -2.87254e-06, 0.000135756, 3.68003e-06, 0.000133228)),
    _L("LPelvis", 0.06981, (-0.00781, -0.01114, 0.02661), (2.3407e-05, 1.07922e-06, -1.76003e-06, 4.76355e-05, 2.76058e-06, 4.97021e-05)),
    _L("LHip", 0.14053, (-0.01549, 0.00029, -0.00515), (2.38445e-05, -6.53605e-07, 7.12893e-06, 6.08246e-05, -2.14072e-07, 5.43691e-05)),
    _L("LThigh", 0.38968, (0.00138, 0.00221, -0.05373), (0.000509844, 2.11296e-06, 5.64129e-05, 0.000465358, -7.91029e-06, 0.000301098)),
    _L("LTibia", 0.30142, (0.00453, 0.00225, -0.04936), (0.000446171, 3.70584e-06, -3.09008e-05, 0.000388084, 6.01953e-06, 0.000185516)),
    _L("LAnklePitch", 0.13416, (0.00045, 0.00029, 0.00685), (3.22034e-05, -8.83212e-09, 4.27549e-06, 6.7943e-05, 2.84849e-07, 5.48269e-05)),
    _L("l_ankle", 0.17184, (0.02542, 0.0033, -0.03239), (8.72911e-05, 8.71925e-06, -2.10563e-06, 0.000353024, 3.73459e-07, 0.000412846)),
    _L("RPelvis", 0.06981, (-0.00781, 0.01114, 0.02661), (3.18766e-05, -1.07152e-06, -1.77295e-06, 5.18361e-05, -7.00664e-06, 5.39657e-05)),
    _L("RHip", 0.14053, (-0.01549, -0.00029, -0.00515), (2.38475e-05, 6.12085e-07, 7.10235e-06, 6.0824e-05, 2.12392e-07, 5.43727e-05)),
    _L("RThigh", 0.38968, (0.00138, -0.00221, -0.05373), (0.000510607, -2.02799e-06, 5.69893e-05, 0.0004665, 7.09563e-06, 0.000301333)),
    _L("RTibia", 0.30142, (0.00453, -0.00225, -0.04936), (0.000446921, -3.96872e-06, -3.94009e-05, 0.000387711, -5.00034e-06, 0.000183741)),
    _L("RAnklePitch", 0.13416, (0.00045, -0.00029, 0.00685), (3.22017e-05, 4.68321e-08, 4.28821e-06, 6.79885e-05, -2.71089e-07, 5.48747e-05)),
    _L("r_ankle", 0.17184, (0.02542, -0.0033, -0.03239), (8.71513e-05, -8.53992e-06, -2.35184e-06, 0.000352156, -4.81708e-07, 0.000412125)),
)

_HEAD_V6 = _L("Head", 0.65973, (0.00108886, 0.00146278, 0.0571855), (0.00077097, 4.76784e-06, 9.62477e-06, 0.000680374, -1.85791e-05, 0.000714702))

# Left sole outline (x, y) in the left sole frame [m], 32 points (V6 sole).
_LEFT_SOLE_OUTLINE = (
    (-0.05457, -0.015151),
    (-0.050723, -0.021379),
    (-0.04262, -0.030603),
    (-0.037661, -0.033714),
    (-0.03297, -0.034351),
    (0.0577, -0.038771),
    (0.063951, -0.038362),
    (0.073955, -0.03729),
    (0.079702, -0.03532),
    (0.084646, -0.033221),
    (0.087648, -0.031482),
    (0.091805, -0.027692),
    (0.094009, -0.024299),
    (0.096868, -0.018802),
    (0.099419, -0.01015),
    (0.100097, -0.001573),
    (0.098991, 0.008695),
    (0.097014, 0.016504),
    (0.093996, 0.02418),
    (0.090463, 0.02951),
    (0.084545, 0.0361),
    (0.079895, 0.039545),
    (0.074154, 0.042654),
    (0.065678, 0.046145),
    (0.057207, 0.047683),
    (0.049911, 0.048183),
    (-0.031248, 0.051719),
    (-0.03593, 0.049621),
    (-0.040999, 0.045959),
    (-0.045156, 0.042039),
    (-0.04905, 0.037599),
    (-0.054657, 0.029814),
)


def robot_params(version: str = "V6") -> RobotParams:
    """The parameter table of NAO H25 ``version`` ("V6" or "V5").

    Raises:
        ConfigError: ``version`` is not one the table describes.
    """
    if version not in VERSIONS:
        raise ConfigError(f"unknown robot version '{version}'; choose one of {', '.join(VERSIONS)}", field="robot.version")
    links = _LINKS_V5
    if version == "V6":
        links = tuple(_HEAD_V6 if link.name == "Head" else link for link in _LINKS_V5)
    return RobotParams(
        version=version,
        joints=_JOINTS,
        links=links,
        sole_below_ankle_m=SOLE_BELOW_ANKLE_M,
        left_sole_outline_m=_LEFT_SOLE_OUTLINE,
    )


@dataclass(frozen=True)
class MotorParams:
    """The gearmotor behind one joint (NAO6 datasheet, H25600 rev 10/2024).

    A brushed DC motor driven by a voltage has a torque-speed line: its stall torque at rest,
    none at its no-load speed. Seen at the joint, through the gear ratio N and without the
    (unpublished) gearbox efficiency, torques scale by N, speeds by 1/N, and the rotor's
    inertia and its back-EMF damping by N^2.

    Attributes:
        model: Motor part number.
        gear_ratio: Reduction from motor to joint [-].
        stall_torque_motor_nm: Stall torque at the motor shaft [N m].
        continuous_torque_motor_nm: Largest continuous torque at the motor shaft [N m].
        no_load_speed_motor_rpm: No-load speed of the motor shaft [rpm].
        rotor_inertia_kgm2: Rotor inertia [kg m^2]. The datasheet gives none: these are
            typical values of coreless motors of the same diameter (22 mm: 3e-7, 16-17 mm:
            about 7e-8), an estimate good to a factor of two.
    """

    model: str
    gear_ratio: float
    stall_torque_motor_nm: float
    continuous_torque_motor_nm: float
    no_load_speed_motor_rpm: float
    rotor_inertia_kgm2: float

    @property
    def stall_torque_nm(self) -> float:
        """Stall torque at the joint [N m]."""
        return self.stall_torque_motor_nm * self.gear_ratio

    @property
    def continuous_torque_nm(self) -> float:
        """Largest continuous torque at the joint [N m]."""
        return self.continuous_torque_motor_nm * self.gear_ratio

    @property
    def no_load_speed_rad_s(self) -> float:
        """No-load speed at the joint [rad/s]."""
        return self.no_load_speed_motor_rpm * 2.0 * np.pi / 60.0 / self.gear_ratio

    @property
    def reflected_inertia_kgm2(self) -> float:
        """The rotor's inertia seen at the joint, rotor inertia x N^2 [kg m^2]."""
        return self.rotor_inertia_kgm2 * self.gear_ratio**2

    @property
    def back_emf_damping_nm_s_rad(self) -> float:
        """The slope of the torque-speed line at the joint, stall torque / no-load speed
        [N m s/rad]: the damping a voltage-driven motor adds to its joint."""
        return self.stall_torque_nm / self.no_load_speed_rad_s


def _motor(model: str, ratio: float, stall_mnm: float, continuous_mnm: float, rpm: float, rotor_kgm2: float) -> MotorParams:
    return MotorParams(model, ratio, stall_mnm * 1e-3, continuous_mnm * 1e-3, rpm, rotor_kgm2)


# NAO6 datasheet motor types: 1 22NT82213P, 2 17N88208E, 3 16GT83210E, 4 DCX 16S, 5 22NT Z20
_TYPE1_201 = _motor("22NT82213P", 201.3, 65.0, 17.8, 8700.0, 3.0e-7)
_TYPE5_131 = _motor("22NT Z20", 130.85, 65.0, 17.8, 8700.0, 3.0e-7)
_TYPE2_51 = _motor("17N88208E", 50.61, 9.4, 4.9, 8400.0, 8.0e-8)
_TYPE3_150 = _motor("16GT83210E", 150.27, 14.3, 6.2, 10700.0, 7.0e-8)
_TYPE3_173 = _motor("16GT83210E", 173.22, 14.3, 6.2, 10700.0, 7.0e-8)
_TYPE4_150 = _motor("DCX 16S", 150.27, 22.4, 2.6, 11400.0, 7.0e-8)

#: The motor of each joint (the same name without its side prefix).
_MOTORS = {
    "HeadYaw": _TYPE3_150,
    "HeadPitch": _TYPE3_173,
    "ShoulderPitch": _TYPE4_150,
    "ShoulderRoll": _TYPE3_173,
    "ElbowYaw": _TYPE3_150,
    "ElbowRoll": _TYPE3_173,
    "WristYaw": _TYPE2_51,
    "HipYawPitch": _TYPE1_201,
    "HipRoll": _TYPE1_201,
    "HipPitch": _TYPE5_131,
    "KneePitch": _TYPE5_131,
    "AnklePitch": _TYPE5_131,
    "AnkleRoll": _TYPE1_201,
}


def joint_motor(name: str) -> MotorParams:
    """The gearmotor of joint ``name`` (NAOqi name).

    The table is the V6 datasheet's; the V5 motors are not in our sources, and we use the V6
    ones for both versions. The two HipYawPitch joints share one motor.

    Raises:
        UnknownJointError: ``name`` is not one of the 24 joints.
    """
    key = name[1:] if name[:1] in ("L", "R") and name[1:] in _MOTORS else name
    if key not in _MOTORS:
        from nao_lab.errors import UnknownJointError

        raise UnknownJointError(name, tuple(j.name for j in _JOINTS))
    return _MOTORS[key]


#: Efficiency of NAO's gear trains [-]. Aldebaran gives the joints' stall torques "without
#: the ratio efficiency" (the motor's times the ratio). NAO's reductions are spur trains of
#: three to four stages (the leg ones ending in a planetary stage); at 0.90-0.92 a stage
#: that is 0.65-0.75, and we take the middle. A joint's torque, and its back-EMF damping,
#: are the motor's times ratio times this.
GEARBOX_EFFICIENCY = 0.7

#: Steady winding temperature rise of a motor held at its continuous torque [K]: a motor's
#: continuous torque is the one that brings its winding to its rated temperature, 100 deg C
#: for these coreless motors at a 25 deg C ambient (Portescap's and Maxon's ratings). The
#: heating is the copper loss I^2 R, and the current is proportional to the motor's torque,
#: so a torque T held rises (T / continuous torque)^2 times this.
WINDING_RISE_AT_CONTINUOUS_TORQUE_K = 75.0

#: Thermal time constant of a motor and its housing [s]. One pole between the winding's own
#: (10-20 s for 16-22 mm coreless motors) and the motor with its housing's (10-15 min):
#: NAO's reported temperatures climb over minutes of standing, and a leg motor held at its
#: stall current (13 times the continuous heating) turns hot within some 15 s.
MOTOR_THERMAL_TIME_CONSTANT_S = 300.0

#: Room temperature a motor cools to, and starts at [deg C].
AMBIENT_TEMPERATURE_C = 30.0

#: Temperatures at which a motor turns 'hot', 'very hot' and 'critically hot' (NAOqi's
#: temperature states 1, 2, 3) [deg C]. Aldebaran documents what the states do (hot: the
#: stiffness starts to be reduced; very hot: reduced by over 30 %; critically hot: set to
#: 0), not where they begin; these are our estimate, below the windings' 100 deg C rating.
HOT_TEMPERATURES_C = (70.0, 80.0, 90.0)

#: Share of a motor's current limit left at each hot temperature above (the limit falls
#: linearly between them, from 1 below the first) [-].
HOT_CURRENT_SHARES = (1.0, 0.7, 0.0)


def perturbed_params(params: RobotParams, rng: np.random.Generator, link_scale_range: float = 0.02) -> RobotParams:
    """A robot as built, not as drawn: every kinematic offset of ``params`` scaled by its own
    factor drawn uniformly from [1 - link_scale_range, 1 + link_scale_range].

    Each joint origin (the link length from the parent joint) and the sole height below the
    ankle get one factor each, so a link keeps its direction and only its length changes, as
    manufacturing tolerances and wear change a real NAO's. Axes, limits and masses stay as
    documented.

    Args:
        params: The nominal table.
        rng: Source of the draws (one factor per joint, then one for the sole height).
        link_scale_range: Largest relative change of a length [-], in [0, 1).

    Raises:
        ConfigError: ``link_scale_range`` is outside [0, 1).
    """
    if not 0.0 <= link_scale_range < 1.0:
        raise ConfigError(f"link_scale_range must be in [0, 1), got {link_scale_range}", field="mock.link_scale_range")
    scales = 1.0 + rng.uniform(-link_scale_range, link_scale_range, len(params.joints) + 1)
    joints = tuple(replace(joint, origin_xyz_m=tuple(float(scale * v) for v in joint.origin_xyz_m)) for joint, scale in zip(params.joints, scales))
    return replace(params, joints=joints, sole_below_ankle_m=float(scales[-1] * params.sole_below_ankle_m))


def mass_scaled_params(params: RobotParams, rng: np.random.Generator | None, mass_error: float = 0.0, mass_scale: float = 1.0) -> RobotParams:
    """A robot heavier or lighter than its table: each link's mass and inertia scaled.

    Every link gets the factor ``mass_scale`` times its own factor drawn uniformly from
    [1 - mass_error, 1 + mass_error]; its inertia scales with its mass (the same shape, a
    denser material), its centre of mass stays. The physics robot is built from the result
    while the controller keeps the nominal table: the mismatch a lab has between a model
    and its robot (batteries, wear, added markers and cables).

    Args:
        params: The nominal table.
        rng: Source of the draws (one per link); may be None when ``mass_error`` is 0.
        mass_error: Largest relative change of a link's own factor [-], in [0, 0.5].
        mass_scale: Common factor of every link's mass [-], in [0.5, 1.5].

    Raises:
        ConfigError: A factor outside its range.
    """
    if not 0.0 <= mass_error <= 0.5:
        raise ConfigError(f"link mass error must be in [0, 0.5], got {mass_error}", field="mujoco.link_mass_error")
    if not 0.5 <= mass_scale <= 1.5:
        raise ConfigError(f"link mass scale must be in [0.5, 1.5], got {mass_scale}", field="mujoco.link_mass_scale")
    own = np.ones(len(params.links)) if mass_error == 0.0 else 1.0 + rng.uniform(-mass_error, mass_error, len(params.links))
    links = tuple(
        replace(link, mass_kg=float(link.mass_kg * factor), inertia_kgm2=tuple(float(v * factor) for v in link.inertia_kgm2))
        for link, factor in zip(params.links, mass_scale * own)
    )
    return replace(params, links=links)
