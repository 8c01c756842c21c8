"""Pieces of the paper's hybrid full-order model (Section II): the reset map.

The model's holonomic constraints are :mod:`nao_lab.model.constraints`; this package builds
the impact on them and depends on the model alone (the controller may use it, never the
other way round).
"""

from __future__ import annotations

import numpy as np

from nao_lab.model.constraints import constraint_jacobian
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.pin import pin


def reset_map(model: NaoModel, q: np.ndarray, v_minus: np.ndarray, new_stance: str) -> tuple[np.ndarray, np.ndarray]:
    """Post-impact velocity of Eq. (9) when the ``new_stance`` sole strikes the floor.

    Solves [[M, J^T], [J, 0]] [v+; dF] = [M v-; 0], with J the 7 x 30 Jacobian of the new
    stance sole (6) and the hip coupling (1): a perfectly plastic impact that stops the
    landing sole and keeps the coupling.

    Returns:
        (v_plus, impulse): the post-impact velocity (pinocchio convention) and the
        impulsive constraint force dF in R^7.
    """
    inertia = pin.crba(model.model, model.data, q)
    inertia = np.triu(inertia) + np.triu(inertia, 1).T  # crba fills the upper triangle only
    pin.computeJointJacobians(model.model, model.data, q)
    pin.updateFramePlacements(model.model, model.data)
    constraint = constraint_jacobian(model, new_stance)
    n, k = model.nv, constraint.shape[0]
    kkt = np.zeros((n + k, n + k))
    kkt[:n, :n] = inertia
    kkt[:n, n:] = -constraint.T
    kkt[n:, :n] = constraint
    rhs = np.concatenate([inertia @ v_minus, np.zeros(k)])
    solution = np.linalg.solve(kkt, rhs)
    return solution[:n], solution[n:]
