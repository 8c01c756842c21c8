"""One logged trial as its page shows it (nao_lab.dashboard.trial_view), function by function,
against what each means; the whole page from a real log is tested in test_trials.py."""

from __future__ import annotations

import numpy as np
import pytest

from nao_lab.dashboard.trial_view import ParsedLog, base_px, nearest_index, overlay_of, path_px
from nao_lab.vision.calibration import default_calibration


def test_the_nearest_stamp_is_the_closest_one_and_a_tie_takes_the_earlier():
    rng = np.random.default_rng(7)
    source = np.sort(rng.choice(10**6, size=200, replace=False)).astype(np.int64)
    targets = rng.integers(-1000, 10**6 + 1000, size=500)
    found = nearest_index(source, targets)
    distances = np.abs(source[None, :] - targets[:, None])
    assert np.array_equal(distances[np.arange(len(targets)), found], distances.min(axis=1))
    assert nearest_index(np.array([10, 20]), np.array([15]))[0] == 0  # halfway: the earlier
    assert np.array_equal(nearest_index(np.array([5]), np.array([-3, 5, 99])), [0, 0, 0])


def test_a_logged_detection_is_drawn_as_a_live_one_feet_apart_from_markers():
    corners = [{"x": 1.0 + k, "y": 2.0 + k} for k in range(4)]
    logged = {
        "timestamp": {"sec": 3, "nsec": 250},
        "detections": [{"tag_id": 7, "corners_px": corners}, {"tag_id": 100, "corners_px": corners[:2]}],
        "feet": [{"side": "left", "tag_id": 7}],
    }
    overlay = overlay_of(logged)
    assert overlay["type"] == "detections" and overlay["stamp_ns"] == 3_000_000_250
    assert overlay["feet"] == [{"side": "left", "id": 7, "corners_px": [[1.0, 2.0], [2.0, 3.0], [3.0, 4.0], [4.0, 5.0]]}]
    assert overlay["markers"] == [{"id": 100, "corners_px": [[1.0, 2.0], [2.0, 3.0]]}]
    assert overlay_of({})["feet"] == [] and overlay_of({})["stamp_ns"] == 0


def _parsed(calibration, series, start_ns=1_000_000_000) -> ParsedLog:
    return ParsedLog(None, start_ns, series, "test", [], [], [], calibration)


def test_the_path_and_the_base_are_where_the_calibration_puts_them_on_the_floor():
    calibration = default_calibration()
    t_s = np.arange(0.0, 1.0, 0.02)
    series = {"x_d_m": 0.2 + 0.05 * t_s, "t_s": t_s, "x_estimate_m": 0.3 + 0.05 * t_s, "y_estimate_m": np.full_like(t_s, 0.01)}
    parsed = _parsed(calibration, series)
    line = np.array(path_px(parsed))
    ends = calibration.world_to_image(np.array([[series["x_d_m"].min(), 0.0, 0.0], [series["x_d_m"].max(), 0.0, 0.0]]))
    assert line.shape == (31, 2)
    np.testing.assert_allclose(line[[0, -1]], ends, atol=1e-9)
    # the base at the tick nearest the stamp (0.504 s: tick 25, at 0.50 s)
    stamp_ns = parsed.start_ns + 504_000_000
    expected = calibration.world_to_image(np.array([[series["x_estimate_m"][25], 0.01, 0.0]]))[0]
    assert base_px(parsed, stamp_ns) == pytest.approx(list(expected), abs=1e-9)


def test_without_a_calibration_or_a_number_there_is_nothing_to_draw():
    t_s = np.array([0.0, 0.02])
    series = {"x_d_m": np.array([0.0, 0.1]), "t_s": t_s, "x_estimate_m": np.array([np.nan, 0.1]), "y_estimate_m": np.array([0.0, 0.0])}
    assert path_px(_parsed(None, series)) is None and base_px(_parsed(None, series), 1_000_000_000) is None
    assert base_px(_parsed(default_calibration(), series), 1_000_000_000) is None  # NaN at the nearest tick
    assert path_px(_parsed(default_calibration(), {})) is None
