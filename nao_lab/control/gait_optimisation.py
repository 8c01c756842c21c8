"""Gait optimisation: the M = 6 Bezier coefficients of h_d(θ) under the paper's constraints (Sec. IV.A).

The step family is :func:`nao_lab.control.gait_design.gait_from_design`, which makes the
impact invariance condition (Eq. 13) hold by construction: the swing sole lifts and lands
with zero velocity (no impact impulse), the base height and footholds are constant, and the
lateral sway y_b(s) is symmetric about mid-step with y_b(0) = y_b(1) = 0, so after the
relabelling its rate matches the mirrored next step. The step length, duration and swing
clearance are the problem's data, also fixed by construction.

Free are the base's forward offset, the sway coefficients a_1..a_3, the torso height and the
lateral foothold. SLSQP maximises the smallest ZMP margin t inside the stance sole up to a
target (the epigraph form: ZMP margin at every sample >= t, t <= target), and past the
target makes the joints slower (a small weight on the mean squared joint speed, since the
servos of a physical NAO lag more the faster they move), subject to, on the motion sampled
along the step at the nominal speed, with full-model inverse dynamics (the computation of
:mod:`nao_lab.control.feasibility`):

- every joint at least the threshold's margin inside its position limits;
- every joint speed under the threshold's fraction of its limit;
- the stance foot's normal force positive and the contact force inside the friction cone;
- every leg motor's peak torque under its rated effort and its RMS torque over a stride under
  its continuous rating (:mod:`nao_lab.control.joint_torques`), both by the problem's torque
  margin, from the same inverse dynamics.

The result is verified by :func:`nao_lab.control.feasibility.check_gait`, the check of
`nao-lab check-gait`, on a finer sampling.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import minimize

from nao_lab.control.feasibility import (
    GaitCheckReport,
    GaitThresholds,
    _polygon_margin,
    base_wrench,
    check_gait,
    sample_step,
    zmp_in_world,
)
from nao_lab.control.gait_design import GaitDesign, gait_from_design, lipm_sway
from nao_lab.control.joint_torques import CONTINUOUS_TORQUE_FRACTION, peak_and_rms_nm, rated_efforts_nm, stance_motor_torques
from nao_lab.errors import InfeasibleGaitError
from nao_lab.gait.gait import Gait
from nao_lab.math.rotations import planar_transform
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.output_names import F_NAMES
from nao_lab.model.pin import pin

#: Step lengths the planner tries [m]: a sanity range only; whether the legs, the joints and
#: the ZMP allow a step is the optimiser's to find and to report (15 cm fails on the ZMP).
STEP_LENGTH_RANGE_M = (0.005, 0.3)
#: Step durations the planner accepts [s].
STEP_TIME_RANGE_S = (0.3, 3.0)
#: Mid-step swing sole heights the planner accepts [m] (above 6 cm the swing knee runs out).
CLEARANCE_RANGE_M = (0.005, 0.06)
#: Bounds of the free variables: base offset [m], a_1..a_3 [m], torso height [m], foothold y [m].
#: The foothold stays >= 45 mm off the path so that the soles' inner edges pass >= 1 cm apart.
#: Above ~0.315 m the stretched knee leaves the IK's reach for some swing poses.
VARIABLE_BOUNDS = ((-0.02, 0.02), (-0.01, 0.07), (-0.01, 0.07), (-0.01, 0.07), (0.27, 0.315), (0.045, 0.06))
#: Weight of the mean squared joint speed ratio against the ZMP margin [m].
SPEED_WEIGHT_M = 0.005
#: The optimiser keeps this much more than check-gait's joint margins, for its coarser sampling.
SAMPLING_ALLOWANCE = {"joint_limit_margin_rad": 0.01, "joint_speed_ratio": 0.05, "torque_ratio": 0.01}
#: Default torque margin: peaks and RMS at most this fraction below their ratings [-].
TORQUE_MARGIN = 0.1
#: Smallest stance normal force the optimiser keeps [N] (check-gait asks for > 0).
MIN_NORMAL_FORCE_N = 1.0
#: Finite-difference step of the constraint Jacobians [m]; well above the IK's 1e-9 tolerance.
FD_STEP_M = 1e-5
#: CoM height below the torso origin, for the pendulum's starting sway [m].
COM_BELOW_TORSO_M = 0.047


@dataclass(frozen=True)
class GaitProblem:
    """What the planned step must be.

    Attributes:
        step_length_m: Distance between successive footholds and base travel per step [m].
        step_time_s: Duration of one step [s]; the gait's nominal speed is their ratio.
        clearance_m: Swing sole height at mid-step [m].
        zmp_target_m: ZMP margin beyond which slower joints count more than a larger margin [m].
        torque_margin: Fraction of each rating the leg motors keep free: peak <= (1 - margin)
            rated effort, RMS <= (1 - margin) continuous rating [-].
        thresholds: The margins the gait must meet (check-gait's by default).
        samples: Samples along the step during the optimisation (check-gait verifies with 80).
        max_iterations: SLSQP iterations before giving up.
        seed: 0 starts from the pendulum's sway; another seed jitters that start by a few mm.
    """

    step_length_m: float = 0.03
    step_time_s: float = 0.75
    clearance_m: float = 0.02
    zmp_target_m: float = 0.025
    torque_margin: float = TORQUE_MARGIN
    thresholds: GaitThresholds = field(default_factory=GaitThresholds)
    samples: int = 30
    max_iterations: int = 60
    seed: int = 0

    @property
    def speed_m_s(self) -> float:
        """Nominal walking speed x_d' [m/s]."""
        return self.step_length_m / self.step_time_s

    @property
    def verified_thresholds(self) -> GaitThresholds:
        """check-gait's thresholds with the torque margin: what the planned gait is verified against."""
        ratio = 1.0 - self.torque_margin
        return replace(
            self.thresholds, torque_peak_ratio=min(self.thresholds.torque_peak_ratio, ratio), torque_rms_ratio=min(self.thresholds.torque_rms_ratio, ratio)
        )

    def validate(self) -> None:
        """Refuse data no step of the family can meet.

        Raises:
            InfeasibleGaitError: A value is outside what the NAO's legs can do, with the range.
        """
        for name, value, (low, high), unit in (
            ("step length", self.step_length_m, STEP_LENGTH_RANGE_M, "m"),
            ("step time", self.step_time_s, STEP_TIME_RANGE_S, "s"),
            ("clearance", self.clearance_m, CLEARANCE_RANGE_M, "m"),
        ):
            if not (np.isfinite(value) and low <= value <= high):
                raise InfeasibleGaitError(f"{name} must be in [{low}, {high}] {unit}, got {value}")
        if not (self.thresholds.zmp_margin_m <= self.zmp_target_m <= 0.04):
            raise InfeasibleGaitError(f"the ZMP target must be in [{self.thresholds.zmp_margin_m}, 0.04] m (the sole is ~9 cm wide), got {self.zmp_target_m}")
        if not (np.isfinite(self.torque_margin) and 0.0 <= self.torque_margin < 0.5):
            raise InfeasibleGaitError(f"the torque margin must be in [0, 0.5), got {self.torque_margin}")
        if self.samples < 10:
            raise InfeasibleGaitError(f"samples must be >= 10, got {self.samples}")


@dataclass
class GaitPlan:
    """The outcome of :func:`plan_gait`.

    Attributes:
        gait: The optimised gait.
        design: Its step-family parameters.
        report: check-gait's report of it at the nominal speed.
        clearance_m: Largest swing sole height along the step [m].
        converged: Whether SLSQP reported convergence.
        message: SLSQP's message.
        iterations: SLSQP iterations.
        evaluations: Step motions evaluated (each one IK pass and inverse dynamics).
        elapsed_s: Wall time of the optimisation and the check [s].
    """

    gait: Gait
    design: GaitDesign
    report: GaitCheckReport
    clearance_m: float
    converged: bool
    message: str
    iterations: int
    evaluations: int
    elapsed_s: float

    @property
    def feasible(self) -> bool:
        """Converged and passes every check of check-gait."""
        return self.converged and self.report.feasible

    def to_dict(self) -> dict:
        """A JSON-ready summary: margins, the design and the optimiser's status."""
        return {
            "gait": self.gait.name,
            "feasible": self.feasible,
            "converged": self.converged,
            "message": self.message,
            "iterations": self.iterations,
            "evaluations": self.evaluations,
            "elapsed_s": self.elapsed_s,
            "speed_m_s": self.report.speed_m_s,
            "step_length_m": self.design.step_length_m,
            "step_time_s": self.report.step_duration_s,
            "clearance_m": self.clearance_m,
            "design": {
                "base_offset_m": self.design.base_offset_m,
                "sway_m": list(self.design.sway_m),
                "base_height_m": self.design.base_height_m,
                "foot_y_m": self.design.foot_y_m,
            },
            "check": self.report.to_dict(),
        }


def swing_clearance_m(gait: Gait, samples: int = 201) -> float:
    """Largest swing sole height z_sw(s) over the step [m]."""
    row = F_NAMES.index("z_sw")
    return float(max(gait.f(gait.stance, s)[row] for s in np.linspace(0.0, 1.0, samples)))


def _design(problem: GaitProblem, x: np.ndarray) -> GaitDesign:
    return GaitDesign(
        step_length_m=problem.step_length_m,
        foot_y_m=float(x[5]),
        base_height_m=float(x[4]),
        clearance_m=problem.clearance_m,
        base_offset_m=float(x[0]),
        sway_m=(float(x[1]), float(x[2]), float(x[3])),
    )


@dataclass(frozen=True)
class _StepConstraints:
    """Per-sample quantities of one designed step, each >= 0 when met (ZMP: the raw margin)."""

    zmp_margin_m: np.ndarray
    joint_margin: np.ndarray
    speed_margin: np.ndarray
    normal_margin: np.ndarray
    friction_margin: np.ndarray
    torque_margin: np.ndarray
    mean_square_speed_ratio: float
    ik_residual: float

    def inequalities(self) -> np.ndarray:
        """Every constraint but the ZMP's, stacked."""
        return np.concatenate([self.joint_margin, self.speed_margin, self.normal_margin, self.friction_margin, self.torque_margin])


def _step_constraints(model: NaoModel, gait: Gait, problem: GaitProblem) -> _StepConstraints:
    """The constraints of check-gait, per sample (joints: the worst sample of each joint)."""
    limits = problem.thresholds
    motion = sample_step(model, gait, problem.speed_m_s, problem.samples, gait.stance)
    joints = motion.q[:, 7:][:, model.q_index - 7]
    gaps = np.minimum(joints - model.lower_rad, model.upper_rad - joints).min(axis=0)
    speed_ratios = np.abs(motion.v[:, model.v_index]) / model.velocity_limit_rad_s
    polygon = model.sole_outline(gait.stance)
    sole_xy = planar_transform(0.0, gait.nominal_foot_y_m(gait.stance), 0.0)[:2, 3]
    zmp, normal, friction, torques = [], [], [], []
    for q, v, a in zip(motion.q, motion.v, motion.a):
        # one inverse dynamics pass gives the floor's wrench and the motors' torques
        tau = pin.rnea(model.model, model.data, q, v, a).copy()
        wrench = base_wrench(q, tau)
        torques.append(stance_motor_torques(model, q, tau, gait.stance))
        force = wrench.linear
        normal.append(force[2])
        # the cone as mu f_z - |f_t| >= 0: smooth, unlike the ratio when f_z is small
        friction.append(limits.friction_coefficient * force[2] - np.hypot(force[0], force[1]))
        zmp.append(_polygon_margin(zmp_in_world(wrench) - sole_xy, polygon))
    torques = np.array(torques)
    rated = rated_efforts_nm(model)
    allowed = 1.0 - problem.torque_margin - SAMPLING_ALLOWANCE["torque_ratio"]
    peaks, _, stride_rms = peak_and_rms_nm(torques)
    peak_ratios = peaks / rated
    rms_ratios = stride_rms / (CONTINUOUS_TORQUE_FRACTION * rated)
    return _StepConstraints(
        zmp_margin_m=np.array(zmp),
        joint_margin=gaps - limits.joint_limit_margin_rad - SAMPLING_ALLOWANCE["joint_limit_margin_rad"],
        speed_margin=limits.joint_speed_ratio - SAMPLING_ALLOWANCE["joint_speed_ratio"] - speed_ratios.max(axis=0),
        normal_margin=np.array(normal) - MIN_NORMAL_FORCE_N,
        friction_margin=np.array(friction),
        torque_margin=np.concatenate([allowed - peak_ratios, allowed - rms_ratios]),
        mean_square_speed_ratio=float(np.mean(speed_ratios**2)),
        ik_residual=motion.ik_residual,
    )


def initial_design(problem: GaitProblem, zmp_inset_m: float = 0.015) -> GaitDesign:
    """The start: the default gait's posture with the linear inverted pendulum's sway."""
    base = GaitDesign()
    sway = lipm_sway(base.foot_y_m - zmp_inset_m, base.base_height_m - COM_BELOW_TORSO_M, problem.step_time_s)
    return replace(base, step_length_m=problem.step_length_m, clearance_m=problem.clearance_m, sway_m=sway)


def plan_gait(
    model: NaoModel,
    problem: GaitProblem,
    name: str = "planned",
    on_iteration: Callable[[int, float], None] | None = None,
) -> GaitPlan:
    """Optimise one step for the largest ZMP margin under the feasibility constraints and
    the torque margin; the result is verified by check-gait with that margin.

    Args:
        model: The robot model (its joint limits and speed limits come from params.py).
        problem: Step length, duration, clearance and the margins to meet.
        name: The gait's name.
        on_iteration: Called after each SLSQP iteration with (iteration, ZMP margin [m]).

    Raises:
        InfeasibleGaitError: The data are out of range, or the IK cannot reach the step's
            outputs at the start (the clearance or step is out of the legs' reach).
    """
    problem.validate()
    began = time.perf_counter()
    start = initial_design(problem)
    x_start = np.array([start.base_offset_m, *start.sway_m, start.base_height_m, start.foot_y_m])
    if problem.seed:
        rng = np.random.default_rng(problem.seed)
        x_start = x_start + rng.uniform(-0.003, 0.003, x_start.size)
    low, high = np.array(VARIABLE_BOUNDS).T
    x_start = np.clip(x_start, low, high)

    cache: dict[bytes, _StepConstraints] = {}

    def evaluate(y: np.ndarray) -> _StepConstraints:
        key = np.asarray(y, dtype=float).tobytes()
        if key not in cache:
            cache[key] = _step_constraints(model, gait_from_design(_design(problem, y), name), problem)
        return cache[key]

    first = evaluate(x_start)
    if first.ik_residual > problem.thresholds.ik_residual:
        raise InfeasibleGaitError(
            f"the legs cannot reach this step ({problem.step_length_m} m long, {problem.clearance_m} m clearance): "
            f"IK residual {first.ik_residual:.1e}; take a shorter step or less clearance"
        )

    # z = (x, t): t is the smallest ZMP margin, maximised in epigraph form
    n = x_start.size

    def values(z: np.ndarray) -> np.ndarray:
        c = evaluate(z[:n])
        return np.concatenate([c.zmp_margin_m - z[n], c.inequalities()])

    def jacobian(z: np.ndarray) -> np.ndarray:
        base = values(z)
        columns = []
        for i in range(n):
            step = np.array(z, dtype=float)
            step[i] += FD_STEP_M
            columns.append((values(step) - base) / FD_STEP_M)
        columns.append(np.concatenate([-np.ones(problem.samples), np.zeros(base.size - problem.samples)]))
        return np.stack(columns, axis=1)

    iteration = 0

    def progress(z: np.ndarray) -> None:
        nonlocal iteration
        iteration += 1
        if on_iteration is not None:
            on_iteration(iteration, float(evaluate(z[:n]).zmp_margin_m.min()))

    def cost(z: np.ndarray) -> float:
        return -z[n] + SPEED_WEIGHT_M * evaluate(z[:n]).mean_square_speed_ratio

    def cost_gradient(z: np.ndarray) -> np.ndarray:
        base = evaluate(z[:n]).mean_square_speed_ratio
        gradient = np.zeros(n + 1)
        for i in range(n):
            step = np.array(z[:n], dtype=float)
            step[i] += FD_STEP_M
            gradient[i] = SPEED_WEIGHT_M * (evaluate(step).mean_square_speed_ratio - base) / FD_STEP_M
        gradient[n] = -1.0
        return gradient

    z_start = np.append(x_start, min(first.zmp_margin_m.min(), problem.zmp_target_m))
    result = minimize(
        cost,
        z_start,
        jac=cost_gradient,
        method="SLSQP",
        bounds=[*VARIABLE_BOUNDS, (-0.1, problem.zmp_target_m)],
        constraints=[{"type": "ineq", "fun": values, "jac": jacobian}],
        callback=progress,
        options={"maxiter": problem.max_iterations, "ftol": 1e-7},
    )
    design = _design(problem, result.x[:n])
    gait = gait_from_design(design, name)
    report = check_gait(model, gait, problem.speed_m_s, problem.verified_thresholds)
    return GaitPlan(
        gait=gait,
        design=design,
        report=report,
        clearance_m=swing_clearance_m(gait),
        converged=bool(result.success),
        message=str(result.message),
        iterations=int(result.nit),
        evaluations=len(cache),
        elapsed_s=time.perf_counter() - began,
    )
