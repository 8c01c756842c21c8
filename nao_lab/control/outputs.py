"""The controlled outputs h_c(q) of the paper's Section III.A and their Jacobians.

h_c in R^23, in this order (:data:`OUTPUT_NAMES`):

=====  ==============  ============================================================
index  name            frame and meaning
=====  ==============  ============================================================
0-2    x_b, y_b, z_b   torso (floating base) position in the world W [m]
3-4    roll_b, pitch_b torso orientation in W (Z-Y-X angles) [rad]
5      x_sw            swing sole x relative to the stance sole, along X_W [m]
6-7    y_sw, z_sw      swing sole y and height in W [m]
8-10   roll_sw ...     swing sole roll, pitch, yaw in W (Z-Y-X) [rad]
11-22  q_upper         head and arm joint angles (UPPER_JOINTS) [rad]
=====  ==============  ============================================================

The lateral and yaw outputs live in the world frame because the path Y_W = 0 and the
heading are tracked globally; the swing foot's forward position is relative to the stance
foot so that a step has the same shape wherever it happens along the path.

The stance sole is held fixed (6 constraints) and RHipYawPitch = LHipYawPitch (1 more), so
of the 30 velocity coordinates 23 remain: the *reduced coordinates* u, ordered as
:meth:`OutputMap.reduced_joint_names`: the stance leg (6, hip yaw-pitch first), the swing leg
without its hip yaw-pitch (5), then the upper body (12).
"""

from __future__ import annotations

import numpy as np

from nao_lab.math.rotations import rpy_from_matrix, rpy_rate_from_angular_velocity
from nao_lab.model.joints import LEG_JOINTS, OTHER_SIDE, UPPER_JOINTS, joint_index
from nao_lab.model.nao_model import SOLE_FRAMES, TORSO_FRAME, NaoModel
from nao_lab.model.output_names import N_OUTPUTS, OUTPUT_NAMES
from nao_lab.model.pin import pin

#: Index of the yaw output, which needs angle wrapping.
YAW_SW_INDEX = OUTPUT_NAMES.index("yaw_sw")


class OutputMap:
    """h_c(q), its Jacobian, and the constrained velocity basis, for one NaoModel.

    Args:
        model: The robot model. The OutputMap uses its pinocchio data.
    """

    def __init__(self, model: NaoModel):
        self.model = model
        self._torso_id = model.frame_id(TORSO_FRAME)
        self._sole_ids = {side: model.frame_id(name) for side, name in SOLE_FRAMES.items()}
        self._upper_v = model.v_index[[joint_index(n) for n in UPPER_JOINTS]]
        self._reduced = {}
        for stance in ("left", "right"):
            swing = OTHER_SIDE[stance]
            names = LEG_JOINTS[stance] + LEG_JOINTS[swing][1:] + UPPER_JOINTS
            # selection: joint velocities (JOINT_NAMES order) = S @ u; the swing hip yaw-pitch
            # copies the stance one (one motor drives both).
            selection = np.zeros((len(model.joint_names), len(names)))
            for column, name in enumerate(names):
                selection[joint_index(name), column] = 1.0
            selection[joint_index(LEG_JOINTS[swing][0]), 0] = 1.0
            self._reduced[stance] = (names, selection)

    def reduced_joint_names(self, stance: str) -> tuple[str, ...]:
        """Names of the 23 reduced coordinates for stance side ``stance``."""
        return self._reduced[stance][0]

    def reduced_selection(self, stance: str) -> np.ndarray:
        """24 x 23 matrix S with joint velocities (JOINT_NAMES order) = S @ u."""
        return self._reduced[stance][1]

    # ------------------------------------------------------------------ values
    def values(self, q: np.ndarray, stance: str) -> np.ndarray:
        """h_c(q) in R^23 for stance side ``stance`` (updates the model's kinematics)."""
        self.model.forward_kinematics(q)
        return self._values_from_data(q, stance)

    def _values_from_data(self, q: np.ndarray, stance: str) -> np.ndarray:
        data = self.model.data
        torso = data.oMf[self._torso_id]
        stance_sole = data.oMf[self._sole_ids[stance]]
        swing_sole = data.oMf[self._sole_ids[OTHER_SIDE[stance]]]
        h = np.empty(N_OUTPUTS)
        h[0:3] = torso.translation
        h[3:5] = rpy_from_matrix(torso.rotation)[:2]
        h[5] = swing_sole.translation[0] - stance_sole.translation[0]
        h[6:8] = swing_sole.translation[1:3]
        h[8:11] = rpy_from_matrix(swing_sole.rotation)
        h[11:] = q[7:][self._upper_v - 6]
        return h

    # ------------------------------------------------------------------ Jacobians
    def values_and_jacobian(self, q: np.ndarray, stance: str) -> tuple[np.ndarray, np.ndarray]:
        """h_c(q) and dh_c/dv (23 x 30) at ``q``, with v in pinocchio's convention."""
        model, data = self.model.model, self.model.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        h = self._values_from_data(q, stance)
        swing = OTHER_SIDE[stance]
        j_torso = pin.getFrameJacobian(model, data, self._torso_id, pin.LOCAL_WORLD_ALIGNED)
        j_swing = pin.getFrameJacobian(model, data, self._sole_ids[swing], pin.LOCAL_WORLD_ALIGNED)
        j_stance = pin.getFrameJacobian(model, data, self._sole_ids[stance], pin.LOCAL_WORLD_ALIGNED)
        jac = np.zeros((N_OUTPUTS, model.nv))
        jac[0:3] = j_torso[0:3]
        # E(rpy) depends on the torso's yaw too, which is no output: use the actual one.
        torso_rpy = rpy_from_matrix(data.oMf[self._torso_id].rotation)
        jac[3:5] = (rpy_rate_from_angular_velocity(torso_rpy) @ j_torso[3:6])[:2]
        jac[5] = j_swing[0] - j_stance[0]
        jac[6:8] = j_swing[1:3]
        jac[8:11] = rpy_rate_from_angular_velocity(h[8:11]) @ j_swing[3:6]
        jac[np.arange(11, N_OUTPUTS), self._upper_v] = 1.0
        return h, jac

    def constrained_basis(self, q: np.ndarray, stance: str) -> np.ndarray:
        """30 x 23 matrix N with v = N @ u spanning the velocities that keep the constraints.

        N spans the null space of :func:`nao_lab.model.constraints.constraint_jacobian`.

        The base twist follows from the stance sole staying still; the joint velocities
        from the reduced coordinates u. Requires the model's kinematics at ``q``.
        """
        model, data = self.model.model, self.model.data
        j_stance = pin.getFrameJacobian(model, data, self._sole_ids[stance], pin.LOCAL)
        selection = self.reduced_selection(stance)
        joint_velocity_columns = np.zeros((model.nv - 6, selection.shape[1]))
        joint_velocity_columns[self.model.v_index - 6] = selection
        basis = np.empty((model.nv, selection.shape[1]))
        basis[6:] = joint_velocity_columns
        basis[:6] = -np.linalg.solve(j_stance[:, :6], j_stance[:, 6:] @ joint_velocity_columns)
        return basis
