"""Feasibility of a gait on the full model: the checks of `nao-lab check-gait`.

The desired motion of one step is sampled along time at the nominal speed (θ advancing
with x_d'(t)); the IK turns each h_d into a configuration, and finite differences give
velocities and accelerations. On that motion we check:

- joint limits hold with margin, and joint speeds stay under their limits;
- the stance foot stays flat: the contact wrench from full-model inverse dynamics
  (pinocchio RNEA; the free-flyer's wrench is what the floor must supply) pushes down
  (normal force > 0), within friction, and its ZMP stays inside the stance sole;
- the leg motors' torques from the same inverse dynamics stay under their ratings: the peak
  under the rated effort, the RMS over a stride under the continuous rating
  (:mod:`nao_lab.control.joint_torques`);
- the impact invariance condition of Eq. (13): the post-impact state from the reset map of
  Eq. (9) lies on the next step's desired trajectory, in position and velocity.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from nao_lab.control.desired import desired_output_rate, desired_outputs
from nao_lab.control.ik import StanceIK, bent_knee_joints
from nao_lab.control.joint_torques import JointTorque, stance_motor_torques, step_torques
from nao_lab.control.outputs import YAW_SW_INDEX, OutputMap
from nao_lab.gait.gait import Gait
from nao_lab.gait.trajectory import LinearXd
from nao_lab.math.rotations import planar_transform, wrap_angle
from nao_lab.model.joints import JOINT_NAMES, OTHER_SIDE
from nao_lab.model.nao_model import SOLE_FRAMES, NaoModel
from nao_lab.model.pin import pin
from nao_lab.sim.hybrid import reset_map

GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class GaitThresholds:
    """What a feasible gait must meet.

    Attributes:
        joint_limit_margin_rad: Smallest distance to any joint limit [rad].
        joint_speed_ratio: Largest |q'| / speed limit.
        zmp_margin_m: Smallest distance of the ZMP inside the stance sole outline [m].
        friction_coefficient: Largest tangential / normal contact force ratio.
        ik_residual: Largest IK output error along the step [m or rad].
        impact_position_residual: Largest |h_c(q+) - h_d(t+, q+)| after impact [m or rad].
        impact_velocity_residual: Largest |h_c'(q+, v+) - h_d'(t+, q+, v+)| [m/s or rad/s].
        torque_peak_ratio: Largest peak leg motor torque / rated effort.
        torque_rms_ratio: Largest RMS leg motor torque over a stride / continuous rating.
    """

    joint_limit_margin_rad: float = 0.05
    joint_speed_ratio: float = 0.5
    zmp_margin_m: float = 0.010
    friction_coefficient: float = 0.5
    ik_residual: float = 1e-5
    impact_position_residual: float = 1e-3
    impact_velocity_residual: float = 5e-3
    torque_peak_ratio: float = 1.0
    torque_rms_ratio: float = 1.0


@dataclass
class GaitCheckReport:
    """Margins and residuals of one gait; ``failures`` lists what did not pass."""

    gait: str
    speed_m_s: float
    step_duration_s: float
    step_length_m: float
    joint_limit_margin_rad: float
    joint_limit_worst_joint: str
    joint_speed_ratio: float
    zmp_margin_m: float
    min_normal_force_n: float
    max_friction_ratio: float
    ik_residual: float
    impact_position_residual: float
    impact_velocity_residual: float
    impact_impulse_n_s: float
    torque_peak_ratio: float = 0.0
    torque_peak_worst_joint: str = ""
    torque_rms_ratio: float = 0.0
    torque_rms_worst_joint: str = ""
    joint_torques: list[JointTorque] = field(default_factory=list)
    thresholds: GaitThresholds = field(default_factory=GaitThresholds)
    failures: list[str] = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        """Whether every check passed."""
        return not self.failures

    def to_dict(self) -> dict:
        """A JSON-ready mapping, with ``feasible``."""
        out = asdict(self)
        out["joint_torques"] = [torque.to_dict() for torque in self.joint_torques]
        out["feasible"] = self.feasible
        return out


@dataclass(frozen=True)
class StepMotion:
    """One desired step sampled in time: configurations, velocities, accelerations."""

    times_s: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    ik_residual: float


def sample_step(model: NaoModel, gait: Gait, speed_m_s: float, samples: int = 80, stance: str | None = None) -> StepMotion:
    """The desired motion of one step with the stance sole at (0, nominal y, 0).

    θ runs from θ_start to θ_end at ``speed_m_s``; one extra sample on each side (the Bezier
    polynomial extended past [0, 1]) gives central differences at the ends.
    """
    stance = stance or gait.stance
    duration = gait.step_length_m / speed_m_s
    dt = duration / (samples - 1)
    times = np.arange(-1, samples + 1) * dt
    xd = LinearXd(speed_m_s=speed_m_s, offset_m=gait.theta_start_m)
    sole = planar_transform(0.0, gait.nominal_foot_y_m(stance), 0.0)
    ik = StanceIK(model, tolerance=1e-9, max_iterations=50)
    joints = bent_knee_joints(model)
    qs, worst = [], 0.0
    for t in times:
        theta = gait.theta_start_m + speed_m_s * t
        h, _ = desired_outputs(gait, xd, stance, t, theta)
        # beyond [0, 1] evaluate the polynomial itself (desired_outputs clamps s)
        s = (theta - gait.theta_start_m) / gait.step_length_m
        h[1:] = gait.f(stance, s)
        result = ik.solve(h, stance, sole, joints)
        joints = result.joint_positions_rad
        worst = max(worst, result.residual)
        qs.append(result.q)
    q = np.array(qs)
    v = np.array([pin.difference(model.model, q[i - 1], q[i + 1]) / (2 * dt) for i in range(1, len(q) - 1)])
    a = np.array([(pin.difference(model.model, q[i], q[i + 1]) - pin.difference(model.model, q[i - 1], q[i])) / dt**2 for i in range(1, len(q) - 1)])
    return StepMotion(times[1:-1], q[1:-1], v, a, worst)


def _polygon_margin(point: np.ndarray, polygon: np.ndarray) -> float:
    """Signed distance from ``point`` to a convex-ish polygon's boundary (> 0 inside) [m]."""
    distances = []
    inside = False
    n = len(polygon)
    for i in range(n):
        a, b = polygon[i], polygon[(i + 1) % n]
        ab, ap = b - a, point - a
        t = np.clip(ap @ ab / (ab @ ab), 0.0, 1.0)
        distances.append(np.linalg.norm(point - (a + t * ab)))
        if (a[1] > point[1]) != (b[1] > point[1]):
            x_cross = a[0] + (point[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
            if point[0] < x_cross:
                inside = not inside
    distance = float(min(distances))
    return distance if inside else -distance


def contact_wrench(model: NaoModel, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> pin.Force:
    """World-frame wrench (about the world origin) the floor must apply to realise (q, v, a).

    With a free-flyer base, RNEA's first six entries are the wrench the base would need
    from outside; during single support the stance foot is the only outside contact.
    """
    return base_wrench(q, pin.rnea(model.model, model.data, q, v, a))


def base_wrench(q: np.ndarray, rnea_tau: np.ndarray) -> pin.Force:
    """The world-frame wrench of :func:`contact_wrench` from an RNEA result already at hand."""
    # RNEA does not refresh data.oMi of the free-flyer here: take the base pose from q
    return pin.XYZQUATToSE3(q[:7]).act(pin.Force(rnea_tau[:6]))


def zmp_in_world(wrench: pin.Force) -> np.ndarray:
    """(x, y) of the ZMP on the floor z = 0 for a world wrench about the origin [m]."""
    force, moment = wrench.linear, wrench.angular
    return np.array([-moment[1] / force[2], moment[0] / force[2]])


def check_gait(
    model: NaoModel,
    gait: Gait,
    speed_m_s: float = 0.04,
    thresholds: GaitThresholds | None = None,
    samples: int = 80,
) -> GaitCheckReport:
    """Run every feasibility check of one gait at ``speed_m_s`` (steps mirror, so one side suffices)."""
    thresholds = thresholds or GaitThresholds()
    stance = gait.stance
    motion = sample_step(model, gait, speed_m_s, samples, stance)
    joints = motion.q[:, 7:][:, model.q_index - 7]
    lower_gap = joints - model.lower_rad
    upper_gap = model.upper_rad - joints
    gaps = np.minimum(lower_gap, upper_gap)
    worst = np.unravel_index(np.argmin(gaps), gaps.shape)
    joint_speeds = motion.v[:, model.v_index]
    speed_ratio = float(np.max(np.abs(joint_speeds) / model.velocity_limit_rad_s))

    polygon = model.sole_outline(stance)
    sole = planar_transform(0.0, gait.nominal_foot_y_m(stance), 0.0)
    zmp_margins, normals, frictions, torques = [], [], [], []
    for q, v, a in zip(motion.q, motion.v, motion.a):
        # one inverse dynamics pass gives the floor's wrench and the motors' torques
        tau = pin.rnea(model.model, model.data, q, v, a).copy()
        wrench = base_wrench(q, tau)
        torques.append(stance_motor_torques(model, q, tau, stance))
        normals.append(wrench.linear[2])
        frictions.append(np.hypot(*wrench.linear[:2]) / max(wrench.linear[2], 1e-9))
        zmp = zmp_in_world(wrench) - sole[:2, 3]
        zmp_margins.append(_polygon_margin(zmp, polygon))

    position_residual, velocity_residual, impulse = impact_residuals(model, gait, speed_m_s, motion)
    joint_torques = step_torques(model, np.array(torques))
    peak_worst = max(joint_torques, key=lambda torque: torque.peak_ratio)
    rms_worst = max(joint_torques, key=lambda torque: torque.rms_ratio)
    report = GaitCheckReport(
        gait=gait.name,
        speed_m_s=speed_m_s,
        step_duration_s=gait.step_length_m / speed_m_s,
        step_length_m=gait.step_length_m,
        joint_limit_margin_rad=float(gaps[worst]),
        joint_limit_worst_joint=JOINT_NAMES[worst[1]],
        joint_speed_ratio=speed_ratio,
        zmp_margin_m=float(min(zmp_margins)),
        min_normal_force_n=float(min(normals)),
        max_friction_ratio=float(max(frictions)),
        ik_residual=motion.ik_residual,
        impact_position_residual=position_residual,
        impact_velocity_residual=velocity_residual,
        impact_impulse_n_s=impulse,
        torque_peak_ratio=peak_worst.peak_ratio,
        torque_peak_worst_joint=peak_worst.joint,
        torque_rms_ratio=rms_worst.rms_ratio,
        torque_rms_worst_joint=rms_worst.joint,
        joint_torques=joint_torques,
        thresholds=thresholds,
    )
    checks = [
        (
            report.joint_limit_margin_rad >= thresholds.joint_limit_margin_rad,
            f"joint-limit margin {report.joint_limit_margin_rad:.3f} rad at {report.joint_limit_worst_joint} < {thresholds.joint_limit_margin_rad} rad",
        ),
        (
            report.joint_speed_ratio <= thresholds.joint_speed_ratio,
            f"joint speed reaches {report.joint_speed_ratio:.2f} of its limit > {thresholds.joint_speed_ratio}",
        ),
        (report.min_normal_force_n > 0.0, f"stance foot lifts: normal force {report.min_normal_force_n:.2f} N"),
        (
            report.max_friction_ratio <= thresholds.friction_coefficient,
            f"stance foot slides: friction ratio {report.max_friction_ratio:.2f} > {thresholds.friction_coefficient}",
        ),
        (
            report.zmp_margin_m >= thresholds.zmp_margin_m,
            f"ZMP margin {report.zmp_margin_m * 1000:.1f} mm < {thresholds.zmp_margin_m * 1000:.1f} mm: the stance foot would tip",
        ),
        (
            report.torque_peak_ratio <= thresholds.torque_peak_ratio,
            f"{peak_worst.joint} torque peaks at {peak_worst.peak_nm:.2f} N m, {report.torque_peak_ratio:.2f} of its rated "
            f"{peak_worst.rated_nm:.3f} N m > {thresholds.torque_peak_ratio:.2f}",
        ),
        (
            report.torque_rms_ratio <= thresholds.torque_rms_ratio,
            f"{rms_worst.joint} torque RMS {rms_worst.stride_rms_nm:.2f} N m over a stride, {report.torque_rms_ratio:.2f} of its "
            f"continuous {rms_worst.continuous_nm:.3f} N m > {thresholds.torque_rms_ratio:.2f}",
        ),
        (report.ik_residual <= thresholds.ik_residual, f"IK cannot reach the outputs: residual {report.ik_residual:.2e}"),
        (
            report.impact_position_residual <= thresholds.impact_position_residual,
            f"impact invariance (position) residual {report.impact_position_residual:.2e} > {thresholds.impact_position_residual}",
        ),
        (
            report.impact_velocity_residual <= thresholds.impact_velocity_residual,
            f"impact invariance (velocity) residual {report.impact_velocity_residual:.2e} > {thresholds.impact_velocity_residual}",
        ),
    ]
    report.failures = [message for ok, message in checks if not ok]
    return report


def impact_residuals(model: NaoModel, gait: Gait, speed_m_s: float, motion: StepMotion) -> tuple[float, float, float]:
    """Residuals of the impact invariance condition (Eq. 13) at the end of ``motion``.

    The swing sole lands; the reset map (Eq. 9) gives the post-impact velocity; relabelled
    with the new stance foot, the outputs and their rates are compared with the next
    step's h_d and h_d' at s = 0.

    Returns:
        (position residual, velocity residual, impulse norm [N s]).
    """
    stance = gait.stance
    new_stance = OTHER_SIDE[stance]
    q_minus, v_minus = motion.q[-1], motion.v[-1]
    outputs = OutputMap(model)
    v_plus, impulse = reset_map(model, q_minus, v_minus, new_stance)
    h_plus, jacobian = outputs.values_and_jacobian(q_minus, new_stance)
    t_plus = float(motion.times_s[-1])
    xd = LinearXd(speed_m_s=speed_m_s, offset_m=gait.theta_start_m)
    new_stance_x = model.data.oMf[model.frame_id(SOLE_FRAMES[new_stance])].translation[0]
    theta_plus = h_plus[0] - new_stance_x
    h_desired, _ = desired_outputs(gait, xd, new_stance, t_plus, theta_plus)
    # x_d(t) continues across the impact; compare x_b with it like every other output
    position_error = h_plus - h_desired
    position_error[YAW_SW_INDEX] = wrap_angle(position_error[YAW_SW_INDEX])
    rate_actual = jacobian @ v_plus
    rate_desired = desired_output_rate(gait, xd, new_stance, t_plus, theta_plus, rate_actual[0])
    return float(np.max(np.abs(position_error))), float(np.max(np.abs(rate_actual - rate_desired))), float(np.linalg.norm(impulse[:3]))
