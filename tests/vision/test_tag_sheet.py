"""The tag sheet prints every tag at true size, readable in the detector's orientation."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np

from nao_lab.vision.detector import TagDetector

SCRIPT = Path(__file__).resolve().parents[2] / "tools" / "make_tag_sheet.py"


def _module():
    spec = importlib.util.spec_from_file_location("make_tag_sheet", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    sys.modules.setdefault("make_tag_sheet", module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_sheet_tags_are_true_size_and_upright(detector: TagDetector, tmp_path: Path) -> None:
    sheet = _module()
    dpi = 150.0
    tags = sheet.tags_to_print(None, None)
    assert {t.tag_id for t in tags} == set(range(8)) | {10, 11}
    seen = {}
    for page in sheet.layout_pages(tags):
        image = sheet.render_page(page, dpi)
        for detection in detector.detect(image):
            seen[detection.tag_id] = detection
    assert set(seen) == {t.tag_id for t in tags}
    for tag in tags:
        corners = seen[tag.tag_id].corners_px
        expected_px = tag.size_m * 1000.0 / 25.4 * dpi
        edges = np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)
        np.testing.assert_allclose(edges, expected_px, rtol=0.01)
        # Corner 0 bottom-left, corner 1 bottom-right: the x axis runs right on the page.
        assert corners[1, 0] - corners[0, 0] > 0.99 * expected_px
        assert corners[0, 1] > corners[3, 1]
    assert sheet.main(["--output", str(tmp_path / "tags.pdf"), "--dpi", "100"]) == 0
    assert (tmp_path / "tags.pdf").stat().st_size > 10_000
