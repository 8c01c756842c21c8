"""MJCF generation from the parameter table: the NAO as a MuJoCo physics model.

The same table as the URDF of the pinocchio model (:mod:`nao_lab.model.urdf`), so the two
agree on masses, centres of mass, inertias and every frame; what MuJoCo adds is physics:

- **Base.** The torso carries a free joint; the 24 joints are hinges with the table's limits.
- **Motors.** Each joint's armature is its motor's rotor inertia reflected through the gear
  (rotor inertia x ratio^2). A voltage-driven DC motor's torque falls linearly with its
  speed (:mod:`nao_lab.model.motor_model`): the joint's stall torque through the gearbox's
  efficiency at rest, none at the no-load speed, so a servo that saturates reaches the
  motor's no-load speed and no more.
- **Servos.** Two MuJoCo actuators per motor: a ``position`` actuator, a PD loop as on
  NAO's motor boards, saturated at the joint's stall torque through the gearbox (the full
  voltage), and a ``damper`` of the motor's back-EMF damping (stall torque / no-load speed;
  its control is 1 with the driver on, 0 off); together they are the torque-speed line. The
  joint's ``actuatorfrcrange`` then limits their sum to the current limit
  (:attr:`ServoSettings.torque_limit`: the stall current, or the current of the URDF's
  rated effort), which the robot side scales by the stiffness and a hot motor's share.
  NAO's servo gains are unpublished. The position gain of each joint is chosen so that,
  unsaturated and unloaded, the servo follows its target as a first-order lag of
  :attr:`ServoSettings.time_constant_s` (kp = (back-EMF damping + kv) / time constant, with
  a lossless gearbox's back-EMF: the tuning the walk was made with; through the gearbox the
  back-EMF damps less and the lag is 68 ms, not 75). 75 ms by default: with NAO's 20 ms
  command cycle its joints trail a moving target by a few cycles, and stiffer servos (25-40 ms) make the walk's landings bounce (the
  default walk then fails in half of the seeds). The velocity gain kv is
  :attr:`ServoSettings.velocity_gain_ratio` times the motor's back-EMF damping: with the
  back-EMF alone, a stance leg carrying the body is a spring of about 1.3 Hz with 15 % of
  critical damping, and the robot rocks several degrees on its soles each step, which a real
  NAO (geared 130:1 and 201:1, its gearbox friction and the board's loop damping it) does
  not; with kv at twice the back-EMF the body's modes are damped to about half of critical.
- **Hip coupling.** LHipYawPitch and RHipYawPitch are one motor on NAO: an equality
  constraint makes RHipYawPitch equal LHipYawPitch, and one actuator, on LHipYawPitch,
  drives both. The motor's armature is split between the two joints, so the coupled joint
  carries the motor's once; its back-EMF damper acts on LHipYawPitch alone, as its servo.
- **Contact.** Each sole is one box at the sole outline's bounding box (15.5 x 9.0 cm), its
  bottom face on the sole plane. A box rather than four spheres at the FSRs: the FSRs sit
  well inside the outline (10 of the 15.5 cm in x), and spheres there would shrink the
  support polygon, and so the room the gait's ZMP has, by a third; the real sole is flat and
  rigid, which a box is too. Elsewhere a few capsules, a torso box and a head sphere touch
  the floor only, so that a fallen robot lies on it; **self-collision is off** (no pair of
  robot geoms collides: the gait keeps the feet apart, and the arms hang clear of the body).
- **World.** A floor plane with Coulomb friction :attr:`MjcfOptions.floor_friction`, a
  1 ms step and MuJoCo's implicit-in-velocity integrator (the motor damping stays stable on
  the light wrist and head links).

Sites mark the frames of the pinocchio model: ``torso``, ``l_sole`` and ``r_sole``; the foot
bodies are ``l_ankle`` and ``r_ankle`` (link frames as in the URDF).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nao_lab.errors import ConfigError
from nao_lab.model.joints import HIP_COUPLING, JOINT_NAMES
from nao_lab.model.motor_model import back_emf_damping_nm_s_rad, line_stall_torque_nm
from nao_lab.model.params import GEARBOX_EFFICIENCY, JointParams, RobotParams, joint_motor
from nao_lab.model.urdf import SOLE_LINKS

#: Name of the floor geom.
FLOOR_GEOM = "floor"
#: Collision geom of each sole.
SOLE_GEOMS = {"left": "l_sole_box", "right": "r_sole_box"}
#: Site of each sole frame (the URDF's sole link names).
SOLE_SITES = {side: sole for side, (sole, _ankle) in SOLE_LINKS.items()}
#: Body of each foot (the URDF's ankle links).
FOOT_BODIES = {side: ankle for side, (_sole, ankle) in SOLE_LINKS.items()}
TORSO_BODY = "torso"
TORSO_SITE = "torso"
#: The servos' torque limits at stiffness 1 (see :attr:`ServoSettings.torque_limit`).
TORQUE_LIMITS = ("stall", "rated")
#: Name of the back-EMF damper actuator of a joint's motor.
DAMPER_SUFFIX = "_back_emf"

#: Thickness of the sole boxes [m] (their bottom face is the sole plane).
SOLE_BOX_THICKNESS_M = 0.01

# collision bits: the floor collides with robot geoms, robot geoms with nothing of their own
_FLOOR_BITS = 'contype="1" conaffinity="2"'
_ROBOT_BITS = 'contype="2" conaffinity="0"'


@dataclass(frozen=True)
class ServoSettings:
    """NAO's joint position servo as emulated (its real gains are not published).

    Attributes:
        time_constant_s: Unsaturated, unloaded response of every servo, a first-order lag
            [s]: each joint's position gain is its whole damping (the motor's back-EMF and
            the servo's kv) over it. The gains are those of a lossless gearbox (the tuning
            the walk was made with, in N m/rad at the joint): through the gearbox's
            efficiency the back-EMF damps less, and the lag is (efficiency + ratio) / (1 +
            ratio) of this (68 ms at the defaults).
        torque_scale: Fraction of the current limit the servo may use at stiffness 1 [-].
        joint_torque_scales: (joint, fraction) pairs: those joints' servos get that fraction
            of their limit on top (a weak or worn motor; a weight shift that stalls) [-].
        velocity_gain_ratio: The servo's velocity gain kv as a multiple of the joint's
            back-EMF damping with a lossless gearbox [-] (0: the motor's own damping alone).
        torque_limit: The current limit at stiffness 1. "stall": the stall current, the
            joint's stall torque through the gearbox (8.5-13.1 N m x the efficiency at the
            legs, several times what the motors stand for seconds); "rated": the current
            of the effort limit of Aldebaran's URDF (the joint table's effort_limit_nm,
            3.0-3.3 N m at the legs), or the stall current where that is smaller.
        gearbox_efficiency: A joint's torque over its motor's times the ratio [-].
    """

    time_constant_s: float = 0.075
    torque_scale: float = 1.0
    velocity_gain_ratio: float = 2.0
    torque_limit: str = "rated"
    gearbox_efficiency: float = GEARBOX_EFFICIENCY
    joint_torque_scales: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if not self.time_constant_s > 0.0:
            raise ConfigError(f"servo time constant must be > 0 s, got {self.time_constant_s}", field="mujoco.servo.time_constant_s")
        if not 0.0 < self.torque_scale <= 1.0:
            raise ConfigError(f"servo torque scale must be in (0, 1], got {self.torque_scale}", field="mujoco.servo.torque_scale")
        if not 0.0 <= self.velocity_gain_ratio <= 20.0:
            raise ConfigError(f"servo velocity gain ratio must be in [0, 20], got {self.velocity_gain_ratio}", field="mujoco.servo.velocity_gain_ratio")
        if self.torque_limit not in TORQUE_LIMITS:
            raise ConfigError(f"servo torque limit must be one of {', '.join(TORQUE_LIMITS)}, got {self.torque_limit!r}", field="mujoco.servo_torque_limit")
        if not 0.0 < self.gearbox_efficiency <= 1.0:
            raise ConfigError(f"gearbox efficiency must be in (0, 1], got {self.gearbox_efficiency}", field="mujoco.gearbox_efficiency")
        for joint, scale in self.joint_torque_scales:
            if joint not in JOINT_NAMES:
                raise ConfigError(f"servo_joint_torque_scales names no joint: {joint!r} (NAOqi names, e.g. LHipRoll)", field="mujoco.servo_joint_torque_scales")
            if not 0.0 < scale <= 1.0:
                raise ConfigError(f"servo_joint_torque_scales.{joint} must be in (0, 1], got {scale}", field="mujoco.servo_joint_torque_scales")

    def damping_nm_s_rad(self, joint: str) -> float:
        """Back-EMF damping of the motor of ``joint`` at the joint [N m s/rad]."""
        return back_emf_damping_nm_s_rad(joint_motor(joint), self.gearbox_efficiency)

    def gain_nm_rad(self, joint: str) -> float:
        """Position gain kp of the servo of ``joint`` [N m/rad]."""
        return (1.0 + self.velocity_gain_ratio) * joint_motor(joint).back_emf_damping_nm_s_rad / self.time_constant_s

    def velocity_gain_nm_s_rad(self, joint: str) -> float:
        """Velocity gain kv of the servo of ``joint`` [N m s/rad]."""
        return self.velocity_gain_ratio * joint_motor(joint).back_emf_damping_nm_s_rad

    def stall_torque_nm(self, joint: str) -> float:
        """Stall torque of the motor of ``joint`` through its gearbox, the full voltage's [N m]."""
        return line_stall_torque_nm(joint_motor(joint), self.gearbox_efficiency)

    def torque_limit_nm(self, joint: JointParams) -> float:
        """Largest torque of the servo of ``joint`` at stiffness 1, its current limit's [N m]."""
        stall_nm = self.stall_torque_nm(joint.name)
        limit_nm = stall_nm if self.torque_limit == "stall" else min(joint.effort_limit_nm, stall_nm)
        return self.torque_scale * dict(self.joint_torque_scales).get(joint.name, 1.0) * limit_nm


