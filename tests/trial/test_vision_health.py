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
from nao_lab.trial import vision_health
from nao_lab.trial.factory import build_trial
from nao_lab.trial.vision_health import CpuSample, VisionHealth, process_cores, process_cpu_s, read_cpu
from tests.conftest import assert_stands

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="starves a process with SIGSTOP, reads /proc")


class _Machine:
    """What /proc says, set by the test: the vision worker's CPU time so far [s], and how busy
    its cores are (each reading of the cores' counters adds 1000 jiffies at that share)."""

    def __init__(self, monkeypatch):
        self.vision_cpu_s = 0.0
        self.busy_share = 0.0
        self._cpu = CpuSample(0, 0)
        monkeypatch.setattr(vision_health, "process_cpu_s", lambda pid: self.vision_cpu_s if pid is not None else None)
        monkeypatch.setattr(vision_health, "read_cpu", self._read_cpu)

    def _read_cpu(self, cores=None) -> CpuSample:
        self._cpu = CpuSample(self._cpu.busy + round(1000 * self.busy_share), self._cpu.total + 1000)
        return self._cpu


def _health(machine: _Machine, vision_pid=lambda: 4321) -> VisionHealth:
    health = VisionHealth(5.0, 0.9, 0.01, vision_pid)
    health.start(0, 0, 0)
    return health


def test_few_frames_while_kept_from_the_cpu_is_starvation(monkeypatch):
    machine = _Machine(monkeypatch)
    health = _health(machine)
    machine.vision_cpu_s, machine.busy_share = 0.6, 0.97  # 20 % of a core over 3 s, its cores taken by others
    starved = health.starved(3_000_000_000, 90, 30, lagging=False)
    assert starved.startswith(
        "vision starved of the CPU: it processed 30 of 90 camera frames (33 %) in the last 3.0 s, with 20 % of a core, its cores 97 % busy"
    )
    assert "load average" in starved and "setcap" in starved and "light mode" in starved
    assert health.starved(3_000_000_000, 90, 89, lagging=False) is None  # frames processed: the view is to blame


def test_a_worker_with_its_core_or_an_idle_core_beside_it_was_not_starved(monkeypatch):
    machine = _Machine(monkeypatch)
    health = _health(machine)
    machine.vision_cpu_s, machine.busy_share = 2.9, 0.97  # a whole core: slow at its work, not kept from it
    assert health.starved(3_000_000_000, 90, 30, lagging=True) is None
    machine.vision_cpu_s, machine.busy_share = 1.4, 0.4  # half a core and an idle core: waiting for frames, blind
    assert health.starved(3_000_000_000, 90, 72, lagging=True) is None
    machine.vision_cpu_s = 0.3  # 10 % of a core, 8 % of the frames: it hardly ran (stopped or starved), never the view
    assert "it processed 7 of 90 camera frames (8 %) in the last 3.0 s, with 10 % of a core" in health.starved(3_000_000_000, 90, 7, lagging=False)


def test_a_window_just_begun_takes_the_last_full_windows_figures(monkeypatch):
    machine = _Machine(monkeypatch)
    health = _health(machine)
    machine.vision_cpu_s, machine.busy_share = 1.2, 0.95
    health.update(6_000_000_000, 180, 100, ticks=300, lost_ticks=30)
    assert health.frame_share == pytest.approx(100 / 180) and health.vision_core_share == pytest.approx(0.2)
    assert health.reasons == ("frames 56 % processed (100 of 180; min 90 %)", "lost ticks 10.0 % (30 of 300; max 1 %)")
    assert "with 20 % of a core, its cores 95 % busy" in health.starved(6_100_000_000, 183, 100, lagging=True)


@pytest.mark.parametrize("busy, starved", [(0.2, False), (0.95, True)])
def test_without_the_workers_cpu_time_only_a_busy_machine_is_starvation(monkeypatch, busy, starved):
    machine = _Machine(monkeypatch)
    health = _health(machine, vision_pid=lambda: None)  # vision inside the trial's process: its CPU time is not its own
    machine.busy_share = busy
    why = health.starved(3_000_000_000, 90, 30, lagging=False)
    assert (why is not None) is starved
    if starved:
        assert "its cores 95 % busy" in why and "of a core" not in why


def test_the_cpu_time_and_cores_of_a_real_process_are_read():
    spent = process_cpu_s(os.getpid())
    deadline = time.process_time() + 0.3
    while time.process_time() < deadline:
        pass
    assert process_cpu_s(os.getpid()) - spent == pytest.approx(0.3, abs=0.05)
    assert process_cpu_s(None) is None and process_cpu_s(2**22 + 12345) is None
    assert process_cores(os.getpid()) == frozenset(os.sched_getaffinity(0))
    every, first = read_cpu(), read_cpu({min(os.sched_getaffinity(0))})
    assert every.total >= first.total > 0 and 0 <= first.busy <= first.total
    assert read_cpu({10**6}) is None  # no such core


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

    def __enter__(self) -> _Starver:
        self._thread.start()
        return self

    def __exit__(self, *exc_info) -> None:
        self._done.set()
        self._thread.join(5.0)


@pytest.mark.slow  # a trial of many seconds: .ci/run runs it after the default suite
def test_a_trial_whose_vision_gets_half_the_cpu_completes_degraded_and_says_so(tmp_path):
    command = [sys.executable, "-m", "nao_lab.cli", "run-trial", "--duration", "8", "--json", "--no-dashboard", "--output", str(tmp_path)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    with _Starver(lambda: next(iter(_vision_workers(process.pid)), None), stopped_s=0.1, period_s=0.2, after_s=2.0):
        out, err = process.communicate(timeout=240)
    assert process.returncode == 0, err  # completed within the envelope: a result, said to be degraded
    metrics = json.loads(out)
    assert metrics["abort_reason"] is None and metrics["degraded"] is True, metrics
    percent = 100 * metrics["frames_processed"] / metrics["frames_captured"]  # as the reason computes it: 100 * (230 / 400) rounds to 57, 100 * 230 / 400 to 58
    assert percent < 90 and any(reason.startswith(f"frames {percent:.0f} % processed") for reason in metrics["degraded_reasons"]), metrics["degraded_reasons"]
    assert "DEGRADED: frames" in err  # the progress line
    assert "completed degraded (frames" in err.strip().splitlines()[-1]  # and the ending


@pytest.mark.slow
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
