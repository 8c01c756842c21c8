"""Benchmark: the MuJoCo physics NAO with the IK-adapted controller, against real time.

Three runs of the default config on the physics NAO, one after the other in one process, each
timed on the wall clock:

1. **physics alone**: the robot standing with its targets held, for ``--duration`` s;
2. **physics + controller, ground-truth estimate**: `nao-lab simulate --robot mujoco` (the
   estimator fed the true soles plus noise, no camera);
3. **physics + controller + synthetic camera + full vision**: `nao-lab run-trial --robot
   mujoco --fast` without the dashboard (frames rendered, AprilTags detected, the log
   written).

It prints each run's ratio of simulated to wall time and the walk's rms x error, and the
targets (2x and 1x). Exit status 1 when a ratio misses its target.

    python tools/bench_mujoco.py [--duration 30]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time

from nao_lab.clock import SimClock
from nao_lab.config import load_config
from nao_lab.control.position_controller import start_posture
from nao_lab.log.recorder import Recorder
from nao_lab.model.nao_model import NaoModel
from nao_lab.model.params import robot_params
from nao_lab.trial.factory import build_trial
from nao_lab.trial.physics_robot import physics_robot
from nao_lab.trial.simulate import run_simulation

TARGETS = {"ground truth": 2.0, "camera + vision": 1.0}


def physics_alone(loaded, duration_s: float) -> float:
    """Simulated over wall time of the robot standing, its targets held."""
    model = NaoModel(robot_params(loaded.config.robot.version))
    joints, stance_pose = start_posture(model, loaded.gait, loaded.xd, loaded.config.initial_error_m, loaded.gait.stance)
    clock = SimClock()
    robot = physics_robot(loaded, clock, 0, joints, loaded.gait.stance, stance_pose)
    began = time.perf_counter()
    for _ in range(int(duration_s * 50)):
        clock.advance_ns(20_000_000)
        robot.command(robot.joint_names, joints)
    return duration_s / (time.perf_counter() - began)


def main() -> int:
    """Run and print the benchmark."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds of each run (default 30)")
    args = parser.parse_args()
    loaded = load_config()
    rows = []

    ratio = physics_alone(loaded, args.duration)
    rows.append(("physics alone", ratio, None, None))

    began = time.perf_counter()
    result = run_simulation(loaded, args.duration, robot_name="mujoco")
    wall_s = time.perf_counter() - began
    rows.append(("ground truth", args.duration / wall_s, result.metrics["rms_x_error_m"], result.metrics["fell"]))

    with tempfile.TemporaryDirectory() as directory:
        parts = build_trial(loaded, robot_name="mujoco", duration_s=args.duration, realtime=False)
        began = time.perf_counter()
        with parts.robot, parts.vision, Recorder(f"{directory}/bench.mcap", metadata=parts.metadata, attachments=parts.attachments) as recorder:
            parts.runner.recorder = recorder
            parts.runner.start_up()
            trial = parts.runner.run()
        wall_s = time.perf_counter() - began
    rows.append(("camera + vision", args.duration / wall_s, trial.metrics["rms_x_error_m"], trial.metrics["fell"]))

    print(f"MuJoCo NAO, default config, {args.duration:g} s simulated per run (one process, one after the other):")
    failed = False
    for name, ratio, rms_m, fell in rows:
        target = TARGETS.get(name)
        verdict = "" if target is None else (f"  target >= {target:g}x: " + ("ok" if ratio >= target else "MISSED"))
        failed |= target is not None and ratio < target
        walk = "" if rms_m is None else f"  rms x {rms_m * 1e3:.1f} mm{', FELL' if fell else ''}"
        print(f"  {name:<16} {ratio:5.2f}x real time{walk}{verdict}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
