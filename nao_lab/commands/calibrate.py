"""`nao-lab calibrate`: fit the image-to-floor mapping to floor reference markers.

Reads one image (``--image``) or a few frames of a camera (``--camera``), detects the layout's
tag36h11 markers, fits the mapping (the full camera pose: with ``--intrinsics``, else with a
focal length estimated from the markers; ``--homography-only``: a floor homography alone), and
writes the calibration YAML and an annotated PNG beside it. It refuses (exit code 2) when too
few markers are visible, when they are collinear, when the residual is above ``--max-rms-mm``,
when the intrinsics are for another image size, when no focal length can be estimated, or when
``--image`` is an annotated PNG it wrote.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from nao_lab.commands.camera_stamps import add_camera_stamps
from nao_lab.errors import CalibrationError, CameraError, ConfigError

DEFAULT_FRAMES = 5


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the subcommand."""
    parser = subparsers.add_parser("calibrate", description=__doc__)
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--camera", metavar="SOURCE", help="'synthetic', a device index or /dev/videoN, a video file or an image folder")
    source.add_argument("--image", metavar="FILE", help="one image of the floor markers")
    parser.add_argument("--layout", metavar="FILE", help="marker layout YAML (default: the shipped configs/markers/default.yaml)")
    parser.add_argument(
        "--intrinsics",
        metavar="FILE",
        help="camera intrinsics YAML (the shipped configs/camera/logitech_4k_pro_1080p_intrinsics.yaml, or from nao-lab calibrate-intrinsics): "
        "solves the full camera pose",
    )
    parser.add_argument(
        "--estimate-focal",
        action="store_true",
        help="the default without --intrinsics: estimate a distortion-free camera matrix from the markers and solve the pose "
        "(approximate tag-height correction; only for lenses with little distortion)",
    )
    parser.add_argument(
        "--homography-only",
        action="store_true",
        help="without --intrinsics: fit the floor homography alone, no camera pose (for vision.method: floor; parallax of tens of mm)",
    )
    parser.add_argument("--output", metavar="FILE", help="calibration YAML to write (default: calibration/<UTC time>_floor.yaml)")
    parser.add_argument("--annotated", metavar="FILE", help="annotated PNG to write (default: the output with .png)")
    parser.add_argument("--max-rms-mm", type=float, default=None, help="refuse a residual above this RMS [mm] (default 2.0)")
    parser.add_argument("--frames", type=int, default=DEFAULT_FRAMES, help=f"camera frames to average (default {DEFAULT_FRAMES})")
    parser.add_argument("--width", type=int, default=1920, help="device frame width [px]")
    parser.add_argument("--height", type=int, default=1080, help="device frame height [px]")
    parser.add_argument("--fps", type=float, default=30.0, help="device frame rate [Hz]")
    add_camera_stamps(parser)
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.set_defaults(run=run)


def _read_image(path: str) -> np.ndarray:
    import cv2

    from nao_lab.vision.annotate import annotated_from

    file = Path(path)
    if not file.is_file():
        raise CameraError(f"image {file} not found")
    made_from = annotated_from(file)
    if made_from is not None:
        raise CameraError(
            f"image {file} is the annotated image nao-lab calibrate writes (the calibration drawn over the camera's image), not a camera's: "
            f"give the image of the floor markers itself (this one was made with {made_from}), or --camera SOURCE"
        )
    image = cv2.imread(str(file), cv2.IMREAD_COLOR)
    if image is None:
        raise CameraError(f"cannot read image {file} (corrupt or not an image)")
    return image


def _intrinsics_rows(intrinsics_from: str | None, calibration) -> list[tuple[str, str]]:
    """Where the calibration's camera matrix came from, as rows of the report."""
    if intrinsics_from is None:
        return [("intrinsics", "none (--homography-only): no camera pose, for vision.method: floor")]
    if intrinsics_from != "estimated":
        return [("intrinsics", intrinsics_from)]
    from nao_lab.vision.calibration import INTRINSICS_SOURCES

    hfov_deg = np.degrees(2 * np.arctan(0.5 * calibration.image_size[0] / calibration.camera_matrix[0, 0]))
    return [
        ("intrinsics", f"none given: estimated from the markers ({hfov_deg:.1f} deg horizontal field of view, no lens distortion)"),
        ("for a lens", f"with distortion give --intrinsics FILE: {INTRINSICS_SOURCES}"),
    ]


def average_detections(per_frame: list[list], marker_ids: set[int]) -> list:
    """Per marker ID, the mean corners over the frames it was seen in (less noise).

    Raises:
        CalibrationError: A marker's ID is seen twice in one frame (another tag in view, a
            foot's say, carries it): which one is the marker cannot be told.
    """
    from nao_lab.vision.detector import TagDetection

    collected: dict[int, list] = {}
    for detections in per_frame:
        ids = [d.tag_id for d in detections if d.tag_id in marker_ids]
        twice = sorted({tag_id for tag_id in ids if ids.count(tag_id) > 1})
        if twice:
            raise CalibrationError(
                f"marker ID {', '.join(str(i) for i in twice)} is seen twice in one frame: another tag in view (a foot's?) carries a floor marker's ID; "
                "take it out of view or give it an ID of its own"
            )
        for detection in detections:
            if detection.tag_id in marker_ids:
                collected.setdefault(detection.tag_id, []).append(detection)
    averaged = []
    for tag_id, items in sorted(collected.items()):
        averaged.append(
            TagDetection(
                tag_id=tag_id,
                corners_px=np.mean([d.corners_px for d in items], axis=0),
                center_px=np.mean([d.center_px for d in items], axis=0),
                decision_margin=float(np.min([d.decision_margin for d in items])),
                hamming=int(max(d.hamming for d in items)),
            )
        )
    return averaged


