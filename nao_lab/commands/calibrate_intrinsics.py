"""`nao-lab calibrate-intrinsics`: camera matrix and lens distortion from a chessboard or ChArUco image set.

Give a folder of images of a flat target seen from different angles (15-30 images, the target
filling different parts of the view). Writes an OpenCV-style YAML (camera_matrix, dist_coeffs,
image_size) for ``nao-lab calibrate --intrinsics``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from nao_lab.errors import CalibrationError, CameraError, ConfigError

#: Fewest images with a found target for a calibration.
MIN_VIEWS = 4
#: Default refusal threshold on the RMS reprojection error [px].
DEFAULT_MAX_RMS_PX = 1.0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the subcommand."""
    parser = subparsers.add_parser("calibrate-intrinsics", description=__doc__)
    parser.add_argument("folder", metavar="FOLDER", help="folder of target images")
    parser.add_argument("--pattern", choices=("chessboard", "charuco"), default="chessboard", help="target type (default chessboard)")
    parser.add_argument("--board", default="9x6", help="chessboard: inner corners COLSxROWS; charuco: squares COLSxROWS (default 9x6)")
    parser.add_argument("--square-mm", type=float, default=25.0, help="square edge [mm] (default 25)")
    parser.add_argument("--marker-mm", type=float, default=None, help="charuco: marker edge [mm] (default 0.7 x square)")
    parser.add_argument("--dictionary", default="DICT_5X5_100", help="charuco: OpenCV ArUco dictionary (default DICT_5X5_100)")
    parser.add_argument("--output", metavar="FILE", default="calibration/intrinsics.yaml", help="YAML to write (default calibration/intrinsics.yaml)")
    parser.add_argument(
        "--max-rms-px", type=float, default=DEFAULT_MAX_RMS_PX, help=f"refuse an RMS reprojection error above this [px] (default {DEFAULT_MAX_RMS_PX})"
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.set_defaults(run=run)


def _parse_board(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError as error:
        raise ConfigError(f"--board must be COLSxROWS such as 9x6, got {text!r}") from error
    if cols < 2 or rows < 2:
        raise ConfigError(f"--board needs at least 2x2, got {text!r}")
    return cols, rows


def chessboard_views(images: list[tuple[Path, np.ndarray]], board: tuple[int, int], square_m: float) -> tuple[list[np.ndarray], list[np.ndarray], list[Path]]:
    """Object and image points of the chessboard's inner corners in each image where it is found."""
    import cv2

    cols, rows = board
    grid = np.zeros((cols * rows, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    object_points, image_points, used = [], [], []
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    for path, gray in images:
        found, corners = cv2.findChessboardCorners(gray, (cols, rows), cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found:
            continue
        corners = cv2.cornerSubPix(gray, corners, (7, 7), (-1, -1), criteria)
        object_points.append(grid)
        image_points.append(corners)
        used.append(path)
    return object_points, image_points, used


def charuco_views(
    images: list[tuple[Path, np.ndarray]], board: tuple[int, int], square_m: float, marker_m: float, dictionary: str
) -> tuple[list[np.ndarray], list[np.ndarray], list[Path]]:
    """Object and image points of the ChArUco corners in each image with enough of them."""
    import cv2

    if not hasattr(cv2.aruco, dictionary):
        raise ConfigError(f"unknown ArUco dictionary {dictionary!r}")
    aruco_dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    charuco = cv2.aruco.CharucoBoard(board, square_m, marker_m, aruco_dictionary)
    detector = cv2.aruco.CharucoDetector(charuco)
    object_points, image_points, used = [], [], []
    for path, gray in images:
        corners, ids, _, _ = detector.detectBoard(gray)
        if ids is None or len(ids) < 6:
            continue
        objects, pixels = charuco.matchImagePoints(corners, ids)
        object_points.append(objects.astype(np.float32))
        image_points.append(pixels.astype(np.float32))
        used.append(path)
    return object_points, image_points, used


def run(args: argparse.Namespace) -> int:
    """Calibrate and write the YAML; 0 on success."""
    import cv2

    from nao_lab.commands.common import print_json, print_table, writable_file
    from nao_lab.vision.file_camera import IMAGE_SUFFIXES
    from nao_lab.vision.intrinsics import CameraIntrinsics, save_intrinsics

    board = _parse_board(args.board)
    if not args.square_mm > 0:
        raise ConfigError(f"--square-mm must be positive, got {args.square_mm}")
    output = writable_file(args.output, "--output")  # refused before the images are read, not after the fit
    folder = Path(args.folder)
    if not folder.is_dir():
        raise CameraError(f"image folder {folder} not found")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise CameraError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {folder}")
    images: list[tuple[Path, np.ndarray]] = []
    size: tuple[int, int] | None = None
    for path in files:
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            raise CameraError(f"cannot read image {path} (corrupt or unsupported)")
        image_size = (int(gray.shape[1]), int(gray.shape[0]))
        if size is not None and image_size != size:
            raise CalibrationError(f"image {path.name} is {image_size[0]}x{image_size[1]}, the others {size[0]}x{size[1]}: use one camera mode")
        size = image_size
        images.append((path, gray))
    assert size is not None
    square_m = args.square_mm / 1000.0
    if args.pattern == "chessboard":
        object_points, image_points, used = chessboard_views(images, board, square_m)
    else:
        marker_m = (args.marker_mm if args.marker_mm else 0.7 * args.square_mm) / 1000.0
        object_points, image_points, used = charuco_views(images, board, square_m, marker_m, args.dictionary)
    if len(used) < MIN_VIEWS:
        raise CalibrationError(
            f"the {args.pattern} {args.board} was found in {len(used)} of {len(images)} images; at least {MIN_VIEWS} are needed: "
            "check --board (inner corners for a chessboard), focus and lighting"
        )
    rms_px, camera_matrix, dist_coeffs, _, _ = cv2.calibrateCamera(object_points, image_points, size, None, None)
    if rms_px > args.max_rms_px:
        raise CalibrationError(
            f"intrinsics reprojection error {rms_px:.3f} px RMS exceeds {args.max_rms_px:.3f} px: remove blurred images or check --square-mm",
            residual_mm=None,
        )
    intrinsics = CameraIntrinsics(camera_matrix, dist_coeffs.reshape(-1), size)
    save_intrinsics(intrinsics, output, extra={"rms_reprojection_px": round(float(rms_px), 4), "views": len(used), "pattern": args.pattern})
    summary = {
        "views": len(used),
        "images": len(images),
        "rms_reprojection_px": round(float(rms_px), 4),
        "fx_px": round(float(camera_matrix[0, 0]), 2),
        "fy_px": round(float(camera_matrix[1, 1]), 2),
        "hfov_deg": round(intrinsics.hfov_deg, 2),
        "output": str(output),
    }
    if args.json:
        print_json(summary)
    else:
        print_table([(k.replace("_", " "), str(v)) for k, v in summary.items()], title="camera intrinsics")
    return 0
