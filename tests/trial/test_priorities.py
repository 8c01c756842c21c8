"""Who gets the CPU in a live trial: read back from the kernel, thread by thread.

The trial's loop and its vision worker come first (real time where allowed, else never below
an ordinary program), the threads that share their GIL just after them, and the helpers (the
dashboard server, the log writer) after any ordinary program. Without the privilege (a
process that lacks CAP_SYS_NICE), vision runs at the loop's nice 0, not below it, and the log
says how to allow real time.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading

import pytest

from nao_lab.config import load_config
from nao_lab.dashboard.server import DashboardServer
from nao_lab.log.reader import read_log
from nao_lab.log.recorder import Recorder
from nao_lab.priorities import COMPANION_RT_PRIORITY, PriorityPlan, describe_thread, plan_priorities
from nao_lab.trial.factory import build_trial

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="thread priorities are read from Linux's /proc")


def _threads(pid: int) -> list[int]:
    return [int(tid) for tid in os.listdir(f"/proc/{pid}/task")]


def _affinity(tid: int) -> set[int]:
    return set(os.sched_getaffinity(tid))


def test_probing_what_is_allowed_changes_nothing_here():
    before = describe_thread()
    plan = plan_priorities("auto")
    assert describe_thread() == before
    assert plan.mode in ("realtime", "nice", "normal") and plan.detail
    off = plan_priorities("off")
    assert off.mode == "normal" and off.for_role("loop") == off.for_role("vision") == "nice 0"
    assert off.for_role("helper") == "nice +10" and off.for_role("writer") == "nice +5"


@pytest.mark.slow  # a trial of several seconds
@pytest.mark.parametrize("realtime", ["auto", "off"])
def test_a_live_trial_runs_its_loop_and_vision_first_and_its_helpers_after_any_program(tmp_path, realtime):
    seen: dict[str, object] = {}
    config = tmp_path / "priorities.yaml"
    config.write_text(f"trial:\n  realtime: {realtime}\n")
    loaded = load_config(config)
    plan = plan_priorities(loaded.config.trial.realtime)
    with DashboardServer(port=0, trials_dir=tmp_path) as server:
        parts = build_trial(loaded, duration_s=1.5, dashboard=server.feed)

        def look(status) -> None:
            if "loop" in seen or status.t_s < 0.5:
                return
            worker = parts.vision.pid
            seen["loop"] = describe_thread()
            seen["loop_cpus"] = _affinity(0)
            seen["companions"] = {tid: describe_thread(tid) for tid in _threads(os.getpid()) if tid != threading.get_native_id()}
            seen["vision"] = describe_thread(worker)
            seen["vision_cpus"] = _affinity(worker)
            seen["vision_threads"] = {tid: (describe_thread(tid), _affinity(tid)) for tid in _threads(worker) if tid != worker}
            seen["dashboard"] = describe_thread(server.pid)
            seen["writer"] = describe_thread(recorder.writer_pid)

        parts.runner.on_tick = look
        with parts.robot, parts.vision, Recorder(tmp_path / "priorities.mcap", metadata=parts.metadata) as recorder:
            parts.runner.recorder = recorder
            result = parts.runner.run()
    assert result.abort is None and result.stop.standing is True
    assert seen["loop"] == plan.for_role("loop") and seen["vision"] == plan.for_role("vision")
    assert seen["dashboard"] == "nice +10" and seen["writer"] == "nice +5"
    if os.cpu_count() >= 2 and plan.mode == "realtime":  # the loop and vision on cores of their own
        assert seen["loop_cpus"].isdisjoint(seen["vision_cpus"]), seen
    elif os.cpu_count() >= 2:  # nothing holds an ordinary program off the loop's core: it may take any
        assert seen["loop_cpus"] == set(os.sched_getaffinity(0)) and len(seen["vision_cpus"]) == 1, seen
    if plan.mode == "realtime":
        # the threads that share a favoured thread's GIL run just below it, on its cores
        assert set(seen["companions"].values()) == {f"SCHED_FIFO {COMPANION_RT_PRIORITY}"}, seen["companions"]
        encoders = [cpus for words, cpus in seen["vision_threads"].values() if words == f"SCHED_FIFO {COMPANION_RT_PRIORITY}"]
        assert encoders and all(cpus == seen["vision_cpus"] for cpus in encoders), seen["vision_threads"]
    else:  # the encoder after any ordinary program
        assert "nice +10" in {words for words, _ in seen["vision_threads"].values()}, seen["vision_threads"]
    # the log and the summary say what was given, and the loop's thread is ordinary again after
    assert result.metrics["priorities"] == {"mode": plan.mode, "loop": plan.for_role("loop"), "vision": plan.for_role("vision")}
    metadata = read_log(tmp_path / "priorities.mcap").metadata["priorities"]
    assert metadata["mode"] == plan.mode and metadata["vision_got"] == plan.for_role("vision")
    assert describe_thread() == "nice 0" and os.sched_getscheduler(0) == os.SCHED_OTHER


@pytest.mark.slow  # a trial of many seconds: .ci/run runs it after the default suite
@pytest.mark.skipif(shutil.which("setpriv") is None or os.geteuid() != 0, reason="drops CAP_SYS_NICE with util-linux's setpriv, as root")
def test_without_the_privilege_vision_runs_at_the_loops_priority_and_the_log_says_how_to_allow_more(tmp_path):
    if os.getpriority(os.PRIO_PROCESS, 0) != 0 or os.sched_getscheduler(0) != os.SCHED_OTHER:
        pytest.skip("needs to start from an ordinary priority")
    import resource

    if resource.getrlimit(resource.RLIMIT_RTPRIO)[0] > 0 or resource.getrlimit(resource.RLIMIT_NICE)[0] > 20:
        pytest.skip("this shell's limits allow real time (or a negative nice) without the capability")
    command = [
        "setpriv",
        "--bounding-set",
        "-sys_nice",
        "--inh-caps",
        "-sys_nice",
        sys.executable,
        "-m",
        "nao_lab.cli",
        "run-trial",
        "--duration",
        "1.5",
        "--json",
        "--no-dashboard",
        "--output",
        str(tmp_path),
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    metrics = json.loads(done.stdout)
    assert metrics["priorities"] == {"mode": "normal", "loop": "nice 0", "vision": "nice 0"}  # vision is not below the loop
    metadata = read_log(metrics["log_path"]).metadata["priorities"]
    assert metadata["mode"] == "normal" and "setcap cap_sys_nice+ep" in metadata["detail"] and "ulimit -r" in metadata["detail"]
    assert metadata["dashboard_server"] == "nice +10" and metadata["log_writer"] == "nice +5"
    assert metadata["loop_cores"] == "any"  # no real time: the loop is not held to one core


def test_trial_realtime_takes_auto_off_and_yamls_booleans(tmp_path):
    for text, expected in (("auto", "auto"), ("off", "off"), ("false", "off"), ("on", "auto")):
        path = tmp_path / f"{text}.yaml"
        path.write_text(f"trial:\n  realtime: {text}\n")
        assert load_config(path).config.trial.realtime == expected
    path = tmp_path / "bad.yaml"
    path.write_text("trial:\n  realtime: always\n")
    done = subprocess.run(
        [sys.executable, "-m", "nao_lab.cli", "run-trial", "--config", str(path), "--duration", "1"], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2 and "trial.realtime" in done.stderr and "Traceback" not in done.stderr
    assert PriorityPlan().mode == "normal"