def run(args: argparse.Namespace) -> int:
    """Run the calibration; 0 on success."""
    from nao_lab.commands.common import default_output_path, print_json, print_table, writable_file
    from nao_lab.vision.annotate import annotate_calibration, annotated_png
    from nao_lab.vision.calibration import DEFAULT_MAX_RMS_MM, calibrate_floor, save_calibration
    from nao_lab.vision.camera import EndOfStream
    from nao_lab.vision.detector import TagDetector
    from nao_lab.vision.intrinsics import load_intrinsics
    from nao_lab.vision.layout import default_layout, load_layout
    from nao_lab.vision.sources import open_camera

    if args.frames < 1:
        raise ConfigError(f"--frames must be >= 1, got {args.frames}")
    max_rms_mm = DEFAULT_MAX_RMS_MM if args.max_rms_mm is None else args.max_rms_mm
    if not max_rms_mm > 0:
        raise ConfigError(f"--max-rms-mm must be positive, got {args.max_rms_mm}")
    # checked before the camera is read: a calibration that cannot be written is refused at once
    output = writable_file(args.output or default_output_path("calibration", "floor", ".yaml"), "--output")
    annotated = writable_file(args.annotated or output.with_suffix(".png"), "--annotated")
    if args.image and annotated.resolve() == Path(args.image).resolve():
        # floor.png calibrated into floor.yaml: the default annotated name is the camera's image
        raise ConfigError(f"the annotated image would overwrite the camera's image {args.image}: name another with --annotated FILE")
    layout = load_layout(args.layout) if args.layout else default_layout()
    intrinsics = load_intrinsics(args.intrinsics) if args.intrinsics else None
    with TagDetector(quad_decimate=2.0) as detector:
        if args.image:
            image = _read_image(args.image)
            per_frame = [detector.detect(image)]
            source = str(args.image)
        else:
            per_frame = []
            with open_camera(args.camera, width=args.width, height=args.height, fps=args.fps, folder_stamps=args.camera_stamps) as camera:
                image = None
                for _ in range(args.frames):
                    try:
                        frame = camera.read()
                    except EndOfStream:
                        break
                    image = frame.image
                    per_frame.append(detector.detect(image))
                if image is None:
                    raise CameraError(f"camera {args.camera} delivered no frame")
            source = f"camera {args.camera}, {len(per_frame)} frame(s)"
    detections = average_detections(per_frame, layout.tag_ids)
    image_size = (int(image.shape[1]), int(image.shape[0]))
    if args.estimate_focal and intrinsics is not None:
        raise ConfigError("--estimate-focal and --intrinsics exclude each other: the intrinsics give the focal length")
    if args.homography_only and (intrinsics is not None or args.estimate_focal):
        other = "--intrinsics" if intrinsics is not None else "--estimate-focal"
        raise ConfigError(f"--homography-only and {other} exclude each other: they solve the camera pose")
    # Without intrinsics the focal length is estimated: a run-trial (vision.method: plane, the
    # default) needs the camera pose, and a floor homography alone has none.
    estimate_focal = intrinsics is None and not args.homography_only
    calibration = calibrate_floor(detections, layout, image_size, intrinsics, max_rms_mm=max_rms_mm, source=source, estimate_focal=estimate_focal)
    save_calibration(calibration, output)
    made_from = f"--image {args.image}" if args.image else f"--camera {args.camera}"
    try:
        annotated.write_bytes(annotated_png(annotate_calibration(image, calibration, detections, layout), made_from))
    except OSError as error:
        raise ConfigError(f"cannot write the annotated image ({error.strerror or error})", annotated) from None
    intrinsics_from = args.intrinsics or ("estimated" if calibration.intrinsics_estimated else None)
    summary = {**calibration.summary(), "intrinsics": intrinsics_from, "output": str(output), "annotated": str(annotated)}
    if args.json:
        print_json(summary)
    else:
        rows = [
            ("method", summary["method"]),
            *_intrinsics_rows(intrinsics_from, calibration),
            ("markers used", ", ".join(str(i) for i in summary["markers_used"])),
            ("residual", f"{calibration.rms_mm:.3f} mm RMS, {calibration.max_mm:.3f} mm max"),
        ]
        if calibration.check_rms_mm is not None:
            rows.append(("check markers", f"{calibration.check_rms_mm:.3f} mm RMS, {calibration.check_max_mm:.3f} mm max"))
        if summary["camera_position_m"] is not None:
            rows.append(("camera at", f"{summary['camera_position_m']} m"))
        rows += [("calibration", str(output)), ("annotated", str(annotated))]
        print_table(rows, title="floor calibration")
    return 0
