"""The closed-loop stability conditions of the paper's Section III.D, checked numerically.

- Condition (A): A = [[0, I], [-Kp, -Kd]] of Eq. (16) is Hurwitz. A quadratic Lyapunov
  function V = x^T P x, with (A + μI)^T P + P (A + μI) = -I, certifies
  c1 |x|^2 <= V <= c2 |x|^2 and V' <= -c3 V, c3 = 2μ + 1/c2, hence
  |x(t)| <= sqrt(c2/c1) e^(-c3 t / 2) |x(0)|: the continuous-phase convergence rate is
  c3 / 2 [1/s]. (The paper's c3 / (2 c2) is the same rate when V' <= -c3 |x|^2 is written
  instead.) μ is picked to make the one-step bound smallest; the rate can approach, never
  pass, the spectral abscissa -max Re(eig A). Its L1 gain ∫|e^(At) [0; I]| dt bounds the
  |x| that a persistent disturbance of the output accelerations can hold the loop at (the
  simulation's rounding floor is one).
- Impact invariance (Eq. 13): D(t_K, 0) = 0, the post-impact error of the gait's own
  pre-impact state. Its norm is the gait's residual.
- Lipschitz constants of the reset map (Eqs. 18-20), by finite differences around the
  gait's pre-impact state: L_Dx = |∂D/∂x| (operator 2-norm), L_Dt = |∂D(t, 0)/∂t|, and
  L_Tx, the sensitivity of the landing time to the error, from the switching surface.
- Condition (B), sufficient form of Eqs. (21)-(22): with L_d = L_Dt L_Tx + L_Dx, the
  post-impact errors contract, |x+_K| <= ρ |x+_(K-1)|, when
  ρ = L_d sqrt(c2/c1) e^(-c3 T / 2) < 1, T the step duration.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import scipy.linalg

from nao_lab.control.ik import StanceIK, bent_knee_joints
from nao_lab.control.torque_controller import Gains, TorqueController
from nao_lab.gait.bezier import bezier, bezier_derivative_coefficients
from nao_lab.gait.gait import Gait
from nao_lab.gait.trajectory import XdProfile
from nao_lab.math.rotations import planar_transform
from nao_lab.model.joints import OTHER_SIDE
from nao_lab.model.nao_model import SOLE_FRAMES, NaoModel
from nao_lab.model.output_names import N_OUTPUTS, OUTPUT_NAMES
from nao_lab.model.pin import pin
from nao_lab.sim.full_order import EARLY_LANDING_MIN_PHASE

#: Largest |D(t_K, 0)| that counts as impact invariant [m, rad, m/s, rad/s together].
IMPACT_INVARIANCE_TOLERANCE = 1e-6
#: Finite-difference step of the Lipschitz estimates (state [m, rad, /s] and time [s]).
_STATE_STEP = 1e-6
_TIME_STEP_S = 1e-4
_Z_SW = OUTPUT_NAMES.index("z_sw")


@dataclass(frozen=True)
class ContinuousPhaseConditions:
    """Condition (A) for Kp = kp I, Kd = kd I (every output has the same 2 x 2 block).

    Attributes:
        kp, kd: The gains.
        eigenvalues: Eigenvalues of one 2 x 2 block of A (A has each m times) [1/s].
        hurwitz: Every eigenvalue has a negative real part.
        spectral_abscissa_1_s: max Re(eig A) [1/s].
        shift_1_s: μ of the Lyapunov equation [1/s].
        c1, c2, c3: Constants of the certificate (None when A is not Hurwitz).
        rate_1_s: Certified convergence rate c3 / 2 of |x| [1/s] (None when not Hurwitz).
        transient: sqrt(c2 / c1), the certified overshoot factor.
        step_duration_s: T used for the one-step figures [s].
        one_step_bound: sqrt(c2/c1) e^(-rate T): certified |x(T)| / |x(0)|.
        one_step_exact: |e^(A T)|, the true worst-case |x(T)| / |x(0)|.
        disturbance_gain_s: ∫_0^∞ |e^(A t) [0; I]| dt [s]: a disturbance d of y'' with
            |d(t)| <= δ holds |x| <= disturbance_gain_s δ (None when A is not Hurwitz).
    """

    kp: float
    kd: float
    eigenvalues: tuple[complex, complex]
    hurwitz: bool
    spectral_abscissa_1_s: float
    shift_1_s: float | None
    c1: float | None
    c2: float | None
    c3: float | None
    rate_1_s: float | None
    transient: float | None
    step_duration_s: float
    one_step_bound: float | None
    one_step_exact: float
    disturbance_gain_s: float | None = None


def disturbance_gain_s(gains: Gains, samples_per_period: int = 64) -> float | None:
    """∫_0^∞ |e^(A t) [0; 1]| dt [s] of one output's block (every output has the same one, so
    it is also the gain of the whole [0; I]); None when A is not Hurwitz.

    Trapezoids over 40 decay times, ``samples_per_period`` per e-fold or oscillation period,
    whichever is shorter; the tail left out is below e^-40 of the whole.
    """
    block = np.array([[0.0, 1.0], [-gains.kp, -gains.kd]])
    eigenvalues = np.linalg.eigvals(block)
    decay = -float(np.max(eigenvalues.real))
    if decay <= 0.0:
        return None
    step = min(1.0 / float(np.max(np.abs(eigenvalues))), 1.0 / decay) / samples_per_period
    count = int(np.ceil(40.0 / decay / step))
    transition = scipy.linalg.expm(block * step)
    response = np.empty((count + 1, 2))
    response[0] = (0.0, 1.0)
    for k in range(count):
        response[k + 1] = transition @ response[k]
    norms = np.linalg.norm(response, axis=1)
    return float(step * (norms.sum() - 0.5 * (norms[0] + norms[-1])))


def continuous_phase_conditions(gains: Gains, step_duration_s: float, shifts: int = 200) -> ContinuousPhaseConditions:
    """Condition (A) and the continuous-phase convergence rate for ``gains``."""
    block = np.array([[0.0, 1.0], [-gains.kp, -gains.kd]])
    eigenvalues = np.linalg.eigvals(block)
    abscissa = float(np.max(eigenvalues.real))
    exact = float(np.linalg.norm(scipy.linalg.expm(block * step_duration_s), 2))
    empty = dict(shift_1_s=None, c1=None, c2=None, c3=None, rate_1_s=None, transient=None, one_step_bound=None)
    if abscissa >= 0.0:
        return ContinuousPhaseConditions(
            gains.kp, gains.kd, tuple(complex(e) for e in eigenvalues), False, abscissa, step_duration_s=step_duration_s, one_step_exact=exact, **empty
        )
    best = None
    for mu in np.linspace(0.0, -abscissa, shifts, endpoint=False):
        shifted = block + mu * np.eye(2)
        p = scipy.linalg.solve_continuous_lyapunov(shifted.T, -np.eye(2))
        c1, c2 = np.linalg.eigvalsh(p)
        c3 = 2.0 * mu + 1.0 / c2
        bound = np.sqrt(c2 / c1) * np.exp(-0.5 * c3 * step_duration_s)
        if best is None or bound < best[-1]:
            best = (float(mu), float(c1), float(c2), float(c3), float(bound))
    mu, c1, c2, c3, bound = best
    return ContinuousPhaseConditions(
        gains.kp,
        gains.kd,
        tuple(complex(e) for e in eigenvalues),
        True,
        abscissa,
        mu,
        c1,
        c2,
        c3,
        0.5 * c3,
        float(np.sqrt(c2 / c1)),
        step_duration_s,
        bound,
        exact,
        disturbance_gain_s(gains),
    )


@dataclass(frozen=True)
class NominalImpact:
    """The gait's own pre-impact state (y = 0, y' = 0) on a step on ``stance``.

    Attributes:
        t_s: The desired impact time t_K [s].
        stance: The stance side of the step that ends.
        stance_x_m: Its foothold x_st [m].
        q, v: The pre-impact state.
        phase: s at the landing (1 unless z_sw strikes the floor earlier).
        early: Whether the landing is a z_sw crossing before s = 1.
    """

    t_s: float
    stance: str
    stance_x_m: float
    q: np.ndarray
    v: np.ndarray
    phase: float
    early: bool


def nominal_landing_phase(gait: Gait, stance: str, samples: int = 2001) -> float:
    """The s at which the gait's swing sole first reaches the floor after mid-step (1 when it
    touches down at the end, as the switching surface of :mod:`nao_lab.sim.full_order`)."""
    z = gait.coefficients_for(stance)[_Z_SW - 1]
    s = np.linspace(EARLY_LANDING_MIN_PHASE, 1.0, samples)
    heights = np.array([bezier(z[None, :], si)[0] for si in s])
    below = np.flatnonzero(heights[:-1] < -1e-9)
    if not below.size:
        return 1.0
    lo, hi = s[max(below[0] - 1, 0)], s[below[0]]
    for _ in range(60):  # bisection on the Bezier polynomial
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if bezier(z[None, :], mid)[0] < 0.0 else (mid, hi)
    return float(hi)


class ImpactAnalysis:
    """The reset map D(t, x) of Eq. (16) around the gait's pre-impact state.

    Args:
        model: A robot model for the analysis (its pinocchio data is used).
        gait: The gait.
        xd: x_d(t).
        gains: Only needed by the controller object; the reset map does not depend on them.
        stance: The stance side of the step that ends.
    """

    def __init__(self, model: NaoModel, gait: Gait, xd: XdProfile, gains: Gains | None = None, stance: str | None = None):
        self.model = model
        self.gait = gait
        self.xd = xd
        self.controller = TorqueController(model, gait, xd, gains)
        self.ik = StanceIK(model, tolerance=1e-12, max_iterations=60)
        self.stance = stance or gait.stance
        self.phase = nominal_landing_phase(gait, self.stance)
        theta = gait.theta_start_m + self.phase * gait.step_length_m
        # the first nominal landing: x_d(t_K) = x_st + θ_land, one step's time after the start
        self.t_landing_s = gait.step_length_m * self.phase / max(abs(xd.velocity(0.0)), 1e-9)
        self.stance_x_m = xd.position(self.t_landing_s) - theta
        self.nominal = self.orbit_state(self.t_landing_s)

    def orbit_state(self, t_s: float) -> NominalImpact:
        """The state with y = 0, y' = 0 at time ``t_s`` on this step (s unclamped)."""
        gait, stance = self.gait, self.stance
        theta = self.xd.position(t_s) - self.stance_x_m
        s = (theta - gait.theta_start_m) / gait.step_length_m
        h = np.concatenate([[self.xd.position(t_s)], gait.f(stance, s)])
        sole = planar_transform(self.stance_x_m, gait.nominal_foot_y_m(stance), 0.0)
        result = self.ik.solve(h, stance, sole, bent_knee_joints(self.model))
        v = self.controller.orbit_velocity(t_s, result.q, stance, self.stance_x_m)
        return NominalImpact(t_s, stance, self.stance_x_m, result.q, v, float(s), self.phase < 1.0)

    def pre_impact_error(self, t_s: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """x(T_K-) in R^46 for the ending step."""
        return self.controller.tracking_error(t_s, q, v, self.stance, self.stance_x_m).state

    def post_impact_error(self, t_s: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """D: x(T_K+) in R^46 after Eq. (9), with the landed foot as the stance foot."""
        new_stance = OTHER_SIDE[self.stance]
        v_plus, _ = self.controller.full.impact(q, v, new_stance)
        self.model.forward_kinematics(q)
        new_x = float(self.model.data.oMf[self.model.frame_id(SOLE_FRAMES[new_stance])].translation[0])
        return self.controller.tracking_error(t_s, q, v_plus, new_stance, new_x).state

    def invariance_residual(self) -> np.ndarray:
        """D(t_K, 0) in R^46: zero for an impact-invariant gait (Eq. 13)."""
        n = self.nominal
        return self.post_impact_error(n.t_s, n.q, n.v)

    def lipschitz_state(self) -> float:
        """L_Dx of Eq. (19): |∂D/∂x| at x = 0, by central differences over the 46 state directions."""
        n, model = self.nominal, self.model
        basis = self.controller.outputs.constrained_basis(n.q, self.stance)
        columns = basis.shape[1]
        pre, post = np.empty((2 * N_OUTPUTS, 2 * columns)), np.empty((2 * N_OUTPUTS, 2 * columns))
        for j in range(2 * columns):
            results = []
            for sign in (1.0, -1.0):
                step = np.zeros(columns)
                step[j % columns] = sign * _STATE_STEP
                if j < columns:
                    q = pin.integrate(model.model, n.q, basis @ step)
                    v = n.v
                else:
                    q, v = n.q, n.v + basis @ step
                results.append((self.pre_impact_error(n.t_s, q, v), self.post_impact_error(n.t_s, q, v)))
            pre[:, j] = (results[0][0] - results[1][0]) / (2 * _STATE_STEP)
            post[:, j] = (results[0][1] - results[1][1]) / (2 * _STATE_STEP)
        return float(np.linalg.norm(post @ np.linalg.inv(pre), 2))

    def lipschitz_time(self) -> float:
        """L_Dt of Eq. (18): |∂D(t, 0)/∂t| at t_K, by a central difference."""
        later, earlier = self.orbit_state(self.t_landing_s + _TIME_STEP_S), self.orbit_state(self.t_landing_s - _TIME_STEP_S)
        d_later = self.post_impact_error(later.t_s, later.q, later.v)
        d_earlier = self.post_impact_error(earlier.t_s, earlier.q, earlier.v)
        return float(np.linalg.norm(d_later - d_earlier) / (2 * _TIME_STEP_S))

    def lipschitz_landing_time(self) -> float:
        """L_Tx of Eq. (20): |T_K - t_K| per unit |x(t_K)|, from the switching surface.

        The surface is g = h_c,k - const with k = x_b (θ = θ_end) or z_sw (an early strike);
        h_c = y + h_d(t, θ), so |∂g/∂y| / |dg/dt| bounds the time shift an error causes.
        """
        speed = abs(self.xd.velocity(self.t_landing_s))
        if self.phase >= 1.0:
            return 1.0 / speed
        length = self.gait.step_length_m
        dz_ds = bezier(bezier_derivative_coefficients(self.gait.coefficients_for(self.stance))[_Z_SW - 1][None, :], self.phase)[0]
        slope = dz_ds / length
        return float(np.hypot(1.0, slope) / max(abs(slope * speed), 1e-12))


@dataclass
class StabilityReport:
    """Every condition of Section III.D for one gait and one pair of gains.

    Attributes:
        continuous: Condition (A) figures.
        invariance_residual: |D(t_K, 0)| (Eq. 13).
        invariance_position_residual, invariance_velocity_residual: Its y and y' parts.
        worst_invariance_output: The output with the largest residual.
        landing_phase: s of the gait's nominal landing.
        lipschitz_state, lipschitz_time, lipschitz_landing_time: L_Dx, L_Dt [1/s], L_Tx [s].
        lipschitz_reset: L_d = L_Dt L_Tx + L_Dx.
        contraction_bound: ρ = L_d sqrt(c2/c1) e^(-c3 T / 2) (None when A is not Hurwitz).
        failures: The conditions that failed, each named.
    """

    continuous: ContinuousPhaseConditions
    invariance_residual: float
    invariance_position_residual: float
    invariance_velocity_residual: float
    worst_invariance_output: str
    landing_phase: float
    lipschitz_state: float
    lipschitz_time: float
    lipschitz_landing_time: float
    lipschitz_reset: float
    contraction_bound: float | None
    failures: list[str] = field(default_factory=list)

    @property
    def holds(self) -> bool:
        """Whether every condition holds."""
        return not self.failures

    def to_dict(self) -> dict:
        """A JSON-ready mapping (complex eigenvalues as [re, im])."""
        out = asdict(self)
        out["continuous"]["eigenvalues"] = [[e.real, e.imag] for e in self.continuous.eigenvalues]
        out["holds"] = self.holds
        return out


def stability_report(model: NaoModel, gait: Gait, xd: XdProfile, gains: Gains) -> StabilityReport:
    """Check condition (A), impact invariance and condition (B) for ``gains`` on ``gait``."""
    impact = ImpactAnalysis(model, gait, xd, gains)
    step_duration = impact.t_landing_s
    continuous = continuous_phase_conditions(gains, step_duration)
    residual = impact.invariance_residual()
    l_dx, l_dt, l_tx = impact.lipschitz_state(), impact.lipschitz_time(), impact.lipschitz_landing_time()
    l_d = l_dt * l_tx + l_dx
    rho = None if continuous.one_step_bound is None else l_d * continuous.one_step_bound
    worst = int(np.argmax(np.abs(residual)))
    report = StabilityReport(
        continuous=continuous,
        invariance_residual=float(np.linalg.norm(residual)),
        invariance_position_residual=float(np.linalg.norm(residual[:N_OUTPUTS])),
        invariance_velocity_residual=float(np.linalg.norm(residual[N_OUTPUTS:])),
        worst_invariance_output=OUTPUT_NAMES[worst % N_OUTPUTS] + ("" if worst < N_OUTPUTS else " rate"),
        landing_phase=impact.phase,
        lipschitz_state=l_dx,
        lipschitz_time=l_dt,
        lipschitz_landing_time=l_tx,
        lipschitz_reset=l_d,
        contraction_bound=rho,
    )
    if not continuous.hurwitz:
        report.failures.append(f"condition A: A is not Hurwitz (max Re eig = {continuous.spectral_abscissa_1_s:+.3g} 1/s)")
    if report.invariance_residual > IMPACT_INVARIANCE_TOLERANCE:
        report.failures.append(
            f"impact invariance (Eq. 13): |D(t_K, 0)| = {report.invariance_residual:.3g} > {IMPACT_INVARIANCE_TOLERANCE:g} "
            f"(worst: {report.worst_invariance_output})"
        )
    if rho is None or rho >= 1.0:
        shown = "undefined (A not Hurwitz)" if rho is None else f"{rho:.3g} >= 1"
        report.failures.append(f"condition B: the post-impact errors need not contract: ρ = L_d sqrt(c2/c1) e^(-c3 T/2) = {shown}")
    return report
