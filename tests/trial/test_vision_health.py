"""A trial whose vision falls behind says degraded; one whose vision is starved says so.

The vision worker is starved for real: it is stopped (SIGSTOP) and continued, as a process
the scheduler gives no CPU is. Half the time stopped, the trial completes degraded (exit 0,
within its envelope) and says it in its summary, its JSON and its last line; stopped for
longer than the tag timeout, it stops with ``vision_starved`` (the share of frames, the
machine's load) and the robot stands.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from nao_lab.config import load_config
from nao_lab.trial.factory import build_trial
from nao_lab.trial.vision_health import VisionHealth
from tests.conftest import assert_stands

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="starves a process with SIGSTOP, reads /proc")


def test_few_frames_processed_is_starvation_and_a_healthy_vision_is_not():
    health = VisionHealth(5.0, 0.9, 0.01)
    health.start(0, 0, 0)
    starved = health.starved(3_000_000_000, 90, 30, lagging=False)
    assert starved.startswith("vision starved of the CPU: it processed 30 of 90 camera frames (33 %) in the last 3.0 s")
    assert "load average" in starved and "setcap" in starved and "light mode" in starved
    assert health.starved(3_000_000_000, 90, 89, lagging=False) is None  # frames processed: the view is to blame
    health.update(6_000_000_000, 180, 100, ticks=300, lost_ticks=30)
    assert health.frame_share == pytest.approx(100 / 180)
    assert health.reasons == ("frames 56 % processed (100 of 180; min 90 %)", "lost ticks 10.0 % (30 of 300; max 1 %)")


def _vision_workers(parent_pid: int) -> list[int]:
    """The trial's vision worker among ``parent_pid``'s children (its process name says it)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            comm = (entry / "comm").read_text().strip()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == parent_pid and comm == "nao-lab-vision":
            found.append(int(entry.name))
    return found


class _Starver:
    """Stops and continues a process: ``stopped_s`` of every ``period_s`` (from ``after_s`` on)."""

    def __init__(self, pid_of, stopped_s: float, period_s: float, after_s: float = 1.0):
        self._pid_of, self._stopped_s, self._period_s, self._after_s = pid_of, stopped_s, period_s, after_s
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        pid = None
        deadline = time.monotonic() + 60
        while pid is None and not self._done.is_set() and time.monotonic() < deadline:
            pid = self._pid_of()
            time.sleep(0.05)
        if pid is None:
            return
        self._done.wait(self._after_s)
        try:
            while not self._done.is_set():
                os.kill(pid, signal.SIGSTOP)
                self._done.wait(self._stopped_s)
                os.kill(pid, signal.SIGCONT)
                self._done.wait(self._period_s - self._stopped_s)
        except ProcessLookupError:
            pass
        finally:
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass

    def __enter__(self) -> "_Starver":
        self._thread.start()
        return self

    def __exit__(self, *exc_info) -> None:
        self._done.set()
        self._thread.join(5.0)


def test_a_trial_whose_vision_gets_half_the_cpu_completes_degraded_and_says_so(tmp_path):
    command = [sys.executable, "-m", "nao_lab.cli", "run-trial", "--duration", "8", "--json", "--no-dashboard", "--output", str(tmp_path)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    with _Starver(lambda: next(iter(_vision_workers(process.pid)), None), stopped_s=0.1, period_s=0.2, after_s=2.0):
        out, err = process.communicate(timeout=240)
    assert process.returncode == 0, err  # completed within the envelope: a result, said to be degraded
    metrics = json.loads(out)
    assert metrics["abort_reason"] is None and metrics["degraded"] is True, metrics
    share = metrics["frames_processed"] / metrics["frames_captured"]
    assert share < 0.9 and any(reason.startswith(f"frames {100 * share:.0f} % processed") for reason in metrics["degraded_reasons"])
    assert "DEGRADED: frames" in err  # the progress line
    assert "completed degraded (frames" in err.strip().splitlines()[-1]  # and the ending


def test_a_trial_whose_vision_is_starved_stops_with_vision_starved_and_the_robot_stands():
    parts = build_trial(load_config(), duration_s=10.0)
    with parts.robot, parts.vision:
        with _Starver(lambda: parts.vision.pid, stopped_s=30.0, period_s=31.0, after_s=1.5):
            result = parts.runner.run()
        abort = result.abort
        assert abort is not None and abort.reason == "vision_starved", abort
        assert "vision starved of the CPU: it processed" in abort.message and "load average" in abort.message
        assert "lighting" not in abort.message and "connected" not in abort.message
        assert result.stop.standing is True
        assert_stands(parts.robot.world_state())
