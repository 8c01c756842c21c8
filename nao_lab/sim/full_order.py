"""The paper's full-order hybrid model of NAO walking (Section II, Eqs. 2-9).

Continuous phase (Eqs. 2-7): M(q) q'' + c(q, q') = B u + J^T F with the 7 holonomic
constraints of :func:`nao_lab.model.constraints.constraint_jacobian` (the stance sole fixed,
6, and the hip coupling LHipYawPitch = RHipYawPitch, 1: F in R^7), eliminated into
M q'' + c̄ = B̄ u. The m = 23 actuators are the NAOqi motors: every joint but RHipYawPitch,
which NAO's single hip yaw-pitch motor (named LHipYawPitch by NAOqi) drives through the
mechanical coupling whose internal force is F's seventh component.

Switching surface (Eq. 8): the swing sole reaches the floor, z_sw(q) = 0, moving down. The
gaits of this project touch down tangentially at s = 1 (z_sw's last two Bezier coefficients
are zero), where z_sw has a double root: a grazing contact that no sign change reveals. So
a landing is located as the first of (a) z_sw(q) crossing zero downwards once the step is
past ``EARLY_LANDING_MIN_PHASE`` (Eq. 8 proper: a gait or a state that strikes early) and
(b) the phase reaching s = 1, θ(q) = θ_end, where a gait that lands tangentially has its
swing sole on the floor (the simulation reports the sole's height there). A strike (a)
counts once the sole is ``STRIKE_DEPTH_M`` below the floor: near a grazing touchdown the
height's sign is decided by integration noise, and a strike that noise triggers just before
s = 1 would apply a spurious impact.

Reset map (Eq. 9): :meth:`FullOrderModel.impact`, the solution of
:func:`nao_lab.sim.hybrid.reset_map`'s KKT system written as the velocity change.

Rounding: the walk's output error decays to the float64 floor within two steps, so the
computations here are arranged for their rounding to stay relative to small quantities: the
constrained acceleration is refined once on its constraint residual, and the impact computes
the (small) velocity change rather than the whole post-impact velocity.

Velocities follow pinocchio's convention (the free-flyer's twist in the torso frame).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from nao_lab.gait.gait import Gait
from nao_lab.model.constraints import N_CONSTRAINTS, constraint_jacobian
from nao_lab.model.joints import HIP_COUPLING, JOINT_NAMES, OTHER_SIDE, joint_index
from nao_lab.model.nao_model import SOLE_FRAMES, TORSO_FRAME, NaoModel
from nao_lab.model.pin import pin

#: The m = 23 motors, in JOINT_NAMES order: one motor drives both hip yaw-pitch joints.
MOTOR_NAMES: tuple[str, ...] = tuple(name for name in JOINT_NAMES if name != HIP_COUPLING[1])
#: Number of actuators (the paper's m).
N_MOTORS = len(MOTOR_NAMES)
#: An early landing (z_sw crossing zero downwards) counts only from this phase s on: at
#: lift-off the swing sole leaves the floor with zero height.
EARLY_LANDING_MIN_PHASE = 0.5
#: Penetration of the swing sole that counts as a strike before s = 1 [m].
STRIKE_DEPTH_M = 1e-9
#: A length that bounds the terms the switching-surface functions are sums of: x_b, x_st,
#: θ_end and the link offsets along NAO's 0.57 m chain down to a sole [m].
_EVENT_LENGTH_SCALE_M = 1.0


def actuation_matrix(model: NaoModel) -> np.ndarray:
    """The constant B in R^(30 x 23) of Eq. (2): motor torques to generalised forces."""
    matrix = np.zeros((model.nv, N_MOTORS))
    for column, name in enumerate(MOTOR_NAMES):
        matrix[model.v_index[joint_index(name)], column] = 1.0
    return matrix


def _symmetric_from_upper(matrix: np.ndarray) -> np.ndarray:
    return np.triu(matrix) + np.triu(matrix, 1).T


def _fills_full_matrices(model: NaoModel) -> bool:
    """Whether this pinocchio's crba and computeMinverse return both triangles (pinocchio 4
    does; older versions fill the upper one only)."""
    data = model.model.createData()
    q = pin.neutral(model.model)
    q[model.q_index] = 0.3
    inertia = pin.crba(model.model, data, q)
    inertia_inverse = pin.computeMinverse(model.model, data, q)
    return bool(np.allclose(inertia, inertia.T) and np.allclose(inertia_inverse, inertia_inverse.T))


class ConstrainedDynamics:
    """The terms of Eqs. (2)-(7) at one state.

    Attributes:
        inertia: M(q), 30 x 30 (symmetric).
        inertia_inverse: M^-1.
        bias: c(q, q'): Coriolis, centrifugal and gravity, R^30.
        constraint_jacobian: J, 7 x 30 (stance sole in its LOCAL frame, then the coupling).
        constraint_drift: J' q', R^7 (plus the stabilisation term, when one was asked for).
        actuation: B, 30 x 23.
    """

    def __init__(
        self,
        inertia: np.ndarray,
        inertia_inverse: np.ndarray,
        bias: np.ndarray,
        jacobian: np.ndarray,
        drift: np.ndarray,
        actuation: np.ndarray,
        motor_v_index: np.ndarray,
    ):
        self.inertia = inertia
        self.inertia_inverse = inertia_inverse
        self.bias = bias
        self.constraint_jacobian = jacobian
        self.constraint_drift = drift
        self.actuation = actuation
        self._motor_v_index = motor_v_index
        self._jm = jacobian @ inertia_inverse  # J M^-1
        self._delassus_inverse = np.linalg.inv(self._jm @ jacobian.T)  # (J M^-1 J^T)^-1

    @cached_property
    def bias_bar(self) -> np.ndarray:
        """c̄ of Eq. (7)."""
        return self.bias - self.constraint_jacobian.T @ (self._delassus_inverse @ (self._jm @ self.bias - self.constraint_drift))

    @cached_property
    def actuation_bar(self) -> np.ndarray:
        """B̄ of Eq. (7)."""
        # B selects the motors' velocity coordinates: J M^-1 B is a column selection
        return self.actuation - self.constraint_jacobian.T @ (self._delassus_inverse @ self._jm[:, self._motor_v_index])

    def generalised_torque(self, torques_nm: np.ndarray) -> np.ndarray:
        """B u in R^30."""
        out = np.zeros(self.inertia.shape[0])
        out[self._motor_v_index] = torques_nm
        return out

    def constraint_force(self, torques_nm: np.ndarray) -> np.ndarray:
        """F of Eq. (6): the stance sole's wrench (LOCAL: force [N], moment [N m]) and the
        hip coupling's internal torque [N m]."""
        return self._delassus_inverse @ (self._jm @ (self.bias - self.generalised_torque(torques_nm)) - self.constraint_drift)

    def acceleration(self, torques_nm: np.ndarray) -> np.ndarray:
        """q'' = M^-1 (B u + J^T F - c), equal to M^-1 (B̄ u - c̄) of Eq. (4).

        The sum B u + J^T F - c cancels forces of tens of newtons (the torso's weight) down to
        what accelerates light links (1/M up to 3e4), so J q'' + J' q' = 0 holds to ~1e-12
        only, and the Baumgarte term turns that into a stance-sole twist of ~3e-13 that the
        next impact hands to the new swing foot as output error. One refinement step, the
        M-orthogonal projection of the residual, makes Eq. (3) hold to rounding of J q''.
        """
        force = self.constraint_force(torques_nm)
        accel = self.inertia_inverse @ (self.generalised_torque(torques_nm) + self.constraint_jacobian.T @ force - self.bias)
        residual = self.constraint_jacobian @ accel + self.constraint_drift
        return accel - self._jm.T @ (self._delassus_inverse @ residual)

    def impact(self, v_minus: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (9) with these constraints as the new stance: (v+, dF).

        [[M, -J^T], [J, 0]] [v+; dF] = [M v-; 0] gives dF = -(J M^-1 J^T)^-1 J v- and
        v+ = v- + M^-1 J^T dF. Solved for the change, the rounding is relative to the
        impulse; the KKT solve's is relative to M v- (~1e-13 in v+ for NAO, up to 5e-13 in
        the output error), which for a gait whose swing sole lands at rest (dF ~ 1e-14)
        would be the largest part of the post-impact error.
        """
        impulse = -self._delassus_inverse @ (self.constraint_jacobian @ v_minus)
        return v_minus + self._jm.T @ impulse, impulse


class FullOrderModel:
    """M, c, J, J'q', c̄, B̄ of the paper's continuous phase, on one NaoModel.

    Args:
        model: The robot model (its pinocchio data is used: one FullOrderModel per user).
    """

    def __init__(self, model: NaoModel):
        self.model = model
        self.actuation = actuation_matrix(model)
        self._motor_v_index = model.v_index[[joint_index(name) for name in MOTOR_NAMES]]
        self._sole_ids = {side: model.frame_id(name) for side, name in SOLE_FRAMES.items()}
        self._torso_id = model.frame_id(TORSO_FRAME)
        self._hip_v = model.v_index[list(model.hip_coupling_index)]
        self._hip_q = model.q_index[list(model.hip_coupling_index)]
        self._zero_v = np.zeros(model.nv)
        self._full_matrices = _fills_full_matrices(model)

    def compute_kinematics(self, q: np.ndarray, v: np.ndarray) -> None:
        """Placements, joint Jacobians and the velocity-product accelerations (q'' = 0) at (q, v)."""
        model, data = self.model.model, self.model.data
        pin.forwardKinematics(model, data, q, v, self._zero_v)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)

    def dynamics(
        self,
        q: np.ndarray,
        v: np.ndarray,
        stance: str,
        anchor: pin.SE3 | None = None,
        baumgarte_rate_hz: float = 0.0,
        kinematics_done: bool = False,
    ) -> ConstrainedDynamics:
        """The constrained dynamics at (q, v) with ``stance`` on the floor.

        Args:
            q, v: The state.
            stance: "left" or "right".
            anchor: Where the stance sole is held (its pose at the landing); with
                ``baumgarte_rate_hz`` > 0 the drift away from it is corrected.
            baumgarte_rate_hz: α of the Baumgarte stabilisation J q'' + J' q' = -2 α J q' - α^2 e
                (a critically damped return to the constraint); 0 gives the paper's Eq. (3).
            kinematics_done: :meth:`compute_kinematics` was already called at (q, v).
        """
        model, data = self.model.model, self.model.data
        if not kinematics_done:
            self.compute_kinematics(q, v)
        jacobian = constraint_jacobian(self.model, stance)
        sole_id = self._sole_ids[stance]
        # d/dt of the LOCAL sole twist is its spatial acceleration (q'' = 0 part); on the
        # constraint (twist zero) it equals the classical one. Read before rnea overwrites
        # the data's accelerations.
        drift = np.zeros(N_CONSTRAINTS)
        sole_acceleration = pin.getFrameAcceleration(model, data, sole_id, pin.LOCAL)  # .vector views it: keep it alive
        drift[:6] = sole_acceleration.vector
        inertia = pin.crba(model, data, q).copy()
        inertia_inverse = pin.computeMinverse(model, data, q).copy()
        if not self._full_matrices:
            inertia = _symmetric_from_upper(inertia)
            inertia_inverse = _symmetric_from_upper(inertia_inverse)
        bias = pin.nonLinearEffects(model, data, q, v)
        if baumgarte_rate_hz > 0.0:
            error = np.zeros(N_CONSTRAINTS)
            if anchor is not None:
                anchor_error = pin.log6(anchor.actInv(data.oMf[sole_id]))  # .vector views it: keep it alive
                error[:6] = anchor_error.vector
            error[6] = q[self._hip_q[0]] - q[self._hip_q[1]]
            alpha = baumgarte_rate_hz
            drift = drift + 2.0 * alpha * (jacobian @ v) + alpha * alpha * error
        return ConstrainedDynamics(inertia, inertia_inverse, bias, jacobian, drift, self.actuation, self._motor_v_index)

    # ------------------------------------------------------------------ switching surface
    def impact(self, q: np.ndarray, v_minus: np.ndarray, new_stance: str) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (9) when the ``new_stance`` sole strikes the floor: (v+, dF), dF in R^7 (its
        sole's impulse in its LOCAL frame [N s, N m s], then the coupling's [N m s]).

        The same plastic impact as :func:`nao_lab.sim.hybrid.reset_map`, solved for the
        velocity change (:meth:`ConstrainedDynamics.impact`). Leaves the kinematics at q.
        """
        return self.dynamics(q, v_minus, new_stance).impact(v_minus)

    def sole_pose(self, side: str) -> pin.SE3:
        """World pose of the ``side`` sole (after :meth:`compute_kinematics` or FK)."""
        return self.model.data.oMf[self._sole_ids[side]].copy()

    def swing_height_m(self, q: np.ndarray, stance: str) -> float:
        """z_sw(q) of Eq. (8): the swing sole's height above the floor z = 0 [m]."""
        self.model.forward_kinematics(q)
        return float(self.model.data.oMf[self._sole_ids[OTHER_SIDE[stance]]].translation[2])

    def base_x_m(self, q: np.ndarray) -> float:
        """x_b: the torso's position along X_W [m] (the free-flyer is the torso)."""
        return float(q[0])

    def kinetic_energy_j(self, q: np.ndarray, v: np.ndarray) -> float:
        """(1/2) v^T M v [J]."""
        return float(pin.computeKineticEnergy(self.model.model, self.model.data, q, v))


@dataclass(frozen=True)
class LandingEvent:
    """Which part of the switching surface a state is past.

    Attributes:
        phase_end: θ(q) - θ_end (positive once s > 1).
        early_contact: -z_sw(q) - STRIKE_DEPTH_M once s >= EARLY_LANDING_MIN_PHASE
            (positive when the swing sole has struck the floor), else -inf.
        resolution: What float64 resolves of either [m]: a root finder that gets
            ``value`` within it has the landing to rounding.
    """

    phase_end: float
    early_contact: float
    resolution: float = 0.0

    @property
    def reached(self) -> bool:
        """Whether the state is on or past the switching surface."""
        return self.phase_end >= 0.0 or self.early_contact >= 0.0

    @property
    def value(self) -> float:
        """One signed function of the state whose zero is the landing (for root finding)."""
        return max(self.phase_end, self.early_contact)


def landing_event(full: FullOrderModel, gait: Gait, q: np.ndarray, stance: str, stance_x_m: float) -> LandingEvent:
    """The switching-surface functions at ``q`` for a step on ``stance`` from ``stance_x_m``."""
    theta = full.base_x_m(q) - stance_x_m
    s = (theta - gait.theta_start_m) / gait.step_length_m
    early = -full.swing_height_m(q, stance) - STRIKE_DEPTH_M if s >= EARLY_LANDING_MIN_PHASE else -np.inf
    # a few roundings of the largest terms: the landing time is then known to ~1e-15 s, which
    # matters because D(t, 0) moves by L_Dt ~ 5 (1/s) times the error in it
    resolution = 8.0 * np.finfo(float).eps * (abs(full.base_x_m(q)) + abs(stance_x_m) + _EVENT_LENGTH_SCALE_M)
    return LandingEvent(theta - gait.theta_end_m, early, resolution)
