"""`nao-lab simulate`: the IK-adapted controller closed on the kinematic mock robot, or on
the MuJoCo physics NAO (``robot_name="mujoco"``).

The camera is not in this loop: a stand-in for it captures frames at the trial's camera rate
(``trial.camera_fps``), each showing both soles' true poses plus seeded noise, and hands each
to the estimator ``camera_delay_s`` after its capture, stamped with its capture time. As in
`nao-lab run-trial`, the estimator takes the sole of the stance foot the controller believes
in, whatever the truth is (a frame from before that foot landed is refused by the estimator).
Everything downstream (the base estimator, the controller, the robot interface) is the
trial's own code.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from nao_lab.clock import SimClock
from nao_lab.config import LoadedConfig
from nao_lab.control.position_controller import ControlOutput, PositionController, start_posture
from nao_lab.estimation.base_estimator import BaseEstimator, PlanarPose
from nao_lab.estimation.weight_shift import WeightShift
from nao_lab.math.rotations import planar_pose
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.params import robot_params
from nao_lab.robot.kinematic_mock import KinematicMockRobot
from nao_lab.trial.metrics import Foothold, walk_metrics
from nao_lab.trial.mock_robot import kinematic_mock_at_start
from nao_lab.trial.safety import StallWatchdog, UnmovedLandingWatch
from nao_lab.world import WorldState, WorldStateProvider

#: Capture to estimator: exposure, transfer and tag detection of a webcam frame [s].
CAMERA_DELAY_S = 0.05


class NoisyTruthFootObserver:
    """Foot poses as the truth plus Gaussian noise: a stand-in for the camera.

    Args:
        sigma_m: Position noise per axis [m].
        yaw_sigma_rad: Yaw noise [rad].
        seed: Seed.
    """

    def __init__(self, sigma_m: float, yaw_sigma_rad: float, seed: int):
        self.sigma_m = sigma_m
        self.yaw_sigma_rad = yaw_sigma_rad
        self._rng = np.random.default_rng(seed)

    def observe(self, world: WorldState, side: str) -> PlanarPose:
        """The ``side`` sole's pose as observed."""
        x, y, yaw = planar_pose(world.transform_sole_to_world(side))
        n = self._rng.normal(0.0, 1.0, 3)
        return PlanarPose(x + self.sigma_m * n[0], y + self.sigma_m * n[1], yaw + self.yaw_sigma_rad * n[2])


@dataclass(frozen=True)
class FootFrame:
    """One frame of the camera stand-in.

    Attributes:
        stamp_ns: Capture time [ns].
        feet: Each sole's observed pose.
    """

    stamp_ns: int
    feet: dict[str, PlanarPose]


class DelayedFootCamera:
    """Frames of both feet at a fixed rate, each usable a fixed delay after its capture.

    Args:
        robot: The simulated robot, whose true world state the frames show.
        observer: Turns a true sole pose into an observed one.
        frame_period_ns: Time between captures [ns].
        delay_ns: Capture to use [ns].
        start_ns: The first capture [ns].
    """

    def __init__(self, robot: WorldStateProvider, observer: NoisyTruthFootObserver, frame_period_ns: int, delay_ns: int, start_ns: int):
        self.robot = robot
        self.observer = observer
        self.frame_period_ns = frame_period_ns
        self.delay_ns = delay_ns
        self._next_capture_ns = start_ns
        self._in_flight: list[FootFrame] = []

    def run_until(self, clock: SimClock, end_ns: int) -> None:
        """Advance ``clock`` to ``end_ns``, capturing every frame due on the way, at its instant."""
        while self._next_capture_ns <= end_ns:
            clock.advance_ns(self._next_capture_ns - clock.now_ns())
            truth = self.robot.world_state()
            feet = {side: self.observer.observe(truth, side) for side in ("left", "right")}
            self._in_flight.append(FootFrame(truth.stamp_ns, feet))
            self._next_capture_ns += self.frame_period_ns
        clock.advance_ns(end_ns - clock.now_ns())

    def newest_ready(self, now_ns: int) -> FootFrame | None:
        """The newest frame usable at ``now_ns`` (older ready ones are dropped, as a trial
        reads only its camera's latest frame), or None."""
        ready = [frame for frame in self._in_flight if frame.stamp_ns + self.delay_ns <= now_ns]
        if not ready:
            return None
        self._in_flight = [frame for frame in self._in_flight if frame.stamp_ns + self.delay_ns > now_ns]
        return ready[-1]


