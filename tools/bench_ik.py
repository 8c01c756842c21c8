#!/usr/bin/env python3
"""Benchmark the IK per control tick: p50 and p99 [ms] along a simulated walk.

Each tick solves h_c(q_d) = h_d warm-started from the previous tick, exactly as the
controller does; the first solve from bent knees (a cold start) is reported apart.

    python tools/bench_ik.py [--duration 30] [--json]

Target (issue): p99 <= 1 ms per tick on the lab laptop.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from nao_lab.config import load_config
from nao_lab.control.ik import StanceIK, bent_knee_joints
from nao_lab.model.nao_model import NaoModel
from nao_lab.trial.simulate import run_simulation


def measure_ik(duration_s: float = 30.0) -> dict:
    """Time the IK on the h_d sequence of a closed-loop walk."""
    loaded = load_config()
    result = run_simulation(loaded, duration_s=duration_s)
    model = NaoModel()
    ik = StanceIK(model, tolerance=loaded.config.controller.ik_tolerance, max_iterations=loaded.config.controller.ik_max_iterations)
    first = result.outputs[0]
    joints = first.joint_targets_rad
    start = time.perf_counter()
    ik.solve(first.h_desired, first.stance, first.transform_stance_sole_to_world, bent_knee_joints(model))
    cold_ms = (time.perf_counter() - start) * 1e3
    times, iterations = [], []
    for output in result.outputs:
        start = time.perf_counter()
        solution = ik.solve(output.h_desired, output.stance, output.transform_stance_sole_to_world, joints)
        times.append((time.perf_counter() - start) * 1e3)
        iterations.append(solution.iterations)
        joints = solution.joint_positions_rad
    times = np.array(times)
    return {
        "ticks": len(times),
        "ik_p50_ms": float(np.percentile(times, 50)),
        "ik_p99_ms": float(np.percentile(times, 99)),
        "ik_max_ms": float(times.max()),
        "iterations_p50": float(np.percentile(iterations, 50)),
        "iterations_max": int(max(iterations)),
        "cold_start_ms": cold_ms,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    stats = measure_ik(args.duration)
    if args.json:
        print(json.dumps(stats, indent=2))
    else:
        print(f"IK per tick over {stats['ticks']} ticks: p50 {stats['ik_p50_ms']:.3f} ms, p99 {stats['ik_p99_ms']:.3f} ms, "
              f"max {stats['ik_max_ms']:.3f} ms; iterations p50 {stats['iterations_p50']:.0f}, max {stats['iterations_max']}; "
              f"cold start from bent knees {stats['cold_start_ms']:.3f} ms")  # fmt: skip
    return 0 if stats["ik_p99_ms"] <= 1.0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
