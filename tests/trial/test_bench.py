"""`nao-lab bench`: the chromium load and its CPU accounting, the keys without chromium, the
quick bench's verdict, and bench's bad arguments.

No test asserts a timing: the machine running them may be busy.
"""

from __future__ import annotations

import functools
import http.server
import json
import math
import os
import subprocess
import sys
import threading
import time

import pytest

from nao_lab.cli import main
from nao_lab.commands import bench as bench_command
from nao_lab.trial import bench, browser_load
from nao_lab.trial.browser_load import NO_CHROMIUM, BrowserPages, find_chromium

needs_chromium = pytest.mark.skipif(find_chromium() is None, reason="the browser load runs chromium: apt-get install -y chromium")


@pytest.fixture
def tiny_site(tmp_path):
    """A page that redraws itself (a small local HTTP server in a thread): its URL."""
    (tmp_path / "index.html").write_text(
        "<!doctype html><title>load</title><canvas id=c width=800 height=600></canvas><script>"
        "const g = document.getElementById('c').getContext('2d'); let n = 0;"
        "setInterval(() => { g.fillStyle = `hsl(${n++ % 360},80%,50%)`; g.fillRect(0, 0, 800, 600); }, 50);"
        "</script>"
    )

    class QuietHandler(http.server.SimpleHTTPRequestHandler):
        protocol_version = "HTTP/1.1"  # keep-alive: the page holds its connection, as the dashboard's WebSocket does

        def log_message(self, *args) -> None:
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(QuietHandler, directory=str(tmp_path)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/"
    server.shutdown()
    server.server_close()


def _running(pid: int) -> bool:
    """Whether ``pid`` is a live process (not gone, not a zombie), via /proc."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as stat:
            data = stat.read()
    except OSError:
        return False
    return data[data.rindex(b")") + 2 :].split()[0] != b"Z"


def _processes_naming(text: str) -> list[int]:
    """Live processes whose command line holds ``text``."""
    found = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/cmdline", "rb") as cmdline:
                    if text.encode() in cmdline.read() and _running(int(name)):
                        found.append(int(name))
            except OSError:
                continue
    return found


@needs_chromium
def test_a_chromium_page_is_measured_and_its_whole_tree_killed(tiny_site):
    with BrowserPages(tiny_site, pages=1) as browser:
        assert browser.wait_connected(60.0), browser.report()
        time.sleep(1.0)
        during = browser.report()
        pids = browser.pids
        profiles = [str(path) for path in browser.user_data_dirs]
        assert len(pids) > 1  # the browser process and its children (zygotes, renderer, ...)
        assert any(_running(pid) for pid in pids)
    assert during.not_measured is None
    assert during.cpu_share is not None and math.isfinite(during.cpu_share) and during.cpu_share > 0
    assert during.cpu_s > 0 and during.wall_s > 0
    closed = browser.report()
    assert closed.cpu_share is not None and math.isfinite(closed.cpu_share) and closed.cpu_share > 0
    assert browser.report() == closed  # frozen at the close: shutting down is not counted
    assert [pid for pid in pids if _running(pid)] == []
    for profile in profiles:  # every chromium process names its profile: none may be left
        assert _processes_naming(profile) == []
        assert not os.path.exists(profile)


@needs_chromium
def test_the_tree_is_killed_when_the_body_raises(tiny_site):
    with pytest.raises(RuntimeError), BrowserPages(tiny_site, pages=2) as browser:
        assert browser.wait_connected(60.0), browser.report()
        pids = browser.pids
        raise RuntimeError("the measured code failed")
    assert [pid for pid in pids | browser.pids if _running(pid)] == []


def test_children_reaped_between_samples_are_counted():
    # a root whose child burns 0.3 s of CPU and exits between the tree's two samples: the
    # child's time reaches the tree through the root's cutime
    burn = "import time\nwhile time.process_time() < 0.3:\n    pass\n"
    parent = f"import subprocess, sys, time\nsubprocess.run([sys.executable, '-c', {burn!r}])\nprint('done', flush=True)\ntime.sleep(30)\n"
    root = subprocess.Popen([sys.executable, "-c", parent], stdout=subprocess.PIPE, text=True)
    try:
        tree = browser_load._ProcessTree(root.pid)
        before = tree.sample(browser_load._read_proc_table())
        assert root.stdout.readline().strip() == "done"
        after = tree.sample(browser_load._read_proc_table())
    finally:
        root.kill()
        root.wait()
    assert (after - before) / os.sysconf("SC_CLK_TCK") >= 0.25


def test_without_chromium_it_says_not_measured_and_the_keys_are_none(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))  # an empty PATH ...
    monkeypatch.setattr(browser_load, "CHROMIUM_NAMES", ("chromium", "chromium-browser", "google-chrome"))  # ... and no /usr/bin
    assert find_chromium() is None
    with BrowserPages("http://127.0.0.1:9/") as browser:
        assert not browser.available
        assert not browser.wait_connected(0.1)
    report = browser.report()
    assert report.not_measured == NO_CHROMIUM == "not measured: no chromium found (apt-get install chromium)"
    assert report.cpu_share is None and report.cpu_s is None

    keys = bench.measure_browser_trial(duration_s=1.0)  # no chromium: no trial either
    assert {key: keys[key] for key in bench.BROWSER_KEYS} == dict.fromkeys(bench.BROWSER_KEYS)
    assert keys["browser_not_measured"] == NO_CHROMIUM
    rows = dict(bench_command._browser_rows(keys))
    assert list(rows.values()) == [NO_CHROMIUM]


def _quick_stats(**changes) -> dict:
    stats = {
        "synthetic_render_p95_ms": 4.0,
        "synthetic_render_total_p95_ms": 5.0,
        "vision_tracked_p95_ms": 5.0,
        "frames_processed_share": 1.0,
        "loop_lateness_p99_ms": 0.4,
        "lost_ticks": 0,
        "abort_reason": None,
        "frame_to_command_p99_ms": 16.0,
    }
    return {**stats, **changes}


def _verdict(stats: dict):
    return bench.keep_up_verdict(stats, frame_period_ms=1e3 / 30, tick_ms=20.0, capture_lead_ms=18.0)


def test_the_quick_verdict_names_each_failed_criterion():
    keeps_up, reasons, line = _verdict(_quick_stats())
    assert keeps_up and line.startswith("this machine keeps up: render+detect 10.0 ms of the 33 ms frame period")
    assert "loop lateness p99 0.4 ms of the 20 ms tick" in line and "frames 100 % processed" in line
    assert len(reasons) == 7
    failures = {
        "render+detect p95 21.0 ms > 16.7 ms": _quick_stats(synthetic_render_total_p95_ms=16.0),
        "capture to detection p95 19.0 ms > the longest capture lead, 18.0 ms": _quick_stats(synthetic_render_p95_ms=14.0, synthetic_render_total_p95_ms=6.0),
        "frame to command p99 35.0 ms > 30 ms": _quick_stats(frame_to_command_p99_ms=35.0),
        "frames 90 % processed < 95 %": _quick_stats(frames_processed_share=0.90),
        "loop lateness p99 2.50 ms > 2 ms": _quick_stats(loop_lateness_p99_ms=2.5),
        "3 lost ticks (none allowed)": _quick_stats(lost_ticks=3),
        "the trial aborted (vision_starved)": _quick_stats(abort_reason="vision_starved"),
    }
    for expected, stats in failures.items():
        keeps_up, reasons, line = _verdict(stats)
        assert not keeps_up and len(reasons) == 1 and reasons[0].startswith(expected), reasons
        assert line.startswith("this machine does NOT keep up: " + expected)
        assert line.endswith(f"({bench.KEEP_UP_ADVICE})")


QUICK_KEYS = {
    "machine",
    "synthetic_render_ms",
    "synthetic_render_p95_ms",
    "synthetic_render_total_ms",
    "synthetic_render_total_p95_ms",
    "vision_tracked_ms",
    "vision_tracked_p95_ms",
    "vision_full_frame_ms",
    "vision_full_frame_p95_ms",
    "ik_p50_ms",
    "ik_p99_ms",
    "trial_duration_s",
    "frames_processed_share",
    "lost_ticks",
    "loop_lateness_p99_ms",
    "overruns",
    "frame_to_command_p50_ms",
    "frame_to_command_p99_ms",
    "abort_reason",
    "log_bytes_per_s",
    "keeps_up",
    "keeps_up_reasons",
    "verdict",
}


@pytest.mark.slow  # a trial of many seconds: .ci/run runs it after the default suite
@pytest.mark.timeout(180)
def test_quick_bench_json_as_a_command():
    """The whole `nao-lab bench --quick --json` (~15 s; on its own: it runs a live trial)."""
    result = subprocess.run([sys.executable, "-m", "nao_lab.cli", "bench", "--quick", "--json"], capture_output=True, text=True, timeout=170)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    stats = json.loads(result.stdout)
    assert set(stats) == QUICK_KEYS
    assert isinstance(stats["keeps_up"], bool)
    assert stats["keeps_up_reasons"] and all(isinstance(reason, str) for reason in stats["keeps_up_reasons"])
    assert stats["verdict"].startswith("this machine keeps up" if stats["keeps_up"] else "this machine does NOT keep up")
    assert stats["vision_full_frame_ms"] > 0 and stats["vision_tracked_ms"] > 0 and stats["ik_p99_ms"] > 0
    # log format 3 at 5 Hz of 1080p JPEG (about 0.12 MB each at quality 55) and 50 Hz state in
    # zstd chunks: the issue's 0.8 MB/s at most (format 2 logged about 1.7 MB/s); the images'
    # 0.55 MB/s at least
    assert 0.5e6 < stats["log_bytes_per_s"] <= 0.8e6


@pytest.mark.parametrize("argv", [["--trial-duration", "-1"], ["--trial-duration", "abc"], ["--trial-duration", "0"], ["--quick", "--trial-duration", "nan"]])
def test_bad_arguments_exit_2_in_one_line(capsys, argv):
    try:
        code = main(["bench", *argv])
    except SystemExit as exit_:  # argparse's own errors
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2
    assert "Traceback" not in err
    errors = [line for line in err.splitlines() if "error:" in line]
    assert len(errors) == 1, err
    assert errors[0].startswith("nao-lab bench: error:")
    assert "--trial-duration" in errors[0] and argv[-1] in errors[0]