@dataclass
class SimulationResult:
    """A simulated walk: time series, footholds, metrics.

    Attributes:
        times_s: Tick times since the start [s].
        x_base_m, y_base_m: True base position [m].
        x_base_estimate_m, y_base_estimate_m: Estimated base position [m].
        x_desired_m, y_desired_m: x_d(t) and the desired y_b [m].
        footholds: True landings.
        outputs: The controller's output of each tick.
        metrics: The metric dictionary (trial.metrics.walk_metrics).
        open_loop: Whether the run was the open-loop baseline.
    """

    times_s: np.ndarray
    x_base_m: np.ndarray
    y_base_m: np.ndarray
    x_base_estimate_m: np.ndarray
    y_base_estimate_m: np.ndarray
    x_desired_m: np.ndarray
    y_desired_m: np.ndarray
    footholds: list[Foothold]
    outputs: list[ControlOutput] = field(repr=False)
    metrics: dict
    open_loop: bool


def run_simulation(
    loaded: LoadedConfig,
    duration_s: float | None = None,
    open_loop: bool = False,
    seed: int | None = None,
    progress: Callable[[float], None] | None = None,
    camera_delay_s: float = CAMERA_DELAY_S,
    robot_name: str = "kinematic",
) -> SimulationResult:
    """Walk the kinematic mock (or the physics NAO) under the IK-adapted controller.

    Args:
        loaded: The experiment config.
        duration_s: Run length [s]; the config's when None.
        open_loop: Run the open-loop baseline.
        seed: Seed of the mock's body, every disturbance and noise; the config's when None.
        progress: Called with the fraction done, now and then.
        camera_delay_s: From a frame's capture to its use by the estimator [s].
        robot_name: "kinematic" (the mock) or "mujoco" (the physics NAO, built from the
            config's ``mujoco`` section; the walk ends early when it falls).
    """
    cfg = loaded.config
    duration_s = cfg.simulate.duration_s if duration_s is None else duration_s
    seed = cfg.simulate.seed if seed is None else seed
    params = robot_params(cfg.robot.version)
    gait, xd = loaded.gait, loaded.xd
    controller_config = loaded.controller_config(open_loop)

    # the controller, the estimator and the robot each own a model: pinocchio data is per user
    planner_model = NaoModel(params)
    joints0, stance_pose0 = start_posture(planner_model, gait, xd, cfg.initial_error_m, gait.stance)
    clock = SimClock()
    if robot_name == "mujoco":
        from nao_lab.trial.physics_robot import physics_robot

        robot = physics_robot(loaded, clock, seed, joints0, gait.stance, stance_pose0, duration_s=duration_s)
    else:
        robot = kinematic_mock_at_start(loaded, clock, seed)
    controller = PositionController(planner_model, gait, xd, controller_config, gait.stance, stance_pose0, joints0)
    estimator = BaseEstimator(
        NaoModel(params),
        gait.stance,
        PlanarPose(*planar_pose(stance_pose0)),
        start_ns=clock.now_ns(),
        tilt_deadband_rad=loaded.tip_deadband_rad,
        landing_offset_steps=cfg.trial.landing_offset_steps,
        landing_settle_s=cfg.trial.landing_settle_s,
    )
    observer = NoisyTruthFootObserver(cfg.simulate.foot_estimate_sigma_m, math.radians(cfg.simulate.foot_estimate_yaw_sigma_deg), seed + 1)
    camera = DelayedFootCamera(robot, observer, int(round(1e9 / cfg.trial.camera_fps)), int(round(camera_delay_s * 1e9)), clock.now_ns())

    period_ns = int(round(1e9 / controller_config.rate_hz))
    ticks = int(math.floor(duration_s * controller_config.rate_hz)) + 1
    series = {k: np.empty(ticks) for k in ("t", "xb", "yb", "xe", "ye", "xd", "yd")}
    outputs: list[ControlOutput] = []
    # a robot without a landing record (the physics NAO): a landing is a change of its true stance
    true_landings: list[Foothold] = []
    true_stance = gait.stance
    fell = False
    stall = None  # the walk stopped walking (see StallWatchdog)
    max_gap_s = loaded.max_step_gap_s(duration_s)
    watchdog = StallWatchdog(max_gap_s) if max_gap_s is not None else None
    # a landing counts once the feet's pressure showed the weight moved, as in run-trial
    weight_shift = WeightShift(cfg.naoqi.fsr_contact_kg, cfg.naoqi.fsr_release_kg, cfg.naoqi.fsr_min_total_kg)
    unmoved = UnmovedLandingWatch(cfg.trial.max_unmoved_landing_s)
    needs_weight_shift = cfg.trial.landing_needs_weight_shift and robot.capabilities.foot_contact
    with robot:
        for k in range(ticks):
            t_s = k * period_ns * 1e-9
            frame = camera.newest_ready(clock.now_ns())
            joint_state = robot.read()
            truth = robot.world_state()
            if truth.stance != true_stance:
                true_stance = truth.stance
                x, y, yaw = planar_pose(truth.transform_sole_to_world(true_stance))
                true_landings.append(Foothold(k * period_ns * 1e-9, true_stance, x, y, yaw, gait.nominal_foot_y_m(true_stance)))
            if any(event.kind in ("falling", "fallen") for event in robot.events()):
                fell = True
                ticks = k
                break
            seen = None if frame is None else frame.feet[estimator.stance]
            estimate = estimator.update(
                joint_state.stamp_ns, joint_state.positions_rad, seen, None if frame is None else frame.stamp_ns, joint_state.torso_angles_rad
            )
            pressure = weight_shift.update(controller.stance, joint_state.foot_weight_kg)
            output = controller.step(
                t_s,
                joint_state.positions_rad,
                estimate.transform_stance_sole_to_world,
                float(estimate.position_base_in_world[0]),
                tipped_stance_pose=estimate.transform_tipped_sole_to_world,
                weight_moved=pressure.weight_moved if needs_weight_shift else None,
            )
            _, stall = unmoved.check(t_s, output.step_index, output.stance, output.landing_refused, pressure.foot_weight_kg, joint_state.stamp_ns)
            if output.switched:
                weight_shift.landed()
                estimator.switch_stance(output.stance)
            robot.command(robot.joint_names, output.joint_targets_rad)
            outputs.append(output)
            if stall is None and watchdog is not None:
                stall = watchdog.check(t_s, output.step_index, output.s, joint_state.stamp_ns)
            series["t"][k] = t_s
            series["xb"][k], series["yb"][k] = truth.transform_torso_to_world[:2, 3]
            series["xe"][k], series["ye"][k] = estimate.position_base_in_world[:2]
            series["xd"][k], series["yd"][k] = output.h_desired[0], output.h_desired[1]
            camera.run_until(clock, clock.start_ns + (k + 1) * period_ns)
            if stall is not None:
                ticks = k + 1
                break
            if progress is not None and k % 25 == 0:
                progress(k / ticks)
    if progress is not None:
        progress(1.0)

    start_ns = clock.start_ns
    footholds = (
        [
            Foothold((landing.stamp_ns - start_ns) * 1e-9, landing.side, landing.x_m, landing.y_m, landing.yaw_rad, gait.nominal_foot_y_m(landing.side))
            for landing in robot.landings
        ]
        if isinstance(robot, KinematicMockRobot)
        else true_landings
    )
    series = {key: values[:ticks] for key, values in series.items()}
    estimate_error_m = np.hypot(series["xe"] - series["xb"], series["ye"] - series["yb"])
    metrics = walk_metrics(
        series["t"],
        series["xb"],
        series["xd"],
        series["yb"],
        series["yd"],
        footholds,
        fell=fell,
        aborted=fell or stall is not None,
        planned_duration_s=duration_s,
        estimate_error_m=estimate_error_m,
    )
    metrics["abort_reason"] = "fell" if fell else (None if stall is None else stall.reason)
    metrics["abort_message"] = None if stall is None else stall.message
    metrics["refused_landings"] = unmoved.refused_steps
    return SimulationResult(
        times_s=series["t"],
        x_base_m=series["xb"],
        y_base_m=series["yb"],
        x_base_estimate_m=series["xe"],
        y_base_estimate_m=series["ye"],
        x_desired_m=series["xd"],
        y_desired_m=series["yd"],
        footholds=footholds,
        outputs=outputs,
        metrics=metrics,
        open_loop=open_loop,
    )
