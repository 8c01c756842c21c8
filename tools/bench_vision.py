#!/usr/bin/env python3
"""Benchmark of the foot-tracking pipeline and the synthetic camera on 1080p frames with two foot tags.

Renders a brisk scripted walk along the whole path with the default synthetic camera (Logitech
4K PRO model, default noise, blur and exposure changes) and, frame by frame, runs two trackers
that differ only in ROI tracking, in alternating order and sharing the same detectors
(:func:`nao_lab.trial.bench.compare_foot_tracking`, also behind `nao-lab bench`):

* full: pupil-apriltags on the whole frame (quad_decimate 2, one thread) + pose, every frame;
* roi:  the ROI-tracked pipeline (crops around the predicted feet at quad_decimate 1, full-frame
  fallback with the same full-frame detector).

Both time detect + pose per frame (BGR frame in, sole poses out; rendering is not timed),
and both are scored against ground truth on flat (stance) feet. The floor-only homography's
error is measured on the same frames for comparison. The synthetic camera's render time per
frame is measured separately over the same walk (:func:`nao_lab.trial.bench.measure_render_ms`).
Machines are noisy: the ratio measured in one run is the number to read, not the absolute times.

Usage: python tools/bench_vision.py [--frames 150] [--json]
Exit code 1 if a target is missed: roi median <= 5 ms, full/roi >= 4x, equal accuracy
(position RMS <= 2 mm and yaw RMS <= 0.5 deg for both), calibration <= 1 mm RMS,
synthetic render median <= 5 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nao_lab.trial.bench import compare_foot_tracking, measure_render_ms

TARGET_ROI_MEDIAN_MS = 5.0
TARGET_RATIO = 4.0
TARGET_POSITION_RMS_MM = 2.0
TARGET_YAW_RMS_DEG = 0.5
TARGET_CALIBRATION_RMS_MM = 1.0
TARGET_RENDER_MEDIAN_MS = 5.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150, help="frames to render and track (default 150)")
    parser.add_argument("--fps", type=float, default=30.0, help="camera rate of the walk [Hz]")
    parser.add_argument("--seed", type=int, default=0, help="synthetic camera seed")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)

    results = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}}
    results.update(compare_foot_tracking(args.frames, seed=args.seed, fps_hz=args.fps))
    results["synthetic_render"] = measure_render_ms(args.frames, seed=args.seed, fps_hz=args.fps)
    checks = {
        f"roi median <= {TARGET_ROI_MEDIAN_MS} ms": results["roi"]["median_ms"] <= TARGET_ROI_MEDIAN_MS,
        f"full / roi >= {TARGET_RATIO}x": results["speedup_full_over_roi_median"] >= TARGET_RATIO,
        f"calibration <= {TARGET_CALIBRATION_RMS_MM} mm RMS": results["calibration_rms_mm"] <= TARGET_CALIBRATION_RMS_MM,
        f"synthetic render median <= {TARGET_RENDER_MEDIAN_MS} ms": results["synthetic_render"]["median_ms"] <= TARGET_RENDER_MEDIAN_MS,
    }
    for name in ("full", "roi"):
        row = results[name]
        checks[f"{name}: position <= {TARGET_POSITION_RMS_MM} mm RMS, yaw <= {TARGET_YAW_RMS_DEG} deg RMS, none missed"] = (
            row["position_rms_mm"] <= TARGET_POSITION_RMS_MM and row["yaw_rms_deg"] <= TARGET_YAW_RMS_DEG and row["stance_feet_missed"] == 0
        )
    results["targets"] = checks
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        width, height = results["image_size"]
        check_rms = results["check_markers_rms_mm"]
        print(f"vision benchmark: {args.frames} synthetic {width}x{height} frames, two foot tags, {os.cpu_count()} CPUs")
        print(
            f"  calibration: {results['calibration_rms_mm']:.3f} mm RMS at the markers, check markers {'-' if check_rms is None else f'{check_rms:.3f}'} mm RMS"
        )
        print(f"  {'pipeline':<34}{'median ms':>10}{'p95 ms':>9}{'pos RMS mm':>12}{'pos max mm':>12}{'yaw RMS deg':>13}{'missed':>8}")
        for label, key in (
            ("full frame (dec 2)", "full"),
            ("ROI-tracked (same detectors)", "roi"),
            ("ROI-tracked, floor homography only", "floor_homography"),
        ):
            row = results[key]
            times = f"{row['median_ms']:>10.2f}{row['p95_ms']:>9.2f}" if "median_ms" in row else f"{'':>19}"
            print(
                f"  {label:<34}{times}{row['position_rms_mm']:>12.3f}{row['position_max_mm']:>12.3f}{row['yaw_rms_deg']:>13.3f}{row['stance_feet_missed']:>8}"
            )
        print(f"  speed-up full / ROI (medians, same frames, alternating): {results['speedup_full_over_roi_median']:.1f}x")
        print(f"  ROI tracker searches per foot: {results['roi_searches']}")
        render = results["synthetic_render"]
        print(f"  synthetic camera render: median {render['median_ms']:.2f} ms, p95 {render['p95_ms']:.2f} ms per frame")
        for check, ok in checks.items():
            print(f"  [{'PASS' if ok else 'FAIL'}] {check}")
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
