#!/usr/bin/env python3
"""Benchmark of the foot-tracking pipeline on synthetic 1080p frames with two foot tags.

Renders a scripted walk along the whole path with the default synthetic camera (Logitech 4K
PRO model, default noise, blur and exposure changes), and on every frame runs, in alternating
order, two trackers that differ only in ROI tracking:

* full: pupil-apriltags on the whole frame (quad_decimate 2, 2 threads) + pose, every frame;
* roi:  the ROI-tracked pipeline (crops around the predicted feet, full-frame fallback).

Both time detect + pose per frame (BGR frame in, sole poses out; rendering is not timed),
and both are scored against ground truth on flat (stance) feet. The floor-only homography's
error is measured on the same frames for comparison. Machines are noisy: the ratio measured in
one run is the number to read, not the absolute times.

Usage: python tools/bench_vision.py [--frames 150] [--json]
Exit code 1 if a target is missed: roi median <= 5 ms, full/roi >= 4x, equal accuracy
(position RMS <= 2 mm and yaw RMS <= 0.5 deg for both), calibration <= 1 mm RMS.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nao_lab.vision.calibration import calibrate_floor  # noqa: E402
from nao_lab.vision.detector import TagDetector  # noqa: E402
from nao_lab.vision.foot_tracker import FootTracker, RoiTracking  # noqa: E402
from nao_lab.vision.scenes import ScriptedWalk  # noqa: E402
from nao_lab.vision.synthetic_camera import SyntheticCamera  # noqa: E402

TARGET_ROI_MEDIAN_MS = 5.0
TARGET_RATIO = 4.0
TARGET_POSITION_RMS_MM = 2.0
TARGET_YAW_RMS_DEG = 0.5
TARGET_CALIBRATION_RMS_MM = 1.0


class _Clock:
    def __init__(self) -> None:
        self.now_ns = 0

    def __call__(self) -> int:
        return self.now_ns


def _rms(values: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if values else float("nan")


def _score(observations: dict, truth: dict, errors: dict) -> None:
    for side, observation in observations.items():
        foot = truth.feet[side]
        if foot.z_m > 1e-9 or not foot.visible:
            continue  # a swinging foot is off its tag plane
        errors["seen"] += 1
        if not observation.detected:
            errors["missed"] += 1
            continue
        errors["position"].append(math.hypot(observation.x_m - foot.x_m, observation.y_m - foot.y_m))
        errors["yaw"].append(math.atan2(math.sin(observation.yaw_rad - foot.yaw_rad), math.cos(observation.yaw_rad - foot.yaw_rad)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150, help="frames to render and track (default 150)")
    parser.add_argument("--fps", type=float, default=30.0, help="camera rate of the walk [Hz]")
    parser.add_argument("--seed", type=int, default=0, help="synthetic camera seed")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)

    clock = _Clock()
    # A brisk walk (0.2 m/s) so that the frames cover the path from x = -0.1 to ~1 m.
    world = ScriptedWalk(clock, start_x_m=-0.1, step_length_m=0.06, step_duration_s=0.3)
    camera = SyntheticCamera(world, clock, seed=args.seed)
    first = camera.read()
    with TagDetector(quad_decimate=2.0, nthreads=2) as detector:
        calibration = calibrate_floor(detector.detect(first.image), camera.layout, first.image_size, camera.camera.intrinsics)

    trackers = {
        "full": FootTracker(calibration, camera.feet, roi=RoiTracking(enabled=False)),
        "roi": FootTracker(calibration, camera.feet),
        "floor": FootTracker(calibration, camera.feet, method="floor"),
    }
    times_ms: dict[str, list[float]] = {"full": [], "roi": []}
    errors = {name: {"position": [], "yaw": [], "seen": 0, "missed": 0} for name in trackers}
    searches = {"roi": 0, "full": 0, "none": 0}
    for index in range(args.frames):
        clock.now_ns = int(round(index * 1e9 / args.fps))
        frame = camera.read()
        # Alternate the order so that cache and frequency effects hit both alike.
        order = ("full", "roi") if index % 2 == 0 else ("roi", "full")
        for name in order:
            started = time.perf_counter()
            observations = trackers[name].update(frame)
            times_ms[name].append(1000.0 * (time.perf_counter() - started))
            _score(observations, frame.ground_truth, errors[name])
            if name == "roi":
                for observation in observations.values():
                    searches[observation.search] += 1
        _score(trackers["floor"].update(frame), frame.ground_truth, errors["floor"])
    for tracker in trackers.values():
        tracker.close()

    def pipeline(name: str) -> dict:
        result = {
            "position_rms_mm": round(1000 * _rms(errors[name]["position"]), 3),
            "position_max_mm": round(1000 * max(np.abs(errors[name]["position"]), default=float("nan")), 3),
            "yaw_rms_deg": round(math.degrees(_rms(errors[name]["yaw"])), 3),
            "stance_feet_scored": errors[name]["seen"],
            "stance_feet_missed": errors[name]["missed"],
        }
        if name in times_ms:
            samples = np.array(times_ms[name])
            result.update(median_ms=round(float(np.median(samples)), 3), p95_ms=round(float(np.percentile(samples, 95)), 3), mean_ms=round(float(samples.mean()), 3))
        return result

    results = {
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "frames": args.frames,
        "image_size": list(first.image_size),
        "calibration_rms_mm": round(calibration.rms_mm, 4),
        "check_markers_rms_mm": None if calibration.check_rms_mm is None else round(calibration.check_rms_mm, 4),
        "full": pipeline("full"),
        "roi": pipeline("roi"),
        "floor_homography": pipeline("floor"),
        "roi_searches": searches,
    }
    results["speedup_full_over_roi_median"] = round(results["full"]["median_ms"] / results["roi"]["median_ms"], 2)
    checks = {
        f"roi median <= {TARGET_ROI_MEDIAN_MS} ms": results["roi"]["median_ms"] <= TARGET_ROI_MEDIAN_MS,
        f"full / roi >= {TARGET_RATIO}x": results["speedup_full_over_roi_median"] >= TARGET_RATIO,
        f"calibration <= {TARGET_CALIBRATION_RMS_MM} mm RMS": results["calibration_rms_mm"] <= TARGET_CALIBRATION_RMS_MM,
    }
    for name in ("full", "roi"):
        checks[f"{name}: position <= {TARGET_POSITION_RMS_MM} mm RMS, yaw <= {TARGET_YAW_RMS_DEG} deg RMS, none missed"] = (
            results[name]["position_rms_mm"] <= TARGET_POSITION_RMS_MM and results[name]["yaw_rms_deg"] <= TARGET_YAW_RMS_DEG and results[name]["stance_feet_missed"] == 0
        )
    results["targets"] = checks
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print(f"vision benchmark: {args.frames} synthetic {first.image_size[0]}x{first.image_size[1]} frames, two foot tags, {os.cpu_count()} CPUs")
        print(f"  calibration: {results['calibration_rms_mm']:.3f} mm RMS at the markers, check markers {results['check_markers_rms_mm']} mm RMS")
        print(f"  {'pipeline':<34}{'median ms':>10}{'p95 ms':>9}{'pos RMS mm':>12}{'pos max mm':>12}{'yaw RMS deg':>13}{'missed':>8}")
        for label, key in (("full frame (dec 2, 2 threads)", "full"), ("ROI-tracked", "roi"), ("ROI-tracked, floor homography only", "floor_homography")):
            row = results[key]
            median = f"{row['median_ms']:>10.2f}{row['p95_ms']:>9.2f}" if "median_ms" in row else f"{'':>19}"
            print(f"  {label:<34}{median}{row['position_rms_mm']:>12.3f}{row['position_max_mm']:>12.3f}{row['yaw_rms_deg']:>13.3f}{row['stance_feet_missed']:>8}")
        print(f"  speed-up full / ROI (medians, same run): {results['speedup_full_over_roi_median']:.1f}x")
        print(f"  ROI tracker searches per foot: {searches}")
        for check, ok in checks.items():
            print(f"  [{'PASS' if ok else 'FAIL'}] {check}")
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