@dataclass(frozen=True)
class MjcfOptions:
    """The physics of the generated model beyond the parameter table.

    Attributes:
        timestep_s: Physics step [s].
        floor_friction: Coulomb friction coefficient of the soles on the floor [-].
        servo: The joint servos.
    """

    timestep_s: float = 0.001
    floor_friction: float = 0.8
    servo: ServoSettings = field(default_factory=ServoSettings)

    def __post_init__(self) -> None:
        if not 0.0 < self.timestep_s <= 0.005:
            raise ConfigError(f"physics timestep must be in (0, 5] ms, got {self.timestep_s} s", field="mujoco.timestep_s")
        if not self.floor_friction > 0.0:
            raise ConfigError(f"floor friction must be > 0, got {self.floor_friction}", field="mujoco.floor_friction")


def _vec(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def sole_box(params: RobotParams, side: str) -> tuple[np.ndarray, np.ndarray]:
    """(centre in the ankle frame, half sizes) of the ``side`` sole's collision box [m]."""
    outline = np.array(params.left_sole_outline_m)
    if side == "right":
        outline = outline * (1.0, -1.0)  # the right sole is the left one's mirror
    low, high = outline.min(axis=0), outline.max(axis=0)
    half = np.array([*(0.5 * (high - low)), 0.5 * SOLE_BOX_THICKNESS_M])
    centre = np.array([*(0.5 * (high + low)), -params.sole_below_ankle_m + half[2]])
    return centre, half


# simple floor-touching shapes of the other links: (link, geom attributes)
_BODY_SHAPES = {
    "torso": 'type="box" pos="-0.01 0 0.03" size="0.04 0.06 0.08"',
    "Head": 'type="sphere" pos="0 0 0.055" size="0.065"',
    "LThigh": 'type="capsule" fromto="0 0 -0.015 0 0 -0.085" size="0.03"',
    "RThigh": 'type="capsule" fromto="0 0 -0.015 0 0 -0.085" size="0.03"',
    "LTibia": 'type="capsule" fromto="0 0 -0.015 0 0 -0.085" size="0.028"',
    "RTibia": 'type="capsule" fromto="0 0 -0.015 0 0 -0.085" size="0.028"',
    "LBicep": 'type="capsule" fromto="0.01 0 0 0.09 0 0" size="0.022"',
    "RBicep": 'type="capsule" fromto="0.01 0 0 0.09 0 0" size="0.022"',
    "LForeArm": 'type="capsule" fromto="0 0 0 0.1 0 0" size="0.02"',
    "RForeArm": 'type="capsule" fromto="0 0 0 0.1 0 0" size="0.02"',
}


def mjcf_from_params(params: RobotParams, options: MjcfOptions | None = None) -> str:
    """The MJCF text of the robot described by ``params``, on a floor.

    The torso starts at the world origin; the user places it (its free joint's qpos).
    """
    options = options or MjcfOptions()
    servo = options.servo
    children: dict[str, list] = {}
    for joint in params.joints:
        children.setdefault(joint.parent_link, []).append(joint)
    links = {link.name: link for link in params.links}
    coupled_left, coupled_right = HIP_COUPLING
    # a stiff floor: 5 ms contact time constant (MuJoCo's 20 ms default sinks a standing NAO
    # by millimetres, which the sole poses of the ground truth would show)
    contact = f'friction="{options.floor_friction:.9g} 0.005 0.0001" solref="0.005 1"'

    def inertial(name: str, indent: str) -> list[str]:
        link = links[name]
        ixx, ixy, ixz, iyy, iyz, izz = link.inertia_kgm2
        return [f'{indent}<inertial pos="{_vec(link.com_m)}" mass="{link.mass_kg:.9g}" fullinertia="{_vec((ixx, iyy, izz, ixy, ixz, iyz))}"/>']

    def geoms(name: str, indent: str) -> list[str]:
        lines = []
        if name in _BODY_SHAPES:
            lines.append(f'{indent}<geom name="{name}_shape" {_BODY_SHAPES[name]} {_ROBOT_BITS} rgba="0.85 0.85 0.9 1"/>')
        for side, (sole, ankle) in SOLE_LINKS.items():
            if name == ankle:
                centre, half = sole_box(params, side)
                lines.append(
                    f'{indent}<geom name="{SOLE_GEOMS[side]}" type="box" pos="{_vec(centre)}" size="{_vec(half)}" '
                    f'{_ROBOT_BITS} {contact} condim="4" rgba="0.3 0.3 0.8 1"/>'
                )
                lines.append(f'{indent}<site name="{sole}" pos="0 0 {-params.sole_below_ankle_m:.9g}" size="0.005"/>')
        return lines

    def body(joint, depth: int) -> list[str]:
        indent = "  " * depth
        motor = joint_motor(joint.name)
        share = 0.5 if joint.name in HIP_COUPLING else 1.0  # one motor for two joints
        # the current limit bounds the sum of the servo and the back-EMF damper
        limit = servo.torque_limit_nm(joint)
        lines = [
            f'{indent}<body name="{joint.child_link}" pos="{_vec(joint.origin_xyz_m)}">',
            f'{indent}  <joint name="{joint.name}" type="hinge" axis="{_vec(joint.axis)}" '
            f'range="{joint.lower_rad:.9g} {joint.upper_rad:.9g}" armature="{share * motor.reflected_inertia_kgm2:.9g}" '
            f'actuatorfrcrange="{-limit:.9g} {limit:.9g}"/>',
        ]
        lines += inertial(joint.child_link, indent + "  ")
        lines += geoms(joint.child_link, indent + "  ")
        for child in children.get(joint.child_link, []):
            lines += body(child, depth + 1)
        lines.append(f"{indent}</body>")
        return lines

    root = params.links[0].name
    lines = [
        f'<mujoco model="nao_h25_{params.version.lower()}">',
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{options.timestep_s:.9g}" integrator="implicitfast" cone="elliptic"/>',
        '  <visual><global offwidth="1280" offheight="720"/></visual>',
        "  <worldbody>",
        '    <light pos="0 0 3" dir="0 0 -1" directional="true"/>',
        f'    <geom name="{FLOOR_GEOM}" type="plane" size="0 0 0.05" {_FLOOR_BITS} {contact} condim="4" rgba="0.6 0.6 0.55 1"/>',
        f'    <body name="{root}">',
        f'      <freejoint name="{root}_free"/>',
    ]
    lines += inertial(root, "      ")
    lines += geoms(root, "      ")
    lines.append(f'      <site name="{TORSO_SITE}" size="0.005"/>')
    for joint in children.get(root, []):
        lines += body(joint, 3)
    lines += [
        "    </body>",
        "  </worldbody>",
        "  <equality>",
        f'    <joint joint1="{coupled_right}" joint2="{coupled_left}" polycoef="0 1 0 0 0" solref="0.002 1"/>',
        "  </equality>",
        "  <actuator>",
    ]
    driven = [joint for joint in params.joints if joint.name != coupled_right]  # RHipYawPitch: LHipYawPitch's motor
    for joint in driven:
        stall = servo.stall_torque_nm(joint.name)
        lines.append(
            f'    <position name="{joint.name}" joint="{joint.name}" kp="{servo.gain_nm_rad(joint.name):.9g}" '
            f'kv="{servo.velocity_gain_nm_s_rad(joint.name):.9g}" '
            f'forcerange="{-stall:.9g} {stall:.9g}" ctrlrange="{joint.lower_rad:.9g} {joint.upper_rad:.9g}"/>'
        )
    # after the servos, in the same order: the back-EMF of each motor, on while its driver is
    for joint in driven:
        lines.append(f'    <damper name="{joint.name}{DAMPER_SUFFIX}" joint="{joint.name}" kv="{servo.damping_nm_s_rad(joint.name):.9g}" ctrlrange="0 1"/>')
    lines += ["  </actuator>", "</mujoco>"]
    return "\n".join(lines) + "\n"
