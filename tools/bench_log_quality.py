"""Benchmark: what the logged frames' JPEG quality costs in bytes and in tag fidelity.

Runs the default trial in simulated time, keeps every ``--every``-th rendered frame (the raw
image, before any JPEG), and for each quality encodes the frames as the vision does
(OpenCV, 4:2:0), decodes them, and detects the tags with the trial's own detector. Against the
raw frame's detections it reports, per quality:

* the mean JPEG size and what the camera channel costs at the log's image rate [MB/s];
* tags found in the raw frame but not in the decoded one;
* the largest corner displacement of each tag [px]: mean, p95 and max over the tags;
* the mean change of libapriltag's decision margin;
* the encode time per frame [ms].

The default ``trial.jpeg_quality`` (:data:`nao_lab.vision.pipeline.LOG_JPEG_QUALITY`) is chosen
from this table: the lowest quality whose corners stay as close to the raw frame's as the old
default's did, with no tag lost.

Usage::

    python tools/bench_log_quality.py [--qualities 90,80,70,60,55,50] [--duration 12]
        [--every 6] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import cv2
import numpy as np

from nao_lab.config import load_config
from nao_lab.trial.factory import build_trial
from nao_lab.vision.detector import TagDetector


def raw_frames(duration_s: float, every: int) -> list[np.ndarray]:
    """Every ``every``-th frame the default trial's synthetic camera renders, as rendered."""
    loaded = load_config()
    parts = build_trial(loaded, duration_s=duration_s, realtime=False)
    camera = parts.vision.camera
    render = camera.render
    kept: list[np.ndarray] = []
    count = [0]

    def keeping(state, index, *args, **kwargs):
        image, truth = render(state, index, *args, **kwargs)
        if count[0] % every == 0:
            kept.append(image.copy())
        count[0] += 1
        return image, truth

    camera.render = keeping
    with parts.robot, parts.vision:
        parts.runner.run()
    return kept, float(loaded.config.trial.image_log_rate_hz)


def fidelity(frames: list[np.ndarray], quality: int, detector: TagDetector, reference: list[dict]) -> dict:
    sizes, encode_ms, errors_px, margins, missing = [], [], [], [], 0
    for image, raw in zip(frames, reference):
        start = time.perf_counter()
        ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
        encode_ms.append((time.perf_counter() - start) * 1e3)
        sizes.append(len(encoded))
        decoded = {tag.tag_id: tag for tag in detector.detect(cv2.imdecode(encoded, cv2.IMREAD_COLOR))}
        for tag_id, tag in raw.items():
            if tag_id not in decoded:
                missing += 1
                continue
            errors_px.append(float(np.abs(decoded[tag_id].corners_px - tag.corners_px).max()))
            margins.append(decoded[tag_id].decision_margin - tag.decision_margin)
    errors = np.asarray(errors_px) if errors_px else np.full(1, np.nan)
    return {
        "quality": quality,
        "jpeg_kb": float(np.mean(sizes)) / 1e3,
        "encode_ms": float(np.median(encode_ms)),
        "tags": sum(len(raw) for raw in reference),
        "tags_lost": missing,
        "corner_error_mean_px": float(np.mean(errors)),
        "corner_error_p95_px": float(np.percentile(errors, 95)),
        "corner_error_max_px": float(np.max(errors)),
        "margin_change": float(np.mean(margins)) if margins else float("nan"),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--qualities", default="90,80,70,60,55,50", help="JPEG qualities to compare (comma-separated)")
    parser.add_argument("--duration", type=float, default=12.0, help="trial length [s] (default 12)")
    parser.add_argument("--every", type=int, default=6, help="keep every N-th rendered frame (default 6: 5 Hz, the log's rate)")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args(argv)
    try:
        qualities = [int(q) for q in args.qualities.split(",")]
        if not all(10 <= q <= 100 for q in qualities) or args.every < 1 or not args.duration > 0:
            raise ValueError
    except ValueError:
        print("bench_log_quality: error: --qualities takes integers in [10, 100], --every >= 1 and --duration > 0", file=sys.stderr)
        return 2
    print(f"rendering the default trial's frames ({args.duration:.0f} s, every {args.every}th) ...", file=sys.stderr)
    frames, log_rate_hz = raw_frames(args.duration, args.every)
    detector = TagDetector()
    reference = [{tag.tag_id: tag for tag in detector.detect(image)} for image in frames]
    rows = []
    for quality in qualities:
        row = fidelity(frames, quality, detector, reference)
        row["image_mb_per_s"] = row["jpeg_kb"] * log_rate_hz / 1e3
        rows.append(row)
    if args.json:
        print(json.dumps({"frames": len(frames), "image_log_rate_hz": log_rate_hz, "rows": rows}, indent=2))
        return 0
    print(f"{len(frames)} frames, {sum(len(r) for r in reference)} tags in the raw frames; camera channel at {log_rate_hz:g} Hz")
    print("quality  JPEG KB  MB/s  encode ms  tags lost  corner error mean / p95 / max px  margin change")
    for row in rows:
        print(
            f"{row['quality']:7d}  {row['jpeg_kb']:7.0f}  {row['image_mb_per_s']:4.2f}  {row['encode_ms']:9.1f}  {row['tags_lost']:9d}"
            f"  {row['corner_error_mean_px']:10.3f} / {row['corner_error_p95_px']:.3f} / {row['corner_error_max_px']:.3f}"
            f"     {row['margin_change']:+.1f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
