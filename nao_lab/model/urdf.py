"""URDF generation from the parameter table.

We write our own model file from :mod:`nao_lab.model.params` rather than ship anyone's URDF:
one source of truth for kinematics and inertia, and the MJCF of the physics backend is
generated from the same table.
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

from nao_lab.model.params import RobotParams

#: Sole frames, as fixed child links of the ankle links.
SOLE_LINKS = {"left": ("l_sole", "l_ankle"), "right": ("r_sole", "r_ankle")}


def _vec(values: tuple[float, ...]) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def urdf_from_params(params: RobotParams) -> str:
    """The URDF text of the robot described by ``params``.

    The tree is rooted at the torso link, which a user attaches to a free-flyer joint. The
    hands are fixed (their mass is part of the wrist links), leaving the paper's 24 joints.
    Both soles appear as massless fixed links ``l_sole`` and ``r_sole``.
    """
    lines = ['<?xml version="1.0"?>', f"<robot name={quoteattr('nao_h25_' + params.version.lower())}>"]
    for link in params.links:
        ixx, ixy, ixz, iyy, iyz, izz = link.inertia_kgm2
        lines += [
            f"  <link name={quoteattr(link.name)}>",
            "    <inertial>",
            f'      <origin xyz="{_vec(link.com_m)}" rpy="0 0 0"/>',
            f'      <mass value="{link.mass_kg:.9g}"/>',
            f'      <inertia ixx="{ixx:.9g}" ixy="{ixy:.9g}" ixz="{ixz:.9g}" iyy="{iyy:.9g}" iyz="{iyz:.9g}" izz="{izz:.9g}"/>',
            "    </inertial>",
            "  </link>",
        ]
    for joint in params.joints:
        lines += [
            f'  <joint name={quoteattr(joint.name)} type="revolute">',
            f"    <parent link={quoteattr(joint.parent_link)}/>",
            f"    <child link={quoteattr(joint.child_link)}/>",
            f'    <origin xyz="{_vec(joint.origin_xyz_m)}" rpy="0 0 0"/>',
            f'    <axis xyz="{_vec(joint.axis)}"/>',
            f'    <limit lower="{joint.lower_rad:.9g}" upper="{joint.upper_rad:.9g}" '
            f'velocity="{joint.velocity_limit_rad_s:.9g}" effort="{joint.effort_limit_nm:.9g}"/>',
            "  </joint>",
        ]
    for sole, ankle in SOLE_LINKS.values():
        lines += [
            f"  <link name={quoteattr(sole)}/>",
            f'  <joint name={quoteattr(sole + "_fixed")} type="fixed">',
            f"    <parent link={quoteattr(ankle)}/>",
            f"    <child link={quoteattr(sole)}/>",
            f'    <origin xyz="0 0 {-params.sole_below_ankle_m:.9g}" rpy="0 0 0"/>',
            "  </joint>",
        ]
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
