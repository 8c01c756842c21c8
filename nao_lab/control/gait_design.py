"""Design of a periodic walking gait: the Bezier coefficients of f(s).

A small parametric family of steps that satisfies the paper's constraints by construction
where it can, and by optimisation where it must:

- impact invariance (Eq. 13) by construction: the swing sole lands and lifts with zero
  velocity, so the impact needs no impulse, and the base outputs are symmetric about
  mid-step, so their rates match the mirrored next step;
- the ZMP inside the stance sole by optimisation: the lateral sway of the base y_b(s) and
  the base's forward offset are tuned to maximise the smallest ZMP margin found by full
  inverse dynamics (:func:`nao_lab.control.feasibility.check_gait`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from nao_lab.control.feasibility import GaitCheckReport, check_gait
from nao_lab.gait.bezier import bernstein_basis
from nao_lab.gait.gait import Gait
from nao_lab.model.joints import UPPER_JOINTS
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.output_names import F_NAMES

#: Upper-body posture held during the walk: arms down and slightly out [rad].
ARMS_DOWN_RAD = {
    "HeadYaw": 0.0,
    "HeadPitch": 0.0,
    "LShoulderPitch": 1.45,
    "LShoulderRoll": 0.15,
    "LElbowYaw": -1.2,
    "LElbowRoll": -0.45,
    "LWristYaw": 0.0,
    "RShoulderPitch": 1.45,
    "RShoulderRoll": -0.15,
    "RElbowYaw": 1.2,
    "RElbowRoll": 0.45,
    "RWristYaw": 0.0,
}


@dataclass(frozen=True)
class GaitDesign:
    """Parameters of the step family (a left-stance step; right steps mirror it).

    Attributes:
        step_length_m: Distance between successive footholds along X_W [m].
        foot_y_m: Lateral foothold distance from the path [m] (left +, right -).
        base_height_m: Torso height above the floor [m] (bent knees).
        clearance_m: Swing sole height at mid-step [m].
        base_offset_m: Base x ahead of the stance foot at mid-step [m].
        sway_m: Bezier coefficients a_1..a_3 of y_b(s); a_0 = a_6 = 0 and a_k = a_{6-k}.
    """

    step_length_m: float = 0.03
    foot_y_m: float = 0.05
    base_height_m: float = 0.31
    clearance_m: float = 0.02
    base_offset_m: float = 0.0
    sway_m: tuple[float, float, float] = (0.0314, 0.0337, 0.0382)


def lipm_sway(zmp_y_m: float, com_height_m: float, step_duration_s: float, torso_gain: float = 1.2) -> tuple[float, float, float]:
    """Sway coefficients a_1..a_3 from the linear inverted pendulum, as a starting point.

    With the ZMP held at ``zmp_y_m`` (inside the stance sole) the pendulum's periodic
    lateral motion is y(t) = c - A cosh(w (t - T/2)), w = sqrt(g / z_c), passing y = 0 at
    each impact. The torso must sway ``torso_gain`` times more than the CoM, since the
    stance leg stays put. The symmetric Bezier with a_0 = a_6 = 0 is fitted by least
    squares.
    """
    omega = np.sqrt(9.81 / com_height_m)
    k = omega * step_duration_s
    s = np.linspace(0.0, 1.0, 101)
    target = torso_gain * zmp_y_m * (1.0 - np.cosh(k * (s - 0.5)) / np.cosh(0.5 * k))
    basis = np.array([bernstein_basis(6, si) for si in s])
    columns = np.stack([basis[:, 1] + basis[:, 5], basis[:, 2] + basis[:, 4], basis[:, 3]], axis=1)
    coefficients, *_ = np.linalg.lstsq(columns, target, rcond=None)
    return tuple(float(c) for c in coefficients)


def gait_from_design(design: GaitDesign, name: str = "default") -> Gait:
    """The M = 6 gait of ``design``."""
    order = 6
    coefficients = np.zeros((len(F_NAMES), order + 1))
    row = {n: i for i, n in enumerate(F_NAMES)}
    a1, a2, a3 = design.sway_m
    coefficients[row["y_b"]] = [0.0, a1, a2, a3, a2, a1, 0.0]
    coefficients[row["z_b"]] = design.base_height_m
    length = design.step_length_m
    # zero velocity and acceleration at lift-off and touchdown: no impact impulse
    coefficients[row["x_sw"]] = np.array([-1, -1, -1, 0, 1, 1, 1]) * length
    coefficients[row["y_sw"]] = -design.foot_y_m
    # zero height and vertical speed at both ends; 50/64 of a sets the mid-step height
    lift = design.clearance_m * 64.0 / 50.0
    coefficients[row["z_sw"]] = [0.0, 0.0, lift, lift, lift, 0.0, 0.0]
    for joint in UPPER_JOINTS:
        coefficients[row["q_" + joint]] = ARMS_DOWN_RAD[joint]
    return Gait(
        name=name,
        stance="left",
        coefficients=coefficients,
        theta_start_m=design.base_offset_m - 0.5 * length,
        theta_end_m=design.base_offset_m + 0.5 * length,
    )


def optimise_design(model: NaoModel, design: GaitDesign, speed_m_s: float = 0.04, samples: int = 40) -> tuple[GaitDesign, GaitCheckReport]:
    """Tune the sway and the base offset of ``design`` for the largest ZMP margin."""

    def unpack(x: np.ndarray) -> GaitDesign:
        return GaitDesign(
            step_length_m=design.step_length_m,
            foot_y_m=design.foot_y_m,
            base_height_m=design.base_height_m,
            clearance_m=design.clearance_m,
            base_offset_m=float(x[0]),
            sway_m=(float(x[1]), float(x[2]), float(x[3])),
        )

    def cost(x: np.ndarray) -> float:
        report = check_gait(model, gait_from_design(unpack(x)), speed_m_s, samples=samples)
        # maximise the ZMP margin among gaits that pass every other check
        others = [f for f in report.failures if not f.startswith("ZMP")]
        return -report.zmp_margin_m + 1.0 * len(others)

    x0 = np.array([design.base_offset_m, *design.sway_m])
    result = minimize(cost, x0, method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 1e-5, "maxiter": 200})
    best = unpack(result.x)
    return best, check_gait(model, gait_from_design(best), speed_m_s)
