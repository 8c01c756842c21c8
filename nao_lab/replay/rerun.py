"""A tick-exact re-run of a logged trial through the current estimator and controller.

Each tick of the log is fed again, in order, with exactly what the trial's loop gave them
(:meth:`nao_lab.trial.runner.TrialRunner._tick`): the sightings of the stance sole in the
frames that tick used (/vision/detections with its ``tick_index``), the joint reading
(/robot/joint_states at the tick's stamp), the foot pressure totals (/robot/body_sensors)
on a robot that lands on them, and the tick's time on the trial's clock (/control/status).
Nothing is recomputed from ground truth. Every joint target, h_d and θ is then compared
with the logged one.

Under the trial's own config (rebuilt from the log: its resolved settings and its attached
gait), the code that ran the trial reproduces every target bit for bit, so any difference
is a change of the code: a lab's recorded trials become regression tests. Under another
config (``--config``: gains, servo lead, blend...) the re-run is a counterfactual: what the
controller would have commanded from the same inputs. The robot did not answer those
commands, so the inputs stay the logged ones; it says nothing of how the walk would have gone.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nao_lab.config import LoadedConfig, load_config
from nao_lab.errors import ConfigError, LogReadError
from nao_lab.estimation.base_estimator import PlanarPose
from nao_lab.estimation.weight_shift import WeightShift
from nao_lab.log.schemas import BODY_SENSORS_TOPIC
from nao_lab.log.trial_log import JOINT_STATES_TOPIC, JOINT_TARGETS_TOPIC, TrialLog, read_trial_log
from nao_lab.model.joints import JOINT_NAMES
from nao_lab.trial.factory import build_feedback
from nao_lab.trial.full_order_simulation import FULL_ORDER_BACKEND
from nao_lab.yaml_io import read_yaml

#: Default tolerance of the comparison [rad, m].
DEFAULT_TOLERANCE = 1e-9
#: The compared outputs and their topics: the joint targets q_d, h_d, θ and the estimate p_b.
COMPARED = {
    "joint_targets": "/robot/joint_targets",
    "h_d": "/control/desired",
    "theta": "/control/phase",
    "p_b": "/estimate/base",
}
#: A frame's sightings of the soles: side -> planar pose in the world.
Sightings = dict[str, PlanarPose]


@dataclass
class OutputDiff:
    """How far one output of the re-run is from the logged one.

    Attributes:
        max_abs: Largest absolute difference over all ticks and components [rad or m].
        worst_tick, worst_component: Where it is.
        first_tick, first_component: The first tick and component above the tolerance (None: none).
    """

    max_abs: float = 0.0
    worst_tick: int | None = None
    worst_component: str | None = None
    first_tick: int | None = None
    first_component: str | None = None

    def add(self, tick: int, names: list[str], difference: np.ndarray, tolerance: float) -> None:
        magnitude = np.abs(difference)
        k = int(np.argmax(magnitude))
        if magnitude[k] > self.max_abs or self.worst_tick is None:
            self.max_abs, self.worst_tick, self.worst_component = float(magnitude[k]), tick, names[k]
        if self.first_tick is None and np.any(magnitude > tolerance):
            self.first_tick, self.first_component = tick, names[int(np.argmax(magnitude > tolerance))]


@dataclass
class RerunResult:
    """The re-run of a trial log.

    Attributes:
        ticks: Ticks re-run.
        tolerance: The comparison's tolerance [rad, m].
        counterfactual: Whether it ran under another config than the trial's.
        config_source: The config it ran under ("the log's" or a file).
        diffs: Per output (joint_targets, h_d, theta): the comparison.
        times_s: Tick times [s].
        logged_targets_rad, rerun_targets_rad: Joint targets per tick (ticks x 24), JOINT_NAMES order.
        logged_theta_m, rerun_theta_m: θ per tick [m].
        logged_base_m, rerun_base_m: p_b per tick (ticks x 3) [m].
        wall_s: Time the re-run took [s].
    """

    ticks: int
    tolerance: float
    counterfactual: bool
    config_source: str
    diffs: dict[str, OutputDiff] = field(default_factory=dict)
    times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    logged_targets_rad: np.ndarray = field(default_factory=lambda: np.zeros((0, len(JOINT_NAMES))))
    rerun_targets_rad: np.ndarray = field(default_factory=lambda: np.zeros((0, len(JOINT_NAMES))))
    logged_theta_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rerun_theta_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    logged_base_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    rerun_base_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    wall_s: float = 0.0

    @property
    def diverged(self) -> bool:
        """Whether any output differs by more than the tolerance."""
        return any(d.first_tick is not None for d in self.diffs.values())

    def summary(self) -> dict[str, Any]:
        """The JSON report: per output its max abs difference and the first divergence."""
        first = min((d for d in self.diffs.values() if d.first_tick is not None), key=lambda d: d.first_tick, default=None)
        first_output = None if first is None else next(name for name, d in self.diffs.items() if d is first)
        return {
            "ticks": self.ticks,
            "tolerance": self.tolerance,
            "counterfactual": self.counterfactual,
            "config": self.config_source,
            "diverged": self.diverged,
            "first_divergence": None if first is None else {"tick": first.first_tick, "output": first_output, "component": first.first_component},
            "outputs": {
                name: {
                    "max_abs_diff": d.max_abs,
                    "worst_tick": d.worst_tick,
                    "worst_component": d.worst_component,
                    "first_tick_above_tolerance": d.first_tick,
                    "first_component_above_tolerance": d.first_component,
                }
                for name, d in self.diffs.items()
            },
            "wall_s": self.wall_s,
            "realtime_factor": (self.times_s[-1] - self.times_s[0]) / self.wall_s if self.ticks > 1 and self.wall_s > 0 else None,
        }


def logged_config(log: TrialLog, directory: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """The trial's resolved config (without its run settings) and its run settings, with the
    attached gait written to ``directory`` and named by the config."""
    resolved = log.resolved_config
    if resolved is None:
        raise LogReadError("the log holds no resolved config (metadata 'config'): it cannot be re-run", log.path)
    resolved = dict(resolved)
    run = resolved.pop("_run", {})
    gait = log.attachment("gait.yaml")
    if gait is None:
        raise LogReadError("the log has no attached gait.yaml: it cannot be re-run", log.path)
    (directory / "gait.yaml").write_bytes(gait)
    resolved["gait"] = "gait.yaml"
    return resolved, run


def _merged(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in override.items():
        merged[key] = _merged(base[key], value) if isinstance(value, dict) and isinstance(base.get(key), dict) else value
    return merged


def rerun_config(log: TrialLog, directory: Path, config_path: str | None) -> tuple[LoadedConfig, dict[str, Any]]:
    """The config to re-run under: the trial's own, or the trial's with what ``config_path``
    names changed (a partial config, as a user writes it); and the trial's run settings."""
    resolved, run = logged_config(log, directory)
    if config_path is not None:
        user = read_yaml(Path(config_path), "config file") or {}
        if not isinstance(user, dict):
            raise ConfigError("a config file must be a mapping", path=config_path)
        if "gait" in user:  # the user's gait is relative to the user's file
            user = dict(user, gait=str((Path(config_path).parent / str(user["gait"])).resolve()))
        resolved = _merged(resolved, user)
    path = directory / "config.yaml"
    path.write_text(yaml.safe_dump(resolved, sort_keys=False))
    try:
        return load_config(path), run
    except ConfigError as error:
        raise ConfigError(f"{config_path or 'the logged config'}: {error}") from None


