"""Benchmark: the default live trial on a lab laptop under the loads a lab puts beside it.

Each run is `nao-lab run-trial --json --dashboard-port P --output <tmpdir>` (the default 30 s
live trial, its dashboard served, logged) as a subprocess, under one load:

* ``none``: the dashboard served, no page open;
* ``page``: one chromium page of the live dashboard (1920x1080, headless);
* ``pages3``: three such pages, each its own chromium instance;
* ``busy19``: two busy loops at nice 19 (background work), no page;
* ``busy0``: two busy loops at nice 0 (a program competing as an equal), no page.

The pages open once the trial's dashboard answers, so they watch the trial from its start
(the page's own start-up overlaps the trial's move to the start posture); chromium's CPU
share (CPU-seconds per second of all its processes, 1.0 = one core) is measured from the
pages' connection plus :data:`nao_lab.trial.bench.PAGE_SETTLE_S` to the trial's end. The busy
loops start before the trial and stop after it.

Per run: frames processed share, lost ticks, loop lateness p99, frame-to-command p50/p99,
rms x error, abort reason, chromium CPU; per load the min/max over the runs and the pass
marks (every run must meet them). ``--fast-ratio``: also the real-time factor of
`nao-lab run-trial --fast --json --no-dashboard` (target >= 3x real time).

Usage::

    python tools/bench_live_load.py [--loads none,page,pages3,busy19,busy0] [--runs 5]
        [--duration 30] [--extra-args "--seed 3"] [--fast-ratio] [--json]

A run is 30 s plus ~5 s of start-up: the default (5 loads x 5 runs) takes ~15 minutes.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import shlex
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass

from cpu_capacity import CpuCapacityError, cpu_capacity  # tools/, beside this script

from nao_lab.trial.bench import PAGE_CONNECT_TIMEOUT_S, PAGE_SETTLE_S, machine_description
from nao_lab.trial.browser_load import NO_CHROMIUM, BrowserPages, find_chromium

#: `nao-lab` from this interpreter, whatever the PATH holds.
NAO_LAB = (sys.executable, "-m", "nao_lab.cli")
#: How long the trial's dashboard may take to answer after the trial process starts [s].
DASHBOARD_ANSWER_TIMEOUT_S = 60.0
#: Beyond the trial's duration, how long a run may take before it is killed [s] (start-up,
#: the safe stop, closing the log).
RUN_MARGIN_S = 120.0
#: `--fast-ratio`: a simulated trial must run at least this many times faster than real time.
FAST_RATIO_TARGET = 3.0


@dataclass(frozen=True)
class Load:
    """What runs beside the trial."""

    name: str
    description: str
    pages: int = 0
    busy_loops: int = 0
    busy_nice: int = 0


LOADS = {
    load.name: load
    for load in (
        Load("none", "dashboard served, no page"),
        Load("page", "one chromium page 1920x1080", pages=1),
        Load("pages3", "three chromium pages 1920x1080", pages=3),
        Load("busy19", "two busy loops at nice 19, no page", busy_loops=2, busy_nice=19),
        Load("busy0", "two busy loops at nice 0, no page", busy_loops=2, busy_nice=0),
    )
}


@dataclass(frozen=True)
class Mark:
    """A pass mark: every run of its load must meet it."""

    text: str
    met: Callable[[dict], bool]


def _at_least(key: str, limit: float) -> Callable[[dict], bool]:
    return lambda run: run.get(key) is not None and run[key] >= limit


def _at_most(key: str, limit: float) -> Callable[[dict], bool]:
    return lambda run: run.get(key) is not None and run[key] <= limit


def _no_abort(run: dict) -> bool:
    return run.get("error") is None and run.get("abort_reason") is None


def _no_abort_but_starved(run: dict) -> bool:
    return run.get("error") is None and run.get("abort_reason") in (None, "vision_starved")


#: The targets of a lab laptop per load (``none`` is the baseline, with no mark of its own).
MARKS: dict[str, tuple[Mark, ...]] = {
    "none": (),
    "page": (
        Mark(">= 95 % frames", _at_least("frames_processed_share", 0.95)),
        Mark("0 lost ticks", _at_most("lost_ticks", 0)),
        Mark("lateness p99 <= 2 ms", _at_most("loop_lateness_p99_ms", 2.0)),
        Mark("rms x <= 3 mm", _at_most("rms_x_error_mm", 3.0)),
    ),
    "pages3": (Mark(">= 90 % frames", _at_least("frames_processed_share", 0.90)), Mark("no abort", _no_abort)),
    "busy19": (Mark(">= 90 % frames", _at_least("frames_processed_share", 0.90)), Mark("no abort", _no_abort)),
    "busy0": (Mark("no abort, or vision_starved", _no_abort_but_starved),),
}

#: The columns of the tables: (key, heading with its unit, format of a value).
COLUMNS = (
    ("frames_processed_share", "frames %", lambda v: f"{100 * v:.1f}"),
    ("lost_ticks", "lost ticks", lambda v: f"{v:d}"),
    ("loop_lateness_p99_ms", "lateness p99 ms", lambda v: f"{v:.2f}"),
    ("frame_to_command_p50_ms", "f2c p50 ms", lambda v: f"{v:.1f}"),
    ("frame_to_command_p99_ms", "f2c p99 ms", lambda v: f"{v:.1f}"),
    ("rms_x_error_mm", "rms x mm", lambda v: f"{v:.2f}"),
    ("chromium_cpu_share", "chromium cores", lambda v: f"{v:.2f}"),
)


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@contextlib.contextmanager
def busy_loops(count: int, niceness: int):
    """``count`` processes spinning at nice ``niceness``, until the context ends."""
    spin = f"import os\nos.nice({niceness})\nwhile True:\n    pass\n"
    processes = [subprocess.Popen([sys.executable, "-c", spin], stdin=subprocess.DEVNULL) for _ in range(count)]
    try:
        yield
    finally:
        for process in processes:
            process.kill()
            process.wait()


def _wait_answering(url: str, trial: subprocess.Popen) -> bool:
    """Poll the dashboard until it answers (True), the trial ends or the timeout passes."""
    deadline = time.monotonic() + DASHBOARD_ANSWER_TIMEOUT_S
    while time.monotonic() < deadline and trial.poll() is None:
        try:
            with urllib.request.urlopen(url + "api/health", timeout=1.0) as reply:
                if reply.status == 200:
                    return True
        except (urllib.error.URLError, OSError):
            pass
        time.sleep(0.1)
    return False


def _finish(trial: subprocess.Popen, timeout_s: float) -> str:
    """The trial's stdout once it ended (killed when it overstays ``timeout_s``)."""
    try:
        return trial.communicate(timeout=timeout_s)[0]
    except subprocess.TimeoutExpired:
        trial.kill()
        return trial.communicate()[0]


