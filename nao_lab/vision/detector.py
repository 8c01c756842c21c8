"""AprilTag detection over pupil-apriltags, behind a validated interface.

pupil-apriltags (libapriltag) checks its input with bare ``assert`` statements and reports
corners in its own pixel convention. This wrapper

* checks type, dtype and shape and raises :class:`~nao_lab.errors.ImageFormatError` with the
  actual shape and dtype (BGR and BGRA images are converted to gray);
* converts the corners to OpenCV's convention (the centre of the top-left pixel is (0, 0)):
  libapriltag's corners sit +0.5 px from it, and left uncorrected that bias shifts every floor
  point by ~0.8 mm in the default set-up;
* detects in a region of interest and returns full-image coordinates;
* drops detections with bit errors or a weak decision margin (false positives);
* pads small images: libapriltag 3.x as shipped in pupil-apriltags 1.0.4 sizes a table in
  ``do_gradient_clusters`` at 0.2 * decimated area / tasks entries and overruns the heap when
  that is small (valgrind: "invalid write" on a 5-byte block for a 120x120 image); padding with
  a flat border adds area without adding clusters;
* tears the C detector down in the right order: pupil-apriltags' own ``__del__`` frees the tag
  family before the detector, whose destructor then writes into the freed family (a
  use-after-free that valgrind shows and that corrupts the heap, crashing Python at exit);
* runs libapriltag on the calling thread alone. Its worker pool (``nthreads`` > 1) is created
  inside the first ``detect`` and handed tasks at once; a worker thread that starts late can
  take a task while the caller is still adding them (the task array is reallocated under it)
  or be counted as finished in the first run, and then calls a freed task: a segmentation
  fault in ``worker_thread``, about once in 10 000 pool starts on an idle machine, and every
  trial started a pool. A full 1080p frame takes 33 ms on one thread against 19 ms on two,
  but a trial searches the whole frame only when a foot is lost (the feet are searched in
  their crops), and a default trial's frame-to-command times are unchanged.
"""

from __future__ import annotations

import weakref
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from nao_lab.errors import ImageFormatError, MissingDependencyError

#: Smallest per-task cluster table (0.2 * decimated area / tasks) that leaves libapriltag room for
#: 8 memory pools of 2048 cluster entries (see the module docstring).
MIN_CLUSTER_TABLE = 8 * 1024

#: libapriltag's corners minus OpenCV's pixel-centre convention [px] (measured +0.50/+0.49 px,
#: confirmed by the AprilTag maintainers).
APRILTAG_PIXEL_OFFSET_PX = 0.5


@dataclass(frozen=True)
class TagDetection:
    """One detected tag.

    Attributes:
        tag_id: tag36h11 ID.
        corners_px: (4, 2) corners in OpenCV pixels, detector order (bottom-left, bottom-right,
            top-right, top-left of the printed pattern).
        center_px: (2,) centre in OpenCV pixels.
        decision_margin: libapriltag's decoding margin (higher is more certain; ~100 for a
            crisp tag, below ~30 doubtful).
        hamming: Bit errors corrected while decoding.
    """

    tag_id: int
    corners_px: np.ndarray
    center_px: np.ndarray
    decision_margin: float
    hamming: int

    @property
    def edge_px(self) -> float:
        """Mean edge length of the detected square [px]."""
        return float(np.mean(np.linalg.norm(self.corners_px - self.corners_px[[1, 2, 3, 0]], axis=1)))


def as_gray_image(image: object) -> np.ndarray:
    """A C-contiguous (H, W) uint8 view or conversion of ``image``.

    Accepts (H, W) or (H, W, 1) gray, (H, W, 3) BGR and (H, W, 4) BGRA uint8 arrays.

    Raises:
        ImageFormatError: Not an array, wrong dtype, wrong shape or empty.
    """
    if not isinstance(image, np.ndarray):
        raise ImageFormatError(f"expected a numpy uint8 image, got {type(image).__name__}")
    shape, dtype = tuple(int(v) for v in image.shape), str(image.dtype)
    if image.dtype != np.uint8:
        raise ImageFormatError(f"expected a uint8 image, got dtype {dtype} (convert or rescale it to 0..255 first)", shape, dtype)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 3 and image.shape[2] in (3, 4):
        import cv2

        code = cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        image = cv2.cvtColor(image, code)  # a crop's rows need not be contiguous for OpenCV
    if image.ndim != 2:
        raise ImageFormatError(f"expected an (H, W) gray or (H, W, 3) BGR image, got shape {shape}", shape, dtype)
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise ImageFormatError(f"image too small for tag detection: shape {shape}", shape, dtype)
    return np.ascontiguousarray(image)


def check_roi(roi: tuple[int, int, int, int], image_size: tuple[int, int]) -> tuple[int, int, int, int]:
    """Clip a region (x0, y0, x1, y1) [px, exclusive ends] to the image.

    Raises:
        ValueError: The region is empty after clipping.
    """
    width, height = image_size
    x0, y0, x1, y1 = (int(round(v)) for v in roi)
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, width), min(y1, height)
    if x1 - x0 < 8 or y1 - y0 < 8:
        raise ValueError(f"region of interest {roi} is empty or smaller than 8x8 px inside a {width}x{height} image")
    return x0, y0, x1, y1