def rerun_log(
    path: str | Path | TrialLog,
    config_path: str | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
    sightings_of: Callable[[dict[str, Any]], Sightings] | None = None,
    stance_from_log: bool = False,
) -> RerunResult:
    """Re-run a trial log tick by tick and compare (see the module's docstring).

    Args:
        path: The trial log, or its read model (read with ``joints=True``).
        config_path: A (partial) config to re-run under instead of the trial's: a counterfactual.
        tolerance: Largest difference that is no divergence [rad, m].
        sightings_of: A frame's sole sightings from its logged /vision/detections message
            (default: the logged sole poses; see :mod:`nao_lab.replay.recalibrate`).
        stance_from_log: The estimator changes its stance foot where the trial's did (the
            walk as it was), not where the re-run controller lands.

    Raises:
        LogReadError: Not a trial log, one of the full-order model (no closed loop made it),
            one written before re-runs were possible (log format 1), or one without a tick.
        ConfigError: ``config_path`` is not a valid (partial) config.
    """
    import time

    log = path if isinstance(path, TrialLog) else read_trial_log(path, joints=True)
    if log.metadata.get("robot", {}).get("backend") == FULL_ORDER_BACKEND:
        # its ticks are samples of the hybrid model under Eq. 15: no camera, no joint reading,
        # no position controller: a re-run of them would only "diverge" at tick 0
        raise LogReadError(
            "the log is of the full-order model (nao-lab simulate --model full-order), not of the IK-adapted closed loop: "
            "it holds no controller inputs to re-run (nao-lab replay without --rerun scores it)",
            log.path,
        )
    if log.format_version < 2:
        raise LogReadError(
            "the log was written before re-runs were possible (log format 1: the frames' ticks are not logged); record the trial again with this version",
            log.path,
        )
    with tempfile.TemporaryDirectory(prefix="nao-lab-rerun-") as directory:
        loaded, run = rerun_config(log, Path(directory), config_path)
    began = time.perf_counter()
    result = _rerun(log, loaded, run, tolerance, sightings_of or logged_sightings, stance_from_log)
    result.wall_s = time.perf_counter() - began
    result.counterfactual = config_path is not None or sightings_of is not None
    result.config_source = config_path or "the log's"
    return result


