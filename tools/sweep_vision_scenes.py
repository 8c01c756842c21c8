#!/usr/bin/env python3
"""Calibrate and track on many random lab set-ups within the documented ranges.

Each set-up (nao_lab.vision.scenes.random_setup: camera pose, field of view, distortion,
marker layout, marker and foot tag sizes, tag height) is rendered by the synthetic camera with
default sensor effects; the calibration residual and the sole position and yaw errors of a few
frames are measured against ground truth. Prints the worst cases against the targets
(calibration <= 1 mm RMS, position <= 2 mm RMS, yaw <= 0.5 deg RMS, no stance foot lost).

Usage: python tools/sweep_vision_scenes.py [--scenes 30] [--frames 3] [--seed 0]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nao_lab.errors import CalibrationError
from nao_lab.vision.calibration import calibrate_floor
from nao_lab.vision.detector import TagDetector
from nao_lab.vision.foot_tracker import FootTracker
from nao_lab.vision.scenes import SETUP_RANGES, StaticWorld, random_setup
from nao_lab.vision.synthetic_camera import SyntheticCamera


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=30)
    parser.add_argument("--frames", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print("ranges: " + ", ".join(f"{k} {a:g}..{b:g}" for k, (a, b) in SETUP_RANGES.items()))
    rows = []
    with TagDetector(quad_decimate=2.0) as detector:
        for scene in range(args.scenes):
            camera, layout, feet, state = random_setup(np.random.default_rng([args.seed, scene]))
            synthetic = SyntheticCamera(StaticWorld(state), camera=camera, layout=layout, feet=feet, seed=scene)
            frames = [synthetic.render_frame(i) for i in range(args.frames)]
            edge_px = min(float(np.linalg.norm(np.diff(f.tag_corners_px, axis=0), axis=1).min()) for f in frames[0].ground_truth.feet.values())
            try:
                calibration = calibrate_floor(detector.detect(frames[0].image), layout, camera.image_size, camera.intrinsics, max_rms_mm=100.0)
            except CalibrationError as error:
                print(f"scene {scene}: calibration refused: {error}")
                rows.append((scene, float("inf"), float("inf"), float("inf"), args.frames * 2, edge_px, len(layout.markers)))
                continue
            position, yaw, lost = [], [], 0
            with FootTracker(calibration, feet) as tracker:
                for frame in frames:
                    for side, observation in tracker.update(frame).items():
                        truth = frame.ground_truth.feet[side]
                        if not observation.detected:
                            lost += 1
                            continue
                        position.append(math.hypot(observation.x_m - truth.x_m, observation.y_m - truth.y_m))
                        yaw.append(math.atan2(math.sin(observation.yaw_rad - truth.yaw_rad), math.cos(observation.yaw_rad - truth.yaw_rad)))
            rms_position = 1000 * float(np.sqrt(np.mean(np.square(position)))) if position else float("inf")
            rms_yaw = math.degrees(float(np.sqrt(np.mean(np.square(yaw))))) if yaw else float("inf")
            rows.append((scene, calibration.rms_mm, rms_position, rms_yaw, lost, edge_px, len(layout.markers)))
            print(
                f"scene {scene:3d}: markers {len(layout.markers):2d}, foot tag >= {edge_px:5.1f} px, calibration {calibration.rms_mm:.3f} mm, position {rms_position:.3f} mm, yaw {rms_yaw:.3f} deg, lost {lost}"
            )
    worst = np.array([r[1:5] for r in rows], dtype=float)
    print(
        f"worst of {len(rows)}: calibration {worst[:, 0].max():.3f} mm RMS, position {worst[:, 1].max():.3f} mm RMS, yaw {worst[:, 2].max():.3f} deg RMS, lost {int(worst[:, 3].sum())}"
    )
    ok = worst[:, 0].max() <= 1.0 and worst[:, 1].max() <= 2.0 and worst[:, 2].max() <= 0.5 and worst[:, 3].sum() == 0
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
