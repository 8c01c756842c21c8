"""`nao-lab simulate --model full-order`: Eq. (15) on the paper's hybrid full-order model.

The plant (:class:`nao_lab.sim.integrator.HybridIntegrator` on its own NaoModel) and the
controller (:class:`nao_lab.control.torque_controller.TorqueController` on another) share
the parameter table, as the paper's MATLAB simulation does. The walk starts from the
gait's start-of-step posture with x_b(0) = x_d(0) + ``initial_error_m`` and the velocity
that makes y'(0) = 0, so the initial error is the 1 cm of x_b alone.

What it reports: the tracking metrics (:func:`nao_lab.trial.metrics.walk_metrics`); the
post-impact error norms |x(T_k+)| and their step-to-step ratios (the paper's condition B,
observed, against the run's float64 floor: :func:`numerical_floor`); the stance sole's drift from where it landed; the impacts' energy and landing
sole velocity; the peak motor torques against NAO's limits; and the analytic conditions of
:func:`nao_lab.control.stability.stability_report`.

With a torque limit (``rated``: the URDF's efforts; ``stall``: the motors' stall torques
through the gearbox; the physics NAO's current limits, :meth:`ServoSettings.torque_limit_nm`)
the controller's torques are saturated at it. Eq. (15) then no longer linearises the outputs
while a motor saturates: the analytic conditions are about the unsaturated law, and whether
the walk still meets condition B, and still tracks, is what the run shows.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nao_lab.config import LoadedConfig
from nao_lab.control.position_controller import start_posture
from nao_lab.control.stability import StabilityReport, disturbance_gain_s, stability_report
from nao_lab.control.torque_controller import Gains, TorqueController, TrackingError
from nao_lab.errors import ConfigError
from nao_lab.model.joints import OTHER_SIDE
from nao_lab.model.mjcf import ServoSettings
from nao_lab.model.nao_model import SOLE_FRAMES, TORSO_FRAME, NaoModel
from nao_lab.model.params import RobotParams, robot_params
from nao_lab.sim.full_order import MOTOR_NAMES, FullOrderModel
from nao_lab.sim.integrator import HybridIntegrator, HybridState, Landing, Trace
from nao_lab.trial.metrics import Foothold, walk_metrics

#: Runge-Kutta step of the full-order simulation [s]: at order 8, 8 ms keeps the truncation
#: below the float64 floor of |x| and the run about as fast as real time
#: (tools/bench_full_order.py measures both; at 10 ms the truncation shows, ~3e-13).
DEFAULT_STEP_S = 8e-3
#: Time between the samples the run keeps, and logs [s].
RECORD_PERIOD_S = 0.01
#: The robot backend its log names (metadata 'robot' and the run's settings): no closed loop made it.
FULL_ORDER_BACKEND = "full-order"
#: ``simulate --model full-order --torque-limit``: no saturation (the paper's Eq. 15), or the
#: torques saturated at the physics NAO's current limits of that name.
TORQUE_LIMIT_CHOICES = ("none", "rated", "stall")
#: A walk "tracks" when its final |x_b - x_d| is within this [m] (the 1 cm start error halved).
TRACKED_FINAL_ERROR_M = 0.005


def motor_torque_limits_nm(params: RobotParams, limit: str, gearbox_efficiency: float) -> np.ndarray:
    """The motors' torque limits [N m], MOTOR_NAMES order: those of the physics NAO's servos
    at stiffness 1 (``limit`` "rated" or "stall"; "none" reports against "rated")."""
    servo = ServoSettings(torque_limit="rated" if limit == "none" else limit, gearbox_efficiency=gearbox_efficiency)
    return np.array([servo.torque_limit_nm(params.joint(name)) for name in MOTOR_NAMES])


class SaturatedLaw:
    """A torque law whose torques are clamped at ``limits_nm``; it keeps the largest share of
    its limit each motor was asked for (the unsaturated demand).

    Args:
        law: The torque law (Eq. 15).
        limits_nm: Per motor [N m], MOTOR_NAMES order.
    """

    def __init__(self, law, limits_nm: np.ndarray):
        self.law = law
        self.limits_nm = np.asarray(limits_nm, dtype=float)
        self.peak_demand_ratio = np.zeros(len(self.limits_nm))

    def __call__(self, t_s: float, q: np.ndarray, v: np.ndarray, stance: str, stance_x_m: float) -> np.ndarray:
        demanded = self.law(t_s, q, v, stance, stance_x_m)
        self.peak_demand_ratio = np.maximum(self.peak_demand_ratio, np.abs(demanded) / self.limits_nm)
        return np.clip(demanded, -self.limits_nm, self.limits_nm)


@dataclass
class FullOrderResult:
    """A full-order walk and its figures.

    Attributes:
        times_s, x_base_m, y_base_m, x_desired_m, y_desired_m: Per sample.
        error_norms: |x(t)| per sample.
        footholds: The landings.
        post_impact_error_norms: |x(T_k+)| per landing.
        post_impact_ratios: |x(T_k+)| / |x(T_(k-1)+)| (the first against |x(0)|).
        condition_b: The sequence against condition B and the run's numerical floor.
        stance_drift_m: Largest distance of a stance sole from where it landed [m].
        energy_gain_j: Largest kinetic-energy change at an impact (<= 0 expected) [J].
        landing_sole_twist: Largest landed-sole twist norm after an impact.
        peak_torques_nm: max |u| per motor [N m] (MOTOR_NAMES order).
        walking_peak_torques_nm: The same after the first landing (the 1 cm transient over).
        torque_limits_nm: NAO's limits per motor [N m] (the ``torque_limit``'s; "none": rated).
        torque_limit: "none" (Eq. 15 unsaturated), "rated" or "stall": the limit the torques
            were saturated at.
        saturated_share: Share of the samples each motor spent at its limit (MOTOR_NAMES
            order; zeros without a limit).
        last_saturated_s: The last sample at which a motor was at its limit [s] (None: never).
        peak_demand_ratio: The largest |u| Eq. (15) asked of each motor over its limit (with
            a limit: before the clamp; None when the walk broke off, its end asking the divergence's).
        tracked: Whether the walk ended within TRACKED_FINAL_ERROR_M of x_d(t), finite.
        metrics: walk_metrics of the run.
        trace: The integration's samples (for the log).
        errors: The output error at each sample (for the log).
        stability: The analytic conditions (None when not asked for).
        wall_s: Wall time of the integration [s].
        evaluations: Dynamics evaluations.
        failures: Conditions that failed, each named.
    """

    times_s: np.ndarray
    x_base_m: np.ndarray
    y_base_m: np.ndarray
    x_desired_m: np.ndarray
    y_desired_m: np.ndarray
    error_norms: np.ndarray
    footholds: list[Foothold]
    post_impact_error_norms: list[float]
    post_impact_ratios: list[float]
    condition_b: ConditionBObservation
    stance_drift_m: float
    energy_gain_j: float
    landing_sole_twist: float
    peak_torques_nm: np.ndarray
    walking_peak_torques_nm: np.ndarray
    torque_limits_nm: np.ndarray
    metrics: dict
    stability: StabilityReport | None
    wall_s: float
    evaluations: int
    failures: list[str] = field(default_factory=list)
    torque_limit: str = "none"
    saturated_share: np.ndarray = field(default_factory=lambda: np.zeros(0))
    last_saturated_s: float | None = None
    peak_demand_ratio: np.ndarray | None = None
    tracked: bool = True
    trace: Trace | None = field(default=None, repr=False)
    errors: list[TrackingError] = field(default_factory=list, repr=False)

    @property
    def condition_b_observed(self) -> bool:
        """Whether the post-impact errors met condition B down to the numerical floor."""
        return self.condition_b.holds

    def summary(self) -> dict:
        """A JSON-ready mapping of every figure."""
        worst = int(np.argmax(self.peak_torques_nm / self.torque_limits_nm))
        return dict(
            self.metrics,
            model="full-order",
            post_impact_error_norms=self.post_impact_error_norms,
            post_impact_ratios=self.post_impact_ratios,
            condition_b_observed=self.condition_b_observed,
            condition_b_observation=self.condition_b.text,
            numerical_floor=self.condition_b.floor,
            numerical_floor_step=self.condition_b.floor_step,
            stance_drift_m=self.stance_drift_m,
            impact_energy_gain_j=self.energy_gain_j,
            landing_sole_twist_after_impact=self.landing_sole_twist,
            peak_torques_nm=dict(zip(MOTOR_NAMES, self.peak_torques_nm.round(4).tolist())),
            torque_limits_nm=dict(zip(MOTOR_NAMES, self.torque_limits_nm.tolist())),
            worst_torque_motor=MOTOR_NAMES[worst],
            worst_torque_ratio=float(self.peak_torques_nm[worst] / self.torque_limits_nm[worst]),
            worst_torque_ratio_after_first_step=float(np.max(self.walking_peak_torques_nm / self.torque_limits_nm)),
            torque_limit=self.torque_limit,
            peak_demand_ratios=None if self.peak_demand_ratio is None else dict(zip(MOTOR_NAMES, self.peak_demand_ratio.round(3).tolist())),
            saturated_share=dict(zip(MOTOR_NAMES, self.saturated_share.round(4).tolist())),
            saturated=bool(self.last_saturated_s is not None),
            last_saturated_s=self.last_saturated_s,
            conditions_hold=not self.failures,
            tracked=self.tracked,
            broke_off_s=None if self.trace is None else self.trace.broke_off_s,
            stability=None if self.stability is None else self.stability.to_dict(),
            wall_s=self.wall_s,
            realtime_factor=self.metrics["duration_s"] / self.wall_s if self.wall_s > 0 else None,
            evaluations=self.evaluations,
            failures=self.failures,
        )


@dataclass(frozen=True)
class ConditionBObservation:
    """The post-impact errors |x(T_k+)| against condition B (V+ strictly decreasing).

    Attributes:
        holds: They decreased strictly step after step until one was below ``floor``, and
            every later one stayed below it.
        floor: F, the float64 floor of |x| (:func:`numerical_floor`).
        floor_step: K, the first step below F (None when none was).
        failed_step: The step that broke it (None when it holds).
        text: What happened, in one sentence.
    """

    holds: bool
    floor: float
    floor_step: int | None
    failed_step: int | None
    text: str


def observe_condition_b(norms: list[float], initial_norm: float, floor: float) -> ConditionBObservation:
    """Condition B on the measured |x(T_k+)| (steps counted from 1), |x(0)| before them.

    Below the floor the values are rounding, whose step-to-step order means nothing; a value
    back above it is a failure, as is any rise before it.
    """
    previous, previous_name = initial_norm, "|x(0)|"
    floor_step = None
    for step, norm in enumerate(norms, start=1):
        if floor_step is not None:
            if norm >= floor:
                text = f"strictly decreasing until the numerical floor {floor:.1e} at step {floor_step}, then above it at step {step} ({norm:.2e})"
                return ConditionBObservation(False, floor, floor_step, step, text)
            continue
        if norm >= previous:
            text = f"not decreasing at step {step}: |x(T_{step}+)| = {norm:.2e} >= {previous_name} = {previous:.2e} (numerical floor {floor:.1e})"
            return ConditionBObservation(False, floor, None, step, text)
        if norm < floor:
            floor_step = step
        previous, previous_name = norm, f"|x(T_{step}+)|"
    if not norms:
        text = "no impact to observe"
    elif floor_step is None:
        text = f"strictly decreasing over all {len(norms)} steps, above the numerical floor {floor:.1e}"
    elif floor_step == len(norms):
        text = f"strictly decreasing until the numerical floor {floor:.1e} at step {floor_step}, the last"
    else:
        text = f"strictly decreasing until the numerical floor {floor:.1e} at step {floor_step}, then at the floor"
    return ConditionBObservation(True, floor, floor_step, None, text)


def numerical_floor(controller: TorqueController, plant: FullOrderModel, landing: Landing, stance_x_m: float, disturbance_gain: float) -> float:
    """F: the |x| that float64 rounding alone can hold the closed loop at, before ``landing``.

    Each evaluation of the output accelerations y'' = ∂h/∂q M^-1 (B u + J^T F - c) + ...
    sums n_v = 30 products per row; its rounding is at most n_v eps |∂h/∂q M^-1| (|B u| +
    |J^T F| + |c|) componentwise (Higham, Accuracy and Stability of Numerical Algorithms,
    Section 3.5). The loop turns a persistent y'' disturbance δ into |x| <= G δ, G =
    ∫|e^(At) [0; I]| dt (:func:`nao_lab.control.stability.disturbance_gain_s`). The 1/M of
    NAO's light links (up to 3e4) makes this ~1e-12 at the paper's gains: the walk's own
    floor, measured, sits 10-50 times lower; the impact adds nothing measurable.

    Args:
        controller, plant: The run's.
        landing: The impact; the floor is taken at its pre-impact state.
        stance_x_m: x_st of the step the landing ends [m].
        disturbance_gain: G [s].
    """
    stance = OTHER_SIDE[landing.side]
    torques = controller.torques(landing.t_s, landing.q, landing.v_minus, stance, stance_x_m)
    dynamics = plant.dynamics(landing.q, landing.v_minus, stance)
    forces = np.abs(dynamics.generalised_torque(torques)) + np.abs(dynamics.constraint_jacobian.T @ dynamics.constraint_force(torques)) + np.abs(dynamics.bias)
    output_inverse_inertia = controller.output_jacobian(landing.t_s, landing.q, stance, stance_x_m) @ dynamics.inertia_inverse
    rounding = plant.model.nv * np.finfo(float).eps * float(np.linalg.norm(np.abs(output_inverse_inertia) @ forces))
    return disturbance_gain * rounding


def initial_state(controller: TorqueController, plant: FullOrderModel, loaded: LoadedConfig) -> HybridState:
    """The start: x_b(0) = x_d(0) + initial_error_m on the gait's first posture, y'(0) = 0."""
    gait, xd = loaded.gait, loaded.xd
    model = plant.model
    joints, stance_pose = start_posture(model, gait, xd, loaded.config.initial_error_m, gait.stance)
    q = model.configuration_from_stance(gait.stance, stance_pose, joints)
    v = controller.orbit_velocity(0.0, q, gait.stance, float(stance_pose[0, 3]))
    model.forward_kinematics(q)
    return HybridState(0.0, q, v, gait.stance, plant.sole_pose(gait.stance))


def run_full_order_simulation(
    loaded: LoadedConfig,
    duration_s: float | None = None,
    gains: Gains | None = None,
    dt_s: float = DEFAULT_STEP_S,
    progress: Callable[[float], None] | None = None,
    analyse: bool = True,
    torque_limit: str = "none",
) -> FullOrderResult:
    """Walk the full-order model under Eq. (15).

    Args:
        loaded: The experiment config (gait, x_d, initial error, robot version).
        duration_s: Run length [s]; the config's simulate.duration_s when None.
        gains: Kp, Kd; the paper's when None.
        dt_s: RK4 step [s].
        progress: Called with the fraction done, now and then.
        analyse: Also compute the analytic conditions (stability_report).
        torque_limit: One of TORQUE_LIMIT_CHOICES: the torques saturated at the physics
            NAO's limits of that name ("none": not saturated).

    Raises:
        ConfigError: ``torque_limit`` is not one of TORQUE_LIMIT_CHOICES.
    """
    if torque_limit not in TORQUE_LIMIT_CHOICES:
        raise ConfigError(f"torque limit must be one of {', '.join(TORQUE_LIMIT_CHOICES)}, got {torque_limit!r}", field="--torque-limit")
    gains = gains or Gains()
    duration_s = loaded.config.simulate.duration_s if duration_s is None else duration_s
    params = robot_params(loaded.config.robot.version)
    gait, xd = loaded.gait, loaded.xd
    controller = TorqueController(NaoModel(params), gait, xd, gains)
    plant = FullOrderModel(NaoModel(params))
    state = initial_state(controller, plant, loaded)
    limits = motor_torque_limits_nm(params, torque_limit, loaded.config.mujoco.gearbox_efficiency)
    law = controller if torque_limit == "none" else SaturatedLaw(controller, limits)
    integrator = HybridIntegrator(plant, gait, law, dt_s=dt_s)
    record_every = max(1, int(round(RECORD_PERIOD_S / dt_s)))
    started = time.perf_counter()
    trace = integrator.run(state, duration_s, record_every=record_every, progress=progress)
    wall = time.perf_counter() - started

    times = np.array(trace.times_s)
    errors = [controller.tracking_error(t, q, v, st, xs) for t, q, v, st, xs in zip(trace.times_s, trace.q, trace.v, trace.stance, trace.stance_x_m)]
    x_base = np.array([q[0] for q in trace.q])
    y_base = np.array([q[1] for q in trace.q])
    x_desired = np.array([e.h_desired[0] for e in errors])
    y_desired = np.array([e.h_desired[1] for e in errors])
    norms = np.array([np.linalg.norm(e.state) for e in errors])

    footholds, post_norms, floors = [], [], []
    gain = disturbance_gain_s(gains)
    model = plant.model
    for landing in trace.landings:
        model.forward_kinematics(landing.q)
        # the step that ends here stood where its sole still is (held to ~1e-12 m)
        ending_stance_x = float(model.data.oMf[model.frame_id(SOLE_FRAMES[OTHER_SIDE[landing.side]])].translation[0])
        sole = model.data.oMf[model.frame_id(SOLE_FRAMES[landing.side])]
        yaw = float(np.arctan2(sole.rotation[1, 0], sole.rotation[0, 0]))
        footholds.append(Foothold(landing.t_s, landing.side, float(sole.translation[0]), float(sole.translation[1]), yaw, gait.nominal_foot_y_m(landing.side)))
        after = controller.tracking_error(landing.t_s, landing.q, landing.v_plus, landing.side, float(sole.translation[0]))
        post_norms.append(float(np.linalg.norm(after.state)))
        floors.append(numerical_floor(controller, plant, landing, ending_stance_x, gain))
    previous = [norms[0]] + post_norms[:-1]
    ratios = [float(a / b) if b > 0 else float("inf") for a, b in zip(post_norms, previous)]
    observed = observe_condition_b(post_norms, float(norms[0]), max(floors, default=0.0))

    torques = np.abs(np.array(trace.torques_nm))
    # a sample at its limit (the clamp returns the limit itself)
    at_limit = torques >= limits * (1.0 - 1e-12) if torque_limit != "none" else np.zeros_like(torques, dtype=bool)
    saturated_samples = np.flatnonzero(at_limit.any(axis=1))
    broke_off = trace.broke_off_s is not None
    metrics = walk_metrics(times, x_base, x_desired, y_base, y_desired, footholds, aborted=broke_off, planned_duration_s=duration_s)
    final_error_m = float(metrics["final_x_error_m"])
    tracked = not broke_off and bool(np.all(np.isfinite(norms)) and np.isfinite(final_error_m) and abs(final_error_m) <= TRACKED_FINAL_ERROR_M)
    report = stability_report(NaoModel(params), gait, xd, gains) if analyse else None
    if broke_off:  # its end asked for the divergence's torques: nothing to report
        demand = None
    elif isinstance(law, SaturatedLaw):
        demand = law.peak_demand_ratio
    else:
        demand = torques.max(axis=0) / limits
    result = FullOrderResult(
        times_s=times,
        x_base_m=x_base,
        y_base_m=y_base,
        x_desired_m=x_desired,
        y_desired_m=y_desired,
        error_norms=norms,
        footholds=footholds,
        post_impact_error_norms=post_norms,
        post_impact_ratios=ratios,
        condition_b=observed,
        stance_drift_m=float(max(trace.anchor_drift_m)),
        energy_gain_j=float(max((landing.kinetic_energy_plus_j - landing.kinetic_energy_minus_j for landing in trace.landings), default=0.0)),
        landing_sole_twist=float(max((landing.landing_sole_twist for landing in trace.landings), default=0.0)),
        peak_torques_nm=torques.max(axis=0),
        torque_limits_nm=limits,
        walking_peak_torques_nm=torques[times >= (trace.landings[0].t_s if trace.landings else times[-1])].max(axis=0),
        metrics=metrics,
        stability=report,
        wall_s=wall,
        evaluations=trace.evaluations,
        trace=trace,
        errors=errors,
        torque_limit=torque_limit,
        saturated_share=at_limit.mean(axis=0),
        last_saturated_s=float(times[saturated_samples[-1]]) if len(saturated_samples) else None,
        peak_demand_ratio=demand,
        tracked=tracked,
    )
    if report is not None:
        result.failures.extend(report.failures)
    if not observed.holds:
        result.failures.append(f"condition B (observed): {observed.text}")
    if broke_off:
        result.failures.append(f"the walk broke off at {trace.broke_off_s:.2f} s: the model's dynamics turned singular (it left the domain it holds in)")
    elif not np.all(np.isfinite(norms)):
        result.failures.append("the simulation diverged (non-finite state)")
    elif not tracked:
        result.failures.append(f"did not track: the walk ended {1e3 * final_error_m:+.1f} mm from x_d(t) (limit {1e3 * TRACKED_FINAL_ERROR_M:.0f} mm)")
    return result


def record_full_order_log(path: str | Path, loaded: LoadedConfig, result: FullOrderResult, gains: Gains) -> Path:
    """The walk as a trial log that ``nao-lab replay`` reads: per sample (the log's "tick", every
    RECORD_PERIOD_S) h_d, h_c, the error, θ and s, the state the controller used as p_b, the
    true poses and the joints; the steps as events; the config and gait attached.

    The clock of the log is the simulation's, from the moment the log was made.
    """
    import json

    from nao_lab.log import schemas
    from nao_lab.log.recorder import Recorder
    from nao_lab.model.joints import JOINT_NAMES
    from nao_lab.model.output_names import OUTPUT_NAMES
    from nao_lab.trial.factory import git_commit, software_versions
    from nao_lab.world import WorldState

    trace = result.trace
    if trace is None:
        raise ValueError("the result holds no trace to log")
    path = Path(path)
    start_ns = time.time_ns()
    duration_s = float(result.times_s[-1]) if len(result.times_s) else 0.0
    rate_hz = 1.0 / RECORD_PERIOD_S
    resolved = loaded.config.model_dump(mode="json")
    resolved["_run"] = {
        "robot": FULL_ORDER_BACKEND,
        "camera": None,
        "duration_s": duration_s,
        "open_loop": False,
        "seed": None,
        "realtime": False,
        "rate_hz": rate_hz,
        "kp": gains.kp,
        "kd": gains.kd,
    }
    metadata = {
        "config": {"resolved_json": json.dumps(resolved, sort_keys=True), "path": str(loaded.path), "name": loaded.config.name},
        "gains": {"torque_controller": json.dumps({"kp": gains.kp, "kd": gains.kd})},
        "robot": {"backend": FULL_ORDER_BACKEND, "body_id": "full-order model", "version": "nao-lab hybrid model (Section II)"},
        "software": dict(software_versions(), git_commit=git_commit()),
    }
    attachments = [("config.yaml", "application/yaml", Path(loaded.path).read_bytes())]
    if loaded.gait.source is not None:
        attachments.append(("gait.yaml", "application/yaml", Path(loaded.gait.source).read_bytes()))
    model = NaoModel(robot_params(loaded.config.robot.version))
    landings = iter(trace.landings)
    landing = next(landings, None)
    step = 0
    with Recorder(path, metadata=metadata, attachments=attachments) as recorder:
        recorder.wait_when_full = True  # simulated time: nothing is dropped
        recorder.record(schemas.EVENTS_TOPIC, start_ns, schemas.log_event(start_ns, "INFO", f"trial started: {duration_s:.1f} s at {rate_hz:.0f} Hz"))
        for k, (t_s, q, stance, error) in enumerate(zip(trace.times_s, trace.q, trace.stance, result.errors)):
            stamp = start_ns + int(round(t_s * 1e9))
            while landing is not None and landing.t_s <= t_s:
                step += 1
                recorder.record(
                    schemas.EVENTS_TOPIC,
                    stamp,
                    schemas.log_event(stamp, "INFO", schemas.step_event_text(step, landing.side), name=schemas.step_event_name(step, landing.side)),
                )
                landing = next(landings, None)
            model.forward_kinematics(q)
            torso, left, right = (model.frame_transform(name) for name in (TORSO_FRAME, SOLE_FRAMES["left"], SOLE_FRAMES["right"]))
            truth = WorldState(stamp, torso, left, right, stance)
            yaw = float(np.arctan2(torso[1, 0], torso[0, 0]))
            recorder.record("/estimate/base", stamp, schemas.base_estimate(stamp, torso[:3, 3], yaw, stance, "state", 0.0))
            recorder.record("/control/desired", stamp, schemas.control_outputs(stamp, OUTPUT_NAMES, error.h_desired))
            recorder.record("/control/actual", stamp, schemas.control_outputs(stamp, OUTPUT_NAMES, error.h_actual))
            recorder.record("/control/error", stamp, schemas.control_error(stamp, OUTPUT_NAMES, -error.y, float(q[0]), float(error.h_desired[0])))
            recorder.record("/control/phase", stamp, schemas.phase(stamp, error.theta_m, error.s, stance, step, "state"))
            recorder.record("/control/status", stamp, schemas.control_status(stamp, k, 0, 0.0, True, 0.0, 0.0, 0))
            recorder.record(
                "/robot/joint_states",
                stamp,
                {"timestamp": schemas.timestamp(stamp), "names": list(JOINT_NAMES), "positions_rad": [float(v) for v in model.joint_positions(q)]},
            )
            recorder.record("/sim/ground_truth", stamp, schemas.ground_truth(truth))
            recorder.record(schemas.TF_TOPIC, stamp, schemas.world_transforms(truth))
        end = start_ns + int(round(duration_s * 1e9))
        recorder.record(
            schemas.RESULT_TOPIC, end, schemas.trial_result(end, len(trace.times_s), 0, 0, 0, 0, result.summary()["realtime_factor"], False, None, None)
        )
        recorder.record(schemas.EVENTS_TOPIC, end, schemas.log_event(end, "INFO", "trial ended"))
    return path