#: `--unprivileged`: the trial as a lab's user runs it, without the capability to raise its
#: priority (util-linux's setpriv drops CAP_SYS_NICE from a root shell).
UNPRIVILEGED = ("setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice")


def run_once(load: Load, duration_s: float | None, extra_args: list[str], prefix: tuple[str, ...] = ()) -> dict:
    """One trial under ``load``: its metrics (a run that printed none has ``error``)."""
    port = _free_port()
    url = f"http://127.0.0.1:{port}/"
    timeout_s = (duration_s or 30.0) + RUN_MARGIN_S
    with tempfile.TemporaryDirectory() as output, tempfile.TemporaryFile("w+") as stderr, busy_loops(load.busy_loops, load.busy_nice):
        command = [*prefix, *NAO_LAB, "run-trial", "--json", "--dashboard-port", str(port), "--output", output, *extra_args]
        if duration_s is not None:
            command += ["--duration", f"{duration_s:g}"]
        # stderr (the progress lines) to a file: a pipe nobody reads would fill and stall the trial
        trial = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=stderr, text=True)
        chromium = None
        if load.pages and _wait_answering(url, trial):
            with BrowserPages(url, load.pages) as browser:
                if browser.wait_connected(PAGE_CONNECT_TIMEOUT_S):
                    time.sleep(PAGE_SETTLE_S)
                    browser.restart_measurement()
                out = _finish(trial, timeout_s)
                chromium = browser.report()  # at the trial's end, before the pages are closed
        else:
            out = _finish(trial, timeout_s)
        stderr.seek(0)
        err_lines = [line for line in stderr.read().splitlines() if line.strip()]
    run = {"load": load.name, "exit_code": trial.returncode}
    try:
        metrics = json.loads(out)
    except json.JSONDecodeError:
        return {**run, "error": f"exit code {trial.returncode}: {(err_lines or ['no output'])[-1][:200]}"}
    captured = metrics.get("frames_captured")
    rms_x = metrics.get("rms_x_error_m")
    run.update(
        frames_processed_share=metrics["frames_processed"] / captured if captured else None,
        lost_ticks=metrics.get("lost_ticks"),
        loop_lateness_p99_ms=metrics.get("loop_lateness_p99_ms"),
        frame_to_command_p50_ms=metrics.get("frame_to_command_p50_ms"),
        frame_to_command_p99_ms=metrics.get("frame_to_command_p99_ms"),
        rms_x_error_mm=None if rms_x is None or not math.isfinite(rms_x) else 1e3 * rms_x,
        abort_reason=metrics.get("abort_reason"),
        priorities=(metrics.get("priorities") or {}).get("mode"),
        chromium_cpu_share=None if chromium is None else chromium.cpu_share,
        chromium_not_measured=None if chromium is None else chromium.not_measured,
        error=None,
    )
    if load.pages and chromium is None:
        run["chromium_not_measured"] = "not measured: the trial's dashboard did not answer"
    return run


