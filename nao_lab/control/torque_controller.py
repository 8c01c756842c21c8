"""The paper's time-dependent input-output linearising torque controller (Eq. 15).

Outputs (Eqs. 12, 14): y = h(t, q) = h_c(q) - h_d(t, θ(q)), h_d = [x_d(t); f(s)] (Eq. 10),
θ = x_b - x_st, s = (θ - θ_start) / (θ_end - θ_start), x_st the stance foothold (constant
during a step). Every partial derivative is kept:

- ∂h/∂q = ∂h_c/∂q - [0; f'(s) / L] ∂x_b/∂q (h_d depends on q through θ), L = θ_end - θ_start;
- ∂h/∂t = [-x_d'(t); 0], ∂²h/∂t² = [-x_d''(t); 0] (the cross term ∂²h/∂t∂q is zero: x_d
  and f(θ) separate);
- ∂/∂q(∂h/∂q q') q' = J_c' q' - [0; f'/L (J_c' q')_x_b + f''/L² θ'²], with J_c' q' the
  velocity-product part of h_c'' (pinocchio's frame accelerations at q'' = 0).

Then u = (∂h/∂q M^-1 B̄)^-1 [∂h/∂q M^-1 c̄ + v - ∂²h/∂t² - ∂/∂q(∂h/∂q q') q'] with
v = -Kp y - Kd y', which makes y'' = v: each output error obeys y'' + Kd y' + Kp y = 0.

The Bezier polynomial is evaluated unclamped, so that h_d stays smooth when θ overshoots
[θ_start, θ_end] slightly after an impact that comes off the orbit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_lab.control.outputs import YAW_SW_INDEX, OutputMap
from nao_lab.errors import ConfigError
from nao_lab.gait.bezier import bernstein_basis, bezier_derivative_coefficients
from nao_lab.gait.gait import Gait
from nao_lab.gait.trajectory import XdProfile
from nao_lab.math.rotations import rpy_from_matrix, rpy_rate_from_angular_velocity
from nao_lab.model.joints import OTHER_SIDE
from nao_lab.model.nao_model import SOLE_FRAMES, TORSO_FRAME, NaoModel
from nao_lab.model.output_names import N_OUTPUTS
from nao_lab.model.pin import pin
from nao_lab.sim.full_order import FullOrderModel

#: The paper's gains (Section IV.B): Kp = 484 I, Kd = 44 I (both poles at -22 1/s).
PAPER_KP = 484.0
PAPER_KD = 44.0


@dataclass(frozen=True)
class Gains:
    """Kp = kp I and Kd = kd I of v = -Kp y - Kd y'.

    Raises:
        ConfigError: A gain is not a positive finite number (the paper requires positive
            definite gains).
    """

    kp: float = PAPER_KP
    kd: float = PAPER_KD

    def __post_init__(self) -> None:
        for name, value in (("kp", self.kp), ("kd", self.kd)):
            if not np.isfinite(value) or value <= 0.0:
                raise ConfigError(f"must be a positive number (Kp and Kd are positive definite), got {value!r}", field=name)


@dataclass(frozen=True)
class TrackingError:
    """The output error and what it was computed from.

    Attributes:
        y: h_c - h_d in R^23 (yaw wrapped) [m or rad].
        y_dot: dy/dt in R^23 [m/s or rad/s].
        h_actual: h_c(q).
        h_desired: h_d(t, θ).
        theta_m: θ = x_b - x_st [m].
        s: Phase (unclamped).
    """

    y: np.ndarray
    y_dot: np.ndarray
    h_actual: np.ndarray
    h_desired: np.ndarray
    theta_m: float
    s: float

    @property
    def state(self) -> np.ndarray:
        """x = [y; y'] in R^46 (Eq. 16)."""
        return np.concatenate([self.y, self.y_dot])


def _rpy_rate_matrix_derivative(rpy: np.ndarray, rpy_rate: np.ndarray) -> np.ndarray:
    """d/dt of E^-1(rpy) (:func:`rpy_rate_from_angular_velocity`) along ``rpy_rate``."""
    _, pitch, yaw = rpy
    _, pitch_rate, yaw_rate = rpy_rate
    cp, sp, cy, sy = math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    by_pitch = np.array([[cy * sp, sy * sp, 0.0], [0.0, 0.0, 0.0], [cy, sy, 0.0]]) / (cp * cp)
    by_yaw = np.array([[-sy / cp, cy / cp, 0.0], [-cy, -sy, 0.0], [-sy * sp / cp, cy * sp / cp, 0.0]])
    return pitch_rate * by_pitch + yaw_rate * by_yaw


def _rpy_acceleration_bias(rotation: np.ndarray, omega: np.ndarray, omega_bias_dot: np.ndarray) -> np.ndarray:
    """Velocity-product part of rpy'' for a frame with world angular velocity ``omega`` and
    angular acceleration bias ``omega_bias_dot``: rpy'' = E^-1 ω' + (dE^-1/dt) ω."""
    rpy = rpy_from_matrix(rotation)
    e_inverse = rpy_rate_from_angular_velocity(rpy)
    return e_inverse @ omega_bias_dot + _rpy_rate_matrix_derivative(rpy, e_inverse @ omega) @ omega


class TorqueController:
    """Eq. (15) on the full-order model.

    Args:
        model: The controller's robot model (its pinocchio data is used).
        gait: The gait (f(s), θ_start, θ_end).
        xd: The desired trajectory x_d(t).
        gains: Kp and Kd.
    """

    def __init__(self, model: NaoModel, gait: Gait, xd: XdProfile, gains: Gains | None = None):
        self.model = model
        self.gait = gait
        self.xd = xd
        self.gains = gains or Gains()
        self.full = FullOrderModel(model)
        self.outputs = OutputMap(model)
        self._torso_id = model.frame_id(TORSO_FRAME)
        self._sole_ids = {side: model.frame_id(name) for side, name in SOLE_FRAMES.items()}
        self._zero_v = np.zeros(model.nv)
        # f, df/ds, d2f/ds2 coefficients per stance, mirrored once
        self._coefficients = {}
        for side in ("left", "right"):
            c0 = gait.coefficients_for(side)
            c1 = bezier_derivative_coefficients(c0)
            self._coefficients[side] = (c0, c1, bezier_derivative_coefficients(c1))
        #: The last TrackingError computed by :meth:`torques`.
        self.last_error: TrackingError | None = None

    # ------------------------------------------------------------------ outputs
    def _output_terms(
        self, t_s: float, q: np.ndarray, v: np.ndarray, stance: str, stance_x_m: float
    ) -> tuple[TrackingError, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(error, ∂h/∂q, ∂²h/∂t², ∂/∂q(∂h/∂q q') q', h_c Jacobian).

        Leaves the model's data as FullOrderModel.compute_kinematics does at (q, v)."""
        model, data = self.model.model, self.model.data
        pin.forwardKinematics(model, data, q, v, self._zero_v)
        pin.updateFramePlacements(model, data)
        # velocity-product accelerations of the frames h_c reads (q'' = 0)
        lwa = pin.LOCAL_WORLD_ALIGNED
        swing = OTHER_SIDE[stance]
        torso_acc = pin.getFrameClassicalAcceleration(model, data, self._torso_id, lwa)
        swing_acc = pin.getFrameClassicalAcceleration(model, data, self._sole_ids[swing], lwa)
        stance_acc = pin.getFrameClassicalAcceleration(model, data, self._sole_ids[stance], lwa)
        # pinocchio's .angular is a view without an owner: the Motion it reads must outlive it
        torso_velocity = pin.getFrameVelocity(model, data, self._torso_id, lwa)
        swing_velocity = pin.getFrameVelocity(model, data, self._sole_ids[swing], lwa)
        torso_omega, swing_omega = torso_velocity.angular.copy(), swing_velocity.angular.copy()
        h_c, jacobian = self.outputs.values_and_jacobian(q, stance)

        bias = np.zeros(N_OUTPUTS)  # J_c' q'
        bias[0:3] = torso_acc.linear
        bias[3:5] = _rpy_acceleration_bias(data.oMf[self._torso_id].rotation, torso_omega, torso_acc.angular)[:2]
        bias[5] = swing_acc.linear[0] - stance_acc.linear[0]
        bias[6:8] = swing_acc.linear[1:3]
        bias[8:11] = _rpy_acceleration_bias(data.oMf[self._sole_ids[swing]].rotation, swing_omega, swing_acc.angular)

        gait, length = self.gait, self.gait.step_length_m
        theta = h_c[0] - stance_x_m
        s = (theta - gait.theta_start_m) / length
        f, df_ds, d2f_ds2 = (c @ bernstein_basis(c.shape[1] - 1, s) for c in self._coefficients[stance])
        h_d = np.concatenate([[self.xd.position(t_s)], f])
        h_rate = jacobian @ v
        theta_rate = h_rate[0]
        dh_dtheta = np.concatenate([[0.0], df_ds / length])
        dh_dq = jacobian - np.outer(dh_dtheta, jacobian[0])
        y = h_c - h_d
        y[YAW_SW_INDEX] = (y[YAW_SW_INDEX] + np.pi) % (2 * np.pi) - np.pi
        y_dot = h_rate - np.concatenate([[self.xd.velocity(t_s)], df_ds * theta_rate / length])
        d2h_dt2 = np.zeros(N_OUTPUTS)
        d2h_dt2[0] = -self.xd.acceleration(t_s)
        drift = bias - np.concatenate([[0.0], df_ds / length * bias[0] + d2f_ds2 * theta_rate**2 / length**2])
        error = TrackingError(y, y_dot, h_c, h_d, float(theta), float(s))
        return error, dh_dq, d2h_dt2, drift, jacobian

    def tracking_error(self, t_s: float, q: np.ndarray, v: np.ndarray, stance: str, stance_x_m: float) -> TrackingError:
        """x = (y, y') at (t, q, q') for a step on ``stance`` from ``stance_x_m``."""
        return self._output_terms(t_s, q, v, stance, stance_x_m)[0]

    def output_jacobian(self, t_s: float, q: np.ndarray, stance: str, stance_x_m: float) -> np.ndarray:
        """∂h/∂q (23 x 30) at (t, q): h_c's Jacobian less h_d's dependence on q through θ."""
        return self._output_terms(t_s, q, np.zeros(self.model.nv), stance, stance_x_m)[1]

    def orbit_velocity(self, t_s: float, q: np.ndarray, stance: str, stance_x_m: float) -> np.ndarray:
        """The velocity at ``q`` that keeps the constraints and makes y' = 0 at time t.

        Solves (∂h/∂q N) w = -∂h/∂t for the reduced velocities w, v = N w, with N the
        constrained basis of :meth:`OutputMap.constrained_basis`.
        """
        dh_dq = self.output_jacobian(t_s, q, stance, stance_x_m)
        basis = self.outputs.constrained_basis(q, stance)
        rhs = np.zeros(N_OUTPUTS)
        rhs[0] = self.xd.velocity(t_s)
        return basis @ np.linalg.solve(dh_dq @ basis, rhs)

    # ------------------------------------------------------------------ control law
    def torques(self, t_s: float, q: np.ndarray, v: np.ndarray, stance: str, stance_x_m: float) -> np.ndarray:
        """u of Eq. (15) [N m], MOTOR_NAMES order."""
        error, dh_dq, d2h_dt2, drift, _ = self._output_terms(t_s, q, v, stance, stance_x_m)
        self.last_error = error
        dynamics = self.full.dynamics(q, v, stance, kinematics_done=True)
        command = -self.gains.kp * error.y - self.gains.kd * error.y_dot
        dh_dq_minv = dh_dq @ dynamics.inertia_inverse
        decoupling = dh_dq_minv @ dynamics.actuation_bar
        return np.linalg.solve(decoupling, dh_dq_minv @ dynamics.bias_bar + command - d2h_dt2 - drift)

    __call__ = torques
