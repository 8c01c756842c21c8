"""`nao-lab bench`: what this machine makes of a trial's hot paths, measured side by side.

Users run it to check their lab laptop. Each number is a median unless its name says
otherwise; the vision comparison runs both pipelines on the same frames in the same run.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from nao_lab.clock import SimClock
from nao_lab.config import load_config
from nao_lab.control.ik import StanceIK, bent_knee_joints
from nao_lab.model.nao_model import NaoModel
from nao_lab.trial.simulate import run_simulation


def measure_vision(frames: int = 40) -> dict:
    """Foot tracking per 1080p frame with two foot tags: full frame vs ROI-tracked [ms].

    Both trackers see the same synthetic frames of a scripted walk (quad_decimate 2 for the
    full frame, as measurements recommend) and are scored against the ground truth.
    """
    from nao_lab.vision.calibration import default_calibration
    from nao_lab.vision.feet import default_feet
    from nao_lab.vision.foot_tracker import FootTracker, RoiTracking
    from nao_lab.vision.scenes import ScriptedWalk
    from nao_lab.vision.synthetic_camera import SyntheticCamera

    clock = SimClock(start_ns=0)
    camera = SyntheticCamera(ScriptedWalk(clock.now_ns), seed=1)
    rendered = []
    for _ in range(frames):
        rendered.append(camera.read())
        clock.advance_ns(33_333_333)
    camera.close()
    results = {}
    for name, roi in (("full_frame", RoiTracking(enabled=False)), ("tracked", RoiTracking())):
        with FootTracker(default_calibration(), default_feet(), roi=roi) as tracker:
            times, errors = [], []
            for frame in rendered:
                began = time.perf_counter()
                observations = tracker.update(frame)
                times.append((time.perf_counter() - began) * 1e3)
                for side, observation in observations.items():
                    truth = frame.ground_truth.feet[side]
                    if observation.detected and truth.z_m < 1e-3:
                        errors.append(np.hypot(observation.x_m - truth.x_m, observation.y_m - truth.y_m))
            results[name] = (float(np.median(times[1:])), float(np.sqrt(np.mean(np.square(errors)))) if errors else float("nan"))
    return {
        "vision_full_frame_ms": results["full_frame"][0],
        "vision_tracked_ms": results["tracked"][0],
        "vision_speedup": results["full_frame"][0] / results["tracked"][0],
        "vision_full_frame_rms_mm": 1e3 * results["full_frame"][1],
        "vision_tracked_rms_mm": 1e3 * results["tracked"][1],
    }


def measure_ik(duration_s: float = 20.0) -> dict:
    """IK time per control tick along a closed-loop walk, warm-started as the controller does [ms]."""
    loaded = load_config()
    result = run_simulation(loaded, duration_s=duration_s)
    model = NaoModel()
    ik = StanceIK(model, tolerance=loaded.config.controller.ik_tolerance, max_iterations=loaded.config.controller.ik_max_iterations)
    first = result.outputs[0]
    began = time.perf_counter()
    ik.solve(first.h_desired, first.stance, first.transform_stance_sole_to_world, bent_knee_joints(model))
    cold_ms = (time.perf_counter() - began) * 1e3
    joints = first.joint_targets_rad
    times, iterations = [], []
    for output in result.outputs:
        began = time.perf_counter()
        solution = ik.solve(output.h_desired, output.stance, output.transform_stance_sole_to_world, joints)
        times.append((time.perf_counter() - began) * 1e3)
        iterations.append(solution.iterations)
        joints = solution.joint_positions_rad
    return {
        "ik_p50_ms": float(np.percentile(times, 50)),
        "ik_p99_ms": float(np.percentile(times, 99)),
        "ik_max_ms": float(np.max(times)),
        "ik_iterations_max": int(max(iterations)),
        "ik_cold_start_ms": cold_ms,
    }


def measure_trial_loop(duration_s: float = 10.0) -> dict:
    """A live (real-time) default trial with logging on: wake-up lateness, overruns, latency [ms]."""
    from nao_lab.trial.factory import build_trial
    from nao_lab.log.recorder import Recorder

    parts = build_trial(load_config(), duration_s=duration_s, realtime=True)
    with tempfile.TemporaryDirectory() as directory:
        with parts.robot, parts.vision:
            with Recorder(Path(directory) / "bench.mcap", metadata=parts.metadata, attachments=parts.attachments) as recorder:
                parts.runner.recorder = recorder
                result = parts.runner.run()
    lateness = result.lateness_ms
    return {
        "loop_lateness_p50_ms": float(np.percentile(lateness, 50)),
        "loop_lateness_p99_ms": float(np.percentile(lateness, 99)),
        "loop_lateness_max_ms": float(np.max(lateness)),
        "loop_overruns": int(result.overruns),
        "frame_to_command_ms": float(np.median(result.frame_to_command_ms)) if result.frame_to_command_ms.size else float("nan"),
        "trial_rms_x_error_m": result.metrics["rms_x_error_m"],
    }


def measure_recorder(duration_s: float = 6.0) -> dict:
    """Cost of all record calls of one tick on the loop, and lateness with recording on vs off [ms]."""
    from nao_lab.log.bench import measure_recorder_cost

    with tempfile.TemporaryDirectory() as directory:
        report = measure_recorder_cost(directory, duration_s=duration_s)
    return {
        "recorder_cost_ms": report.tick_record_p50_ms,
        "recorder_cost_p99_ms": report.tick_record_p99_ms,
        "recorder_lateness_on_p99_ms": report.lateness_on_p99_ms,
        "recorder_lateness_off_p99_ms": report.lateness_off_p99_ms,
    }


def run_bench(trial_s: float = 10.0, progress=None) -> dict:
    """Every measurement of `nao-lab bench`, one after the other (never two at once)."""
    stats: dict = {}
    steps = (("vision", lambda: measure_vision()), ("ik", lambda: measure_ik()),
             ("recorder", lambda: measure_recorder()), ("trial loop", lambda: measure_trial_loop(trial_s)))  # fmt: skip
    for i, (name, measure) in enumerate(steps):
        if progress is not None:
            progress(name, i, len(steps))
        stats.update(measure())
    return stats
