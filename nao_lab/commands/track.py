"""`nao-lab track`: track the feet's tags offline in a video or an image folder.

Writes one CSV row per frame and foot: frame, stamp_ns, foot, detected, x_m, y_m, yaw_rad and
the quality numbers (decision margin, reprojection error, fit error, frames since seen, search).
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

from nao_lab.commands.camera_stamps import add_camera_stamps
from nao_lab.errors import CameraError, ConfigError

#: CSV columns, in order.
CSV_COLUMNS = (
    "frame",
    "stamp_ns",
    "foot",
    "detected",
    "x_m",
    "y_m",
    "yaw_rad",
    "decision_margin",
    "reprojection_error_px",
    "fit_error_mm",
    "frames_since_seen",
    "search",
)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the subcommand."""
    parser = subparsers.add_parser("track", description=__doc__)
    parser.add_argument("source", metavar="VIDEO|FOLDER", help="video file or folder of images")
    parser.add_argument("--calibration", metavar="FILE", required=True, help="floor calibration YAML (from nao-lab calibrate)")
    parser.add_argument("--feet", metavar="FILE", help="feet YAML (default: the shipped configs/feet.yaml)")
    parser.add_argument("--output", metavar="OUT.csv", required=True, help="CSV file to write")
    parser.add_argument("--layout", metavar="FILE", help="refuse a calibration made with another marker layout")
    parser.add_argument(
        "--method",
        choices=("plane", "floor"),
        default=None,
        help="plane: tags on their own plane (needs a calibration with pose; default when available); floor: floor homography",
    )
    parser.add_argument("--fps", type=float, default=30.0, help="frame rate of an image folder played in name order [Hz] (default 30)")
    add_camera_stamps(parser)
    parser.add_argument("--no-roi", action="store_true", help="search every frame whole (slower; for comparison)")
    parser.add_argument("--max-frames", type=int, default=None, help="stop after this many frames")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None, help="show a progress bar (default: on a terminal)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.set_defaults(run=run)


def _number(value: float) -> str:
    return "" if not math.isfinite(value) else f"{value:.6f}"


def run(args: argparse.Namespace) -> int:
    """Track and write the CSV; 0 on success."""
    from nao_lab.commands.common import print_json, print_table, writable_file
    from nao_lab.commands.progress import ProgressBar
    from nao_lab.vision.calibration import load_calibration
    from nao_lab.vision.camera import EndOfStream
    from nao_lab.vision.feet import SIDES, default_feet, load_feet
    from nao_lab.vision.file_camera import ImageFolderCamera, VideoFileCamera
    from nao_lab.vision.foot_tracker import FootTracker, RoiTracking
    from nao_lab.vision.layout import load_layout

    if args.max_frames is not None and args.max_frames < 1:
        raise ConfigError(f"--max-frames must be >= 1, got {args.max_frames}")
    if not args.fps > 0:
        raise ConfigError(f"--fps must be positive, got {args.fps}")
    output = writable_file(args.output, "--output")  # refused before the video is decoded, not after it
    calibration = load_calibration(args.calibration)
    feet = load_feet(args.feet) if args.feet else default_feet()
    if args.layout:
        calibration.check_layout(load_layout(args.layout))
    overlap = {foot.tag_id for foot in feet.feet} & set(calibration.markers_used)
    if overlap:
        raise ConfigError(f"foot tag IDs {sorted(overlap)} are also floor markers of the calibration; give the feet their own IDs", args.feet)
    source = Path(args.source)
    if source.is_dir():
        camera = ImageFolderCamera(source, fps=args.fps, stamps=args.camera_stamps)
    elif source.is_file():
        camera = VideoFileCamera(source)
    else:
        raise CameraError(f"{source} is neither a video file nor an image folder")
    method = args.method or ("plane" if calibration.has_pose else "floor")
    total = camera.frame_count if args.max_frames is None else min(args.max_frames, camera.frame_count or args.max_frames)
    counts = {side: 0 for side in SIDES}
    frames = 0
    started = time.perf_counter()
    tracker = FootTracker(calibration, feet, method=method, roi=RoiTracking(enabled=not args.no_roi))
    with camera, tracker, output.open("w", newline="") as stream, ProgressBar("tracking", enabled=args.progress) as progress:
        writer = csv.writer(stream)
        writer.writerow(CSV_COLUMNS)
        while args.max_frames is None or frames < args.max_frames:
            try:
                frame = camera.read()
            except EndOfStream:
                break
            observations = tracker.update(frame)
            for side in SIDES:
                observation = observations[side]
                counts[side] += int(observation.detected)
                writer.writerow(
                    [
                        frame.index,
                        observation.stamp_ns,
                        side,
                        int(observation.detected),
                        _number(observation.x_m),
                        _number(observation.y_m),
                        _number(observation.yaw_rad),
                        _number(observation.decision_margin),
                        _number(observation.reprojection_error_px),
                        _number(observation.fit_error_mm),
                        observation.frames_since_seen,
                        observation.search,
                    ]
                )
            frames += 1
            if total:
                progress(frames / total)
    elapsed = time.perf_counter() - started
    summary = {
        "frames": frames,
        "method": method,
        "detected_left": counts["left"],
        "detected_right": counts["right"],
        "ms_per_frame": round(1000.0 * elapsed / max(frames, 1), 2),
        "output": str(output),
    }
    if args.json:
        print_json(summary)
    else:
        print_table(
            [
                ("frames", str(frames)),
                ("method", method),
                ("left detected", f"{counts['left']} / {frames}"),
                ("right detected", f"{counts['right']} / {frames}"),
                ("time", f"{summary['ms_per_frame']} ms per frame (decode + track)"),
                ("output", str(output)),
            ],
            title="foot tracking",
        )
    return 0
