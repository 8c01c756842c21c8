"""The holonomic constraints of the paper's hybrid model (Section II, Eq. (2)-(3)).

While one foot stands, its sole is fixed to the floor (6 constraints) and one motor drives
both hip yaw-pitch joints, RHipYawPitch = LHipYawPitch (1 more): F in R^7. The controller
(the constrained velocity basis) and the impact model (the reset map of ``nao_lab.sim``)
both build on this Jacobian, so it lives with the model, below both.
"""

from __future__ import annotations

import numpy as np

from nao_lab.model.nao_model import SOLE_FRAMES, NaoModel
from nao_lab.model.pin import pin

#: Rows of the constraint Jacobian: 6 for the stance sole, 1 for the hip coupling.
N_CONSTRAINTS = 7


def constraint_jacobian(model: NaoModel, stance: str) -> np.ndarray:
    """7 x nv Jacobian J of the constraints: stance sole fixed (6, LOCAL) + hip coupling (1).

    Requires the model's joint Jacobians and frame placements at the configuration of
    interest (``pin.computeJointJacobians`` and ``pin.updateFramePlacements``, as after
    ``OutputMap.values_and_jacobian``).

    Args:
        model: The robot model; its pinocchio data must hold the kinematics at q.
        stance: "left" or "right": the foot on the floor.
    """
    jacobian = np.zeros((N_CONSTRAINTS, model.nv))
    jacobian[:6] = pin.getFrameJacobian(model.model, model.data, model.frame_id(SOLE_FRAMES[stance]), pin.LOCAL)
    left, right = model.hip_coupling_index
    jacobian[6, model.v_index[left]] = 1.0
    jacobian[6, model.v_index[right]] = -1.0
    return jacobian