def _destroy_pupil_detector(raw: Any) -> None:
    """Free a pupil_apriltags.Detector's C objects: the detector first, then its families."""
    pointer = getattr(raw, "tag_detector_ptr", None)
    if pointer is None:
        return
    libc = raw.libc
    libc.apriltag_detector_destroy.restype = None
    libc.apriltag_detector_destroy(pointer)
    for family, family_pointer in raw.tag_families.items():
        destroy = getattr(libc, f"{family}_destroy")
        destroy.restype = None
        destroy(family_pointer)
    # pupil-apriltags' __del__ then finds nothing left to free.
    raw.tag_detector_ptr = None
    raw.tag_families = {}


def pad_for_libapriltag(gray: np.ndarray, quad_decimate: float) -> np.ndarray:
    """``gray``, padded at the bottom and right with its mean if libapriltag would overrun its heap.

    Coordinates of the original pixels are unchanged.
    """
    height, width = gray.shape
    for _ in range(8):
        height_d, width_d = int(height / quad_decimate), int(width / quad_decimate)
        table = 0.2 * width_d * height_d  # one cluster task on one thread
        if table >= MIN_CLUSTER_TABLE:
            break
        # Grow both sides by the factor still missing (at least 16 px).
        factor = float(np.sqrt(MIN_CLUSTER_TABLE / max(table, 1.0)))
        height = max(int(np.ceil(height * factor)), height + 16)
        width = max(int(np.ceil(width * factor)), width + 16)
    if (height, width) == gray.shape:
        return gray
    padded = np.full((height, width), int(gray.mean()), dtype=np.uint8)
    padded[: gray.shape[0], : gray.shape[1]] = gray
    return padded


class TagDetector:
    """tag36h11 detector (pupil-apriltags) with validated input and OpenCV pixel coordinates.

    Args:
        quad_decimate: Decimation of the quad search (2 halves the resolution; corners are
            still refined at full resolution).
        refine_edges: Refine the edges on the full-resolution image (3-5x more accurate, no
            slower).
        decode_sharpening: libapriltag's sharpening of the decoded image.
        max_hamming: Largest accepted number of corrected bit errors.
        min_decision_margin: Smallest accepted decision margin.
    """

    def __init__(
        self,
        quad_decimate: float = 2.0,
        refine_edges: bool = True,
        decode_sharpening: float = 0.25,
        max_hamming: int = 0,
        min_decision_margin: float = 25.0,
    ):
        if quad_decimate < 1.0:
            raise ValueError(f"quad_decimate must be >= 1, got {quad_decimate}")
        try:
            import pupil_apriltags
        except ImportError as error:  # pragma: no cover - a required dependency
            raise MissingDependencyError("pupil_apriltags", "pip install pupil-apriltags") from error
        self.quad_decimate = float(quad_decimate)
        self.max_hamming = int(max_hamming)
        self.min_decision_margin = float(min_decision_margin)
        self._detector = pupil_apriltags.Detector(
            families="tag36h11",
            nthreads=1,  # never more: libapriltag's worker pool can crash as it starts (module docstring)
            quad_decimate=float(quad_decimate),
            refine_edges=int(bool(refine_edges)),
            decode_sharpening=float(decode_sharpening),
        )
        # Not __del__: a finalizer also runs at interpreter exit, before module teardown.
        self._finalizer = weakref.finalize(self, _destroy_pupil_detector, self._detector)

    def close(self) -> None:
        """Free the C detector now (idempotent); detecting afterwards raises RuntimeError."""
        self._finalizer()

    def __enter__(self) -> TagDetector:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def detect(
        self,
        image: np.ndarray,
        roi: tuple[int, int, int, int] | None = None,
        tag_ids: Iterable[int] | None = None,
    ) -> list[TagDetection]:
        """Detect tags in ``image`` (or in its region ``roi``).

        Args:
            image: (H, W) gray or (H, W, 3) BGR uint8 image.
            roi: Optional region (x0, y0, x1, y1) [px, exclusive ends], clipped to the image;
                only that crop is converted and searched.
            tag_ids: Keep only these IDs.

        Returns:
            Detections in full-image OpenCV pixel coordinates, sorted by ID.

        Raises:
            ImageFormatError: Wrong image type, dtype or shape.
            ValueError: ``roi`` is empty inside the image.
        """
        if not self._finalizer.alive:
            raise RuntimeError("this TagDetector is closed")
        offset = np.zeros(2)
        if roi is not None:
            if not isinstance(image, np.ndarray) or image.ndim < 2:
                as_gray_image(image)  # raises the informative error
            x0, y0, x1, y1 = check_roi(roi, (int(image.shape[1]), int(image.shape[0])))
            image = image[y0:y1, x0:x1]
            offset = np.array([x0, y0], dtype=np.float64)
        gray = pad_for_libapriltag(as_gray_image(image), self.quad_decimate)
        wanted = None if tag_ids is None else set(int(i) for i in tag_ids)
        detections = []
        for raw in self._detector.detect(gray):
            if raw.hamming > self.max_hamming or raw.decision_margin < self.min_decision_margin:
                continue
            if wanted is not None and raw.tag_id not in wanted:
                continue
            shift = offset - APRILTAG_PIXEL_OFFSET_PX
            detections.append(
                TagDetection(
                    tag_id=int(raw.tag_id),
                    corners_px=np.asarray(raw.corners, dtype=np.float64) + shift,
                    center_px=np.asarray(raw.center, dtype=np.float64) + shift,
                    decision_margin=float(raw.decision_margin),
                    hamming=int(raw.hamming),
                )
            )
        detections.sort(key=lambda detection: detection.tag_id)
        return detections
