"""Inverse kinematics of the outputs: solve h_c(q_d) = h_d with the stance sole held.

The unknowns are the 11 leg degrees of freedom left once the stance sole is fixed at its
(estimated) world pose and the hip yaw-pitch coupling is enforced; the 12 upper-body
outputs are joint angles and are copied directly. The base pose is not an unknown: it
follows exactly from the stance sole pose and the stance leg's joints, so the stance
constraint holds to machine precision at every iterate.

Damped Newton (Levenberg-Marquardt) on pinocchio Jacobians, projected onto the joint
limits after each step, warm-started from the previous solution (from bent knees at the
start: straight knees are singular).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nao_lab.control.outputs import YAW_SW_INDEX, OutputMap
from nao_lab.math.rotations import wrap_angle
from nao_lab.model.joints import LEG_JOINTS, UPPER_JOINTS, joint_index
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.output_names import N_LEG_OUTPUTS

#: Bent-knee posture, the IK's cold start (NAOqi names, radians).
BENT_KNEE_POSTURE_RAD: dict[str, float] = {
    "LHipPitch": -0.45,
    "LKneePitch": 0.9,
    "LAnklePitch": -0.45,
    "RHipPitch": -0.45,
    "RKneePitch": 0.9,
    "RAnklePitch": -0.45,
    "LShoulderPitch": 1.4,
    "RShoulderPitch": 1.4,
    "LShoulderRoll": 0.2,
    "RShoulderRoll": -0.2,
    "LElbowYaw": -1.2,
    "RElbowYaw": 1.2,
    "LElbowRoll": -0.4,
    "RElbowRoll": 0.4,
}


def bent_knee_joints(model: NaoModel) -> np.ndarray:
    """The bent-knee posture as a joint vector in JOINT_NAMES order."""
    joints = model.neutral_joints()
    for name, value in BENT_KNEE_POSTURE_RAD.items():
        joints[joint_index(name)] = value
    return joints


@dataclass(frozen=True)
class IKResult:
    """Outcome of one IK solve.

    Attributes:
        joint_positions_rad: Joint angles in JOINT_NAMES order; within limits, never NaN.
        q: The full configuration (torso pose from the stance sole).
        converged: Whether every output reached the tolerance.
        iterations: Newton iterations spent.
        residual: Largest absolute output error at the returned iterate [m or rad].
    """

    joint_positions_rad: np.ndarray
    q: np.ndarray
    converged: bool
    iterations: int
    residual: float


class StanceIK:
    """IK of h_c with the stance sole fixed and the hip coupling enforced.

    Args:
        model: The robot model (its pinocchio data is used).
        tolerance: Largest absolute output error accepted [m or rad].
        max_iterations: Newton iterations before giving up.
        damping: Levenberg-Marquardt base damping; the damping grows with the squared error.
        limit_margin_rad: Solutions stay this far inside the joint limits [rad].
    """

    def __init__(
        self,
        model: NaoModel,
        tolerance: float = 1e-6,
        max_iterations: int = 30,
        damping: float = 1e-9,
        limit_margin_rad: float = 1e-3,
    ):
        self.model = model
        self.outputs = OutputMap(model)
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.damping = damping
        self._lower = model.lower_rad + limit_margin_rad
        self._upper = model.upper_rad - limit_margin_rad
        self._upper_index = np.array([joint_index(n) for n in UPPER_JOINTS])
        self._coupling = model.hip_coupling_index
        self._leg_selection = {s: self.outputs.reduced_selection(s)[:, :N_LEG_OUTPUTS] for s in ("left", "right")}
        self._stance_hip = {s: joint_index(LEG_JOINTS[s][0]) for s in ("left", "right")}

    def _project(self, joints: np.ndarray, stance: str) -> np.ndarray:
        joints = np.clip(joints, self._lower, self._upper)
        # both hip yaw-pitch joints are one motor: the stance leg's value drives both
        left, right = self._coupling
        joints[left] = joints[right] = joints[self._stance_hip[stance]]
        return joints

    def solve(
        self,
        h_desired: np.ndarray,
        stance: str,
        transform_stance_sole_to_world: np.ndarray,
        initial_joints_rad: np.ndarray,
    ) -> IKResult:
        """Joint angles with h_c = ``h_desired`` and the stance sole at the given pose.

        Args:
            h_desired: Desired outputs h_d in R^23 (OUTPUT_NAMES order).
            stance: Stance side, "left" or "right".
            transform_stance_sole_to_world: 4x4 world pose the stance sole is held at.
            initial_joints_rad: Warm start, JOINT_NAMES order.

        Returns:
            The best iterate; ``converged`` tells whether it met the tolerance. The result is
            always finite and within the joint limits.
        """
        joints = np.array(initial_joints_rad, dtype=float)
        if not np.all(np.isfinite(joints)):
            joints = bent_knee_joints(self.model)
        joints[self._upper_index] = h_desired[N_LEG_OUTPUTS:]
        joints = self._project(joints, stance)
        selection = self._leg_selection[stance]
        best = None
        for iteration in range(self.max_iterations + 1):
            q = self.model.configuration_from_stance(stance, transform_stance_sole_to_world, joints)
            h, jacobian = self.outputs.values_and_jacobian(q, stance)
            error = (h_desired - h)[:N_LEG_OUTPUTS]
            error[YAW_SW_INDEX] = wrap_angle(error[YAW_SW_INDEX])
            residual = float(np.max(np.abs(error)))
            if not np.isfinite(residual):
                break
            if best is None or residual < best.residual:
                best = IKResult(joints.copy(), q, residual <= self.tolerance, iteration, residual)
            if residual <= self.tolerance or iteration == self.max_iterations:
                break
            basis = self.outputs.constrained_basis(q, stance)
            reduced = jacobian[:N_LEG_OUTPUTS] @ basis[:, :N_LEG_OUTPUTS]
            damping = self.damping + float(error @ error)
            step = np.linalg.solve(reduced.T @ reduced + damping * np.eye(N_LEG_OUTPUTS), reduced.T @ error)
            if not np.all(np.isfinite(step)):
                break
            joints = self._project(joints + selection @ step, stance)
        if best is None:  # not even the start was finite: hold the projected start
            q = self.model.configuration_from_stance(stance, transform_stance_sole_to_world, joints)
            return IKResult(joints, q, False, 0, float("inf"))
        return IKResult(best.joint_positions_rad, best.q, best.converged, iteration, best.residual)
