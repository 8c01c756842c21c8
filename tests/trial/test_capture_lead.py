"""The capture lead follows the measured capture-to-result time, and the loop captures by it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nao_lab.config import load_config
from nao_lab.log import schemas
from nao_lab.log.reader import read_log
from nao_lab.log.recorder import Recorder
from nao_lab.trial.capture_lead import MARGIN_S, MIN_FRAMES, MIN_LEAD_S, PERCENTILE, TICK_RESERVE_S, CaptureLead
from nao_lab.trial.factory import build_trial

PERIOD_S = 0.02


def _fed(latencies_ms, poll_offset_ms: float = 0.0) -> CaptureLead:
    lead = CaptureLead(0.011, PERIOD_S)
    for k, latency_ms in enumerate(latencies_ms):
        lead.polled(int(poll_offset_ms * 1e6))
        capture_ns = k * 33_000_000
        lead.observe(capture_ns, capture_ns + int(latency_ms * 1e6))
    return lead


def test_the_lead_covers_the_typical_frame_plus_a_margin_not_the_slowest():
    rng = np.random.default_rng(0)
    latencies = np.concatenate([rng.uniform(5.0, 7.0, 140), np.full(10, 17.0)])  # a slow tail (a busy core)
    lead = _fed(latencies)
    assert lead.lead_s == pytest.approx(np.percentile(latencies, PERCENTILE) * 1e-3 + MARGIN_S, abs=1e-6)
    assert (lead.lead_s - MARGIN_S) * 1e3 < 7.0  # the slow tail is waited for by its ticks, not covered by every frame's lead
    # a faster machine: the lead shrinks, so its frames are no older than they need be
    assert _fed(np.full(150, 3.0)).lead_s == pytest.approx(0.003 + MARGIN_S)


def test_the_time_a_tick_spends_before_it_looks_for_frames_counts_for_them():
    assert _fed(np.full(150, 8.0), poll_offset_ms=1.5).lead_s == pytest.approx(0.008 + MARGIN_S - 0.0015)


def test_the_lead_stays_within_the_period_and_moves_only_once_frames_are_measured():
    assert _fed(np.full(MIN_FRAMES - 1, 2.0)).lead_s == pytest.approx(0.011)  # too few frames yet
    slow = _fed(np.full(150, 40.0))  # slower than the tick: it cannot keep up, and says so
    assert slow.lead_s == pytest.approx(PERIOD_S - TICK_RESERVE_S) and slow.saturated
    assert _fed(np.full(150, 0.1)).lead_s == pytest.approx(MIN_LEAD_S) and not _fed(np.full(150, 0.1)).saturated
    simulated = CaptureLead(0.011, PERIOD_S)
    for k in range(100):
        simulated.observe(k, None)  # simulated time: processed at capture, the lead stays as set
    assert simulated.lead_s == pytest.approx(0.011)


class _SlowWorker:
    """The real pipeline, whose results say they were ready 15 ms after their capture (a slow
    machine's render and detection), in simulated time."""

    READY_AFTER_NS = 15_000_000

    def __init__(self, vision):
        self.vision = vision

    def __getattr__(self, name):
        return getattr(self.vision, name)

    def poll(self):
        batch = self.vision.poll()
        batch.results = [dataclasses.replace(r, ready_ns=r.stamp_ns + self.READY_AFTER_NS) for r in batch.results]
        return batch


def test_the_loop_captures_by_the_measured_lead(tmp_path):
    parts = build_trial(load_config(), duration_s=4.0, realtime=False)
    parts.runner.vision = _SlowWorker(parts.vision)
    with parts.robot, parts.vision, Recorder(tmp_path / "lead.mcap") as recorder:
        parts.runner.recorder = recorder
        result = parts.runner.run()
    log = read_log(tmp_path / "lead.mcap")
    captures = np.array([schemas.stamp_ns_from_timestamp(m.message["timestamp"]) for m in log.messages if m.topic == "/vision/detections"])
    ticks = np.array([m.stamp_ns for m in log.messages if m.topic == "/control/status"])
    # before the window fills, the configured 11 ms; then 15 ms plus the margin, each capture
    # that long before a tick (simulated time: the tick looks for frames at its deadline)
    lead_ns = int(round((0.015 + MARGIN_S) * 1e9))
    later = captures[MIN_FRAMES + 1 :]
    assert np.all(np.isin(captures[:MIN_FRAMES] + 11_000_000, ticks))
    assert np.all(np.isin(later + lead_ns, ticks)), (ticks[np.searchsorted(ticks, later)] - later)[:10]
    assert result.metrics["capture_lead_ms"] == pytest.approx(1e3 * (0.015 + MARGIN_S))
    assert result.metrics["frames_processed"] == result.metrics["frames_captured"] == 120