def fast_ratio(runs: int, duration_s: float | None, extra_args: list[str]) -> dict:
    """The real-time factor of `run-trial --fast --no-dashboard`, per run, against its target."""
    factors, errors = [], []
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as output:
            command = [*NAO_LAB, "run-trial", "--fast", "--json", "--no-dashboard", "--output", output, *extra_args]
            if duration_s is not None:
                command += ["--duration", f"{duration_s:g}"]
            result = subprocess.run(command, capture_output=True, text=True, timeout=(duration_s or 30.0) + RUN_MARGIN_S)
        try:
            factors.append(json.loads(result.stdout)["realtime_factor"])
        except (json.JSONDecodeError, KeyError):
            errors.append(f"exit code {result.returncode}")
    met = bool(factors) and not errors and min(factors) >= FAST_RATIO_TARGET
    return {"realtime_factors": factors, "errors": errors, "target": f">= {FAST_RATIO_TARGET:g}x real time", "pass": met}


def summarise(load: str, runs: list[dict]) -> dict:
    """Min/max of every column over the runs of ``load``, and its marks (met by every run)."""
    spans = {}
    for key, _heading, _format in COLUMNS:
        values = [run[key] for run in runs if run.get(key) is not None]
        spans[key] = {"min": min(values), "max": max(values)} if values else None
    marks = [{"mark": mark.text, "pass": all(mark.met(run) for run in runs)} for mark in MARKS[load]]
    aborts = sorted({str(run.get("abort_reason") or run.get("error")) for run in runs if run.get("abort_reason") or run.get("error")})
    return {"runs": len(runs), "spans": spans, "aborts": aborts, "marks": marks}


def _cell(run: dict, key: str, format_value) -> str:
    value = run.get(key)
    if value is None:
        return "n/a"
    return format_value(value)


def print_tables(report: dict) -> None:
    """The per-run table, then the summary, then the pass marks."""
    headings = ["load", "run", *(heading for _key, heading, _format in COLUMNS), "abort"]
    rows = []
    for load in report["loads"]:
        for index, run in enumerate(report["runs"][load], 1):
            abort = run.get("error") or run.get("abort_reason") or "none"
            rows.append([load, str(index), *(_cell(run, key, fmt) for key, _h, fmt in COLUMNS), abort])
    modes = sorted({run.get("priorities") or "n/a" for runs in report["runs"].values() for run in runs})
    who = "without CAP_SYS_NICE" if report.get("unprivileged") else "as this user"
    print(f"live trials under load on {report['machine']} ({report['duration']} each; {who}, priorities: {', '.join(modes)})")
    _print_grid(headings, rows)
    print()
    print("summary: min..max over the runs")
    rows = []
    for load in report["loads"]:
        summary = report["summary"][load]
        cells = []
        for key, _heading, fmt in COLUMNS:
            span = summary["spans"][key]
            cells.append("n/a" if span is None else f"{fmt(span['min'])}..{fmt(span['max'])}")
        rows.append([load, str(summary["runs"]), *cells, ", ".join(summary["aborts"]) or "none"])
    _print_grid(["load", "runs", *(heading for _key, heading, _format in COLUMNS), "aborts"], rows)
    print()
    print("pass marks (every run must meet them):")
    for load in report["loads"]:
        marks = report["summary"][load]["marks"]
        text = "; ".join(f"{m['mark']} {'PASS' if m['pass'] else 'FAIL'}" for m in marks) or "no mark (the baseline)"
        print(f"  {load:<7} {LOADS[load].description}: {text}")
    notes = sorted({run["chromium_not_measured"] for runs in report["runs"].values() for run in runs if run.get("chromium_not_measured")})
    for note in notes:
        print(f"chromium: {note}")
    if "fast_ratio" in report:
        fast = report["fast_ratio"]
        factors = ", ".join(f"{factor:.2f}x" for factor in fast["realtime_factors"]) or "none"
        errors = f" ({', '.join(fast['errors'])})" if fast["errors"] else ""
        print(f"run-trial --fast real-time factor: {factors}{errors}; target {fast['target']}: {'PASS' if fast['pass'] else 'FAIL'}")


