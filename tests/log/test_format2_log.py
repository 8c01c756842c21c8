"""A lab's recorded trials are its data: a log of format 2 (JSON messages, base64 images),
written by nao-lab before format 3, still reads in the read model, replay and the dashboard.

The fixture, data/format2_trial.mcap, is a 0.6 s simulated trial (`nao-lab run-trial --fast
--duration 0.6` with ``trial.image_log_rate_hz: 4`` and ``trial.jpeg_quality: 10``, so that
it stays small: 31 ticks, 2 camera frames). The figures below are what run-trial's own
summary said of that trial when it was recorded.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from nao_lab.cli import main
from nao_lab.dashboard.trials import TrialLibrary
from nao_lab.log.trial_log import read_trial_log

FORMAT2_LOG = Path(__file__).parent / "data" / "format2_trial.mcap"
# run-trial's summary of the recorded trial
RMS_X_ERROR_M = 0.0026456869870078474
FINAL_X_ERROR_M = -0.00306452645053106
TICKS = 31
FRAMES = 2


def _cli(*argv: str) -> tuple[int, str]:
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(io.StringIO()):
        code = main(list(argv))
    return code, stdout.getvalue()


def test_the_read_model_reads_a_format_2_log_and_says_so():
    log = read_trial_log(FORMAT2_LOG)
    assert log.format_version == 2
    assert not log.truncated
    assert len(log.ticks) == TICKS
    assert len(log.frames) == FRAMES
    image = cv2.imdecode(np.frombuffer(log.frame_jpeg(log.frames[0]), dtype=np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (1080, 1920, 3)
    assert {side for d in log.detections for side in (f.side for f in d.feet)} == {"left", "right"}


def test_replay_of_a_format_2_log_gives_the_trials_own_metrics():
    code, stdout = _cli("replay", str(FORMAT2_LOG), "--json")
    assert code == 0
    replayed = json.loads(stdout)
    assert replayed["ticks"] == TICKS
    assert replayed["rms_x_error_m"] == pytest.approx(RMS_X_ERROR_M, abs=1e-9)
    assert replayed["final_x_error_m"] == pytest.approx(FINAL_X_ERROR_M, abs=1e-9)
    assert replayed["log_format"] == 2
    code, stdout = _cli("replay", str(FORMAT2_LOG))
    assert code == 0
    assert "format 2" in stdout


def test_the_dashboard_serves_a_format_2_log(tmp_path):
    shutil.copy(FORMAT2_LOG, tmp_path / "20261224T145812Z_format2.mcap")
    library = TrialLibrary(tmp_path)
    (row,) = library.rows()
    assert row["log_format"] == 2 and row["error"] is None
    detail = library.detail(row["name"])
    assert detail["frames"] == FRAMES and detail["log_format"] == 2
    assert len(detail["series"]["t_s"]) == TICKS
    assert library.frame_jpeg(row["name"], 1)[:2] == b"\xff\xd8"