def logged_sightings(frame: dict[str, Any]) -> Sightings:
    """The sole poses a frame's /vision/detections message logged, by side."""
    return {f["side"]: PlanarPose(f["x_m"], f["y_m"], f["yaw_rad"]) for f in frame["feet"]}


def _rerun(
    log: TrialLog,
    loaded: LoadedConfig,
    run: dict[str, Any],
    tolerance: float,
    sightings_of: Callable[[dict[str, Any]], Sightings],
    stance_from_log: bool,
) -> RerunResult:
    series = log.ticks
    ticks = len(series)
    if not ticks:
        raise LogReadError("the log holds no control tick to re-run", log.path)
    start_ns = log.start_ns
    tick_indices = [int(i) for i in series.tick_index]
    tick_stamps = [int(stamp) for stamp in series.reading_ns]  # each tick's joint reading
    readings, pressures, targets = ([tick.get(topic) for tick in series.joints] for topic in (JOINT_STATES_TOPIC, BODY_SENSORS_TOPIC, JOINT_TARGETS_TOPIC))
    if log.truncated and None in readings:
        # a log cut short ends inside a tick's messages: re-run the ticks it holds whole
        ticks = readings.index(None)
        if not ticks:
            raise LogReadError("the log holds no whole control tick to re-run", log.path)
    sightings: dict[int, list] = {}
    for detection in log.detections:
        if detection.tick_index is not None:
            sightings.setdefault(detection.tick_index, []).append(detection)

    rate_hz = float(run["rate_hz"])
    feedback = build_feedback(loaded, bool(run.get("open_loop", False)), rate_hz, start_ns)
    controller, estimator = feedback.controller, feedback.estimator
    estimator.restart(start_ns)
    fsr_landing = bool(run.get("fsr_landing", run.get("robot") == "naoqi"))  # as the trial's factory decided
    naoqi = loaded.config.naoqi
    # the trial's own reading of the feet's pressure (as the trial's factory sets it)
    weight_shift = WeightShift(naoqi.fsr_contact_kg, naoqi.fsr_release_kg, naoqi.fsr_min_total_kg)
    needs_weight_shift = bool(run.get("landing_needs_weight_shift", False))  # as the trial's factory decided (older logs: never)

    result = RerunResult(ticks, tolerance, False, "", {name: OutputDiff() for name in COMPARED})
    times_s = log.times_s[:ticks]
    logged_targets = np.full((ticks, len(JOINT_NAMES)), np.nan)
    rerun_targets = np.full((ticks, len(JOINT_NAMES)), np.nan)
    logged_theta, rerun_theta = np.zeros(ticks), np.zeros(ticks)
    logged_base, rerun_base = np.zeros((ticks, 3)), np.zeros((ticks, 3))
    for k in range(ticks):
        stamp_ns = tick_stamps[k]
        for frame in sightings.get(tick_indices[k], ()):
            seen = sightings_of(frame.message).get(estimator.stance)
            if seen is not None:
                estimator.observe(seen, frame.stamp_ns)
        reading = readings[k]
        if reading is None:
            raise LogReadError(f"tick {tick_indices[k]} has no joint reading in the log (stamp {stamp_ns})", log.path)
        positions_rad = _in_joint_order(reading["names"], reading["positions_rad"])
        pressure = pressures[k]
        torso_angles = None if pressure is None or "torso_roll_rad" not in pressure else (float(pressure["torso_roll_rad"]), float(pressure["torso_pitch_rad"]))
        estimate = estimator.update(stamp_ns, positions_rad, torso_angles_rad=torso_angles)
        logged_base[k] = series.base_estimate_m[k]
        rerun_base[k] = estimate.position_base_in_world
        result.diffs["p_b"].add(tick_indices[k], ["x", "y", "z"], rerun_base[k] - logged_base[k], tolerance)
        weights = None if pressure is None or "left_foot_kg" not in pressure else (float(pressure["left_foot_kg"]), float(pressure["right_foot_kg"]))
        step_pressure = weight_shift.update(controller.stance, weights)
        x_base = float(estimate.position_base_in_world[0])
        output = controller.step(
            times_s[k],
            positions_rad,
            estimate.transform_stance_sole_to_world,
            x_base if estimate.usable else None,
            step_pressure.swing_loaded if fsr_landing else None,
            estimate.transform_tipped_sole_to_world if estimate.usable else None,
            step_pressure.weight_moved if needs_weight_shift else None,
        )
        if output.switched:
            weight_shift.landed()
        landed = series.stance[k] if stance_from_log else output.stance
        if landed != estimator.stance:
            estimator.switch_stance(landed, stamp_ns)
        logged = targets[k]
        if logged is not None:
            logged_targets[k] = _in_joint_order(logged["names"], logged["positions_rad"])
            rerun_targets[k] = output.joint_targets_rad
            result.diffs["joint_targets"].add(tick_indices[k], list(JOINT_NAMES), rerun_targets[k] - logged_targets[k], tolerance)
        result.diffs["h_d"].add(tick_indices[k], list(series.desired_names), output.h_desired - series.desired[k], tolerance)
        logged_theta[k], rerun_theta[k] = float(series.theta_m[k]), float(output.theta_m)
        result.diffs["theta"].add(tick_indices[k], ["theta"], np.array([rerun_theta[k] - logged_theta[k]]), tolerance)
    result.times_s, result.logged_targets_rad, result.rerun_targets_rad = times_s, logged_targets, rerun_targets
    result.logged_theta_m, result.rerun_theta_m = logged_theta, rerun_theta
    result.logged_base_m, result.rerun_base_m = logged_base, rerun_base
    return result


def _in_joint_order(names: list[str], values: list[float]) -> np.ndarray:
    by_name = dict(zip(names, values))
    return np.array([float(by_name[name]) for name in JOINT_NAMES])