def _print_grid(headings: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(str(cell)) for cell in column) for column in zip(headings, *rows)]
    for line in (headings, *rows):
        print("  ".join(f"{cell:<{width}}" for cell, width in zip(line, widths)).rstrip())


def _parse_loads(text: str) -> list[str]:
    names = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in names if name not in LOADS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"unknown load {', '.join(unknown) or '(none given)'}; choose from {','.join(LOADS)}")
    return names


def _share(text: str) -> float:
    value = float(text)
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"a share of this machine's CPU in (0, 1], got {text}")
    return value


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _positive_seconds(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text}")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loads", type=_parse_loads, default=list(LOADS), help=f"comma-separated, of {','.join(LOADS)} (default: all)")
    parser.add_argument("--runs", type=_positive_int, default=5, help="runs per load (default 5)")
    parser.add_argument("--duration", type=_positive_seconds, help="trial length [s] (default: the config's, 30)")
    parser.add_argument("--extra-args", default="", help='more arguments of run-trial, e.g. "--seed 3"')
    parser.add_argument("--fast-ratio", action="store_true", help="also the real-time factor of run-trial --fast --no-dashboard")
    parser.add_argument(
        "--unprivileged", action="store_true", help="run the trials without CAP_SYS_NICE (as a lab's user: no real-time priority), by setpriv from root"
    )
    parser.add_argument(
        "--cpu-capacity",
        type=_share,
        help="run everything (trials, chromium, busy loops) with this share of the machine's CPU, e.g. 0.5 for a laptop half as fast (root; tools/cpu_capacity.py)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    extra_args = shlex.split(args.extra_args)
    prefix: tuple[str, ...] = ()
    if args.unprivileged:
        import os
        import shutil

        if shutil.which("setpriv") is None or os.geteuid() != 0:
            parser.error("--unprivileged drops CAP_SYS_NICE with util-linux's setpriv, from root")
        prefix = UNPRIVILEGED
    if any(LOADS[name].pages for name in args.loads) and find_chromium() is None:
        print(f"bench_live_load: chromium: {NO_CHROMIUM}", file=sys.stderr)
    report: dict = {
        "machine": machine_description(),
        "duration": f"{args.duration:g} s" if args.duration else "30 s (default)",
        "unprivileged": bool(args.unprivileged),
        "cpu_capacity": args.cpu_capacity,
        "loads": args.loads,
        "runs": {},
        "summary": {},
    }
    with contextlib.ExitStack() as stack:
        if args.cpu_capacity is not None:
            try:
                stack.enter_context(cpu_capacity(args.cpu_capacity))
            except (CpuCapacityError, OSError) as error:
                parser.error(f"--cpu-capacity: {error}")
        _run_loads(args, extra_args, prefix, report)
    if args.json:
        json.dump(report, sys.stdout, indent=2, default=float)
        sys.stdout.write("\n")
    else:
        print_tables(report)
    return 0


def _run_loads(args, extra_args: list[str], prefix: tuple[str, ...], report: dict) -> None:
    for name in args.loads:
        runs = []
        for index in range(args.runs):
            print(f"bench_live_load: {name} ({LOADS[name].description}), run {index + 1}/{args.runs} ...", file=sys.stderr, flush=True)
            runs.append(run_once(LOADS[name], args.duration, extra_args, prefix))
        report["runs"][name] = runs
        report["summary"][name] = summarise(name, runs)
    if args.fast_ratio:
        print("bench_live_load: run-trial --fast ...", file=sys.stderr, flush=True)
        report["fast_ratio"] = fast_ratio(args.runs, args.duration, extra_args)


if __name__ == "__main__":
    sys.exit(main())
