"""Real browser pages as a load: headless chromium pages of a URL, and chromium's CPU time.

A lab watches a trial in a browser on the laptop that runs it, so a benchmark of that laptop
must carry a real browser page, not a client that only fetches the page's data. Each page
here is a chromium instance of its own (its own temporary profile), 1920x1080, so that every
page is a visible, rendering page: tabs of one window would be background tabs, which chromium
throttles, and would understate the load. Playwright is not used (it is a test-only
dependency): chromium is started as a plain process.

Chromium's own CPU time is that of each instance's whole process tree (browser, zygotes,
renderers, GPU and utility processes), read from ``/proc/<pid>/stat``: per process its
utime+stime and its reaped children's cutime+cstime, so that a process that exits between
two samples is counted by the parent that reaped it. A process is kept in its tree once seen
(an orphan re-parented to init still counts), and one reaped outside the tree counts with its
last sampled time. The share is CPU-seconds per second of wall time: 1.0 is one core. The
sampler is a thread of the caller's process (one scan of /proc each :data:`SAMPLE_PERIOD_S`).

Where no chromium is installed the load does nothing and says "not measured: ..."; the
instances are killed, their whole trees, when the context ends, also on an exception.

Open the pages before a trial's loop starts: chromium inherits the CPU affinity and
scheduling of the thread that starts it, and the loop pins itself to the first core.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

#: No network of its own (no updates, sync, QUIC probes: a lab's network may be closed, and
#: their traffic is no part of the page's load), no GPU. No sandbox: it needs user
#: namespaces, which containers and some lab machines do not give. (The browser tests drive
#: chromium with these too.)
CHROMIUM_QUIET_FLAGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
#: Every instance: headless (the new mode renders as a visible window does), one 1080p window.
CHROMIUM_FLAGS = ("--headless=new", "--window-size=1920,1080", *CHROMIUM_QUIET_FLAGS)
#: Where chromium is looked for: on the PATH, Debian's launcher, then the other names.
CHROMIUM_NAMES = ("chromium", "/usr/bin/chromium", "chromium-browser", "google-chrome")
#: What is said where there is no chromium.
NO_CHROMIUM = "not measured: no chromium found (apt-get install chromium)"
#: How often the process trees are sampled [s]: for processes that leave the tree between
#: samples (those reaped inside it are counted exactly at any rate). One scan of /proc costs
#: ~2.5 ms of CPU on a 2-core laptop, so 0.5 s keeps the sampler under 1 % of a core.
SAMPLE_PERIOD_S = 0.5
#: How long the instances get to die once killed before the load gives up waiting [s].
KILL_WAIT_S = 5.0

_CLOCK_TICKS_PER_S = os.sysconf("SC_CLK_TCK")
#: TCP state "established" in /proc/net/tcp.
_TCP_ESTABLISHED = "01"


def find_chromium() -> str | None:
    """The chromium (or Chrome) executable of this machine, or None."""
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


@dataclass(frozen=True)
class BrowserLoadReport:
    """Chromium's CPU over a measurement window.

    Attributes:
        pages: Pages open (chromium instances).
        cpu_s: CPU time of all their processes in the window [s] (None: not measured).
        wall_s: Length of the window [s] (None: not measured).
        cpu_share: cpu_s / wall_s: CPU-seconds per second, 1.0 = one core (None: not measured).
        not_measured: Why there is no measurement ("not measured: ..."), else None.
    """

    pages: int
    cpu_s: float | None
    wall_s: float | None
    cpu_share: float | None
    not_measured: str | None = None


def _read_proc_table() -> dict[int, tuple[int, int, int, str]]:
    """Every process now: pid -> (ppid, own ticks utime+stime, reaped children's ticks
    cutime+cstime, state letter)."""
    table = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as stat:
                data = stat.read()
        except OSError:
            continue  # it exited while we listed
        # the command name (field 2) is in parentheses and may hold spaces: split after it
        fields = data[data.rindex(b")") + 2 :].split()
        ppid, utime, stime, cutime, cstime = int(fields[1]), int(fields[11]), int(fields[12]), int(fields[13]), int(fields[14])
        table[int(name)] = (ppid, utime + stime, cutime + cstime, fields[0].decode())
    return table


class _ProcessTree:
    """The CPU ticks of one process tree so far, from repeated samples of /proc.

    The total is the sum over its live processes of own + reaped children's ticks, plus the
    last sampled ticks of members reaped by a process outside the tree (re-parented orphans).
    """

    def __init__(self, root_pid: int):
        self.root_pid = root_pid
        self._members: dict[int, tuple[int, int]] = {}  # pid -> (last ppid, last own+children ticks)
        self._lost_ticks = 0  # members reaped outside the tree, at their last sample
        self._total_ticks = 0

    @property
    def pids(self) -> set[int]:
        """Every pid seen in the tree, alive or not."""
        return set(self._members) | {self.root_pid}

    def sample(self, table: dict[int, tuple[int, int, int, str]]) -> int:
        """Update from one /proc table; the tree's CPU ticks so far."""
        children: dict[int, list[int]] = {}
        for pid, (ppid, *_rest) in table.items():
            children.setdefault(ppid, []).append(pid)
        # the root's descendants now, and every member seen before that is still alive (an
        # orphan re-parented to init) with its own descendants
        members: set[int] = set()
        pending = [self.root_pid, *self._members]
        while pending:
            pid = pending.pop()
            if pid in table and pid not in members:
                members.add(pid)
                pending.extend(children.get(pid, ()))
        for pid, (last_ppid, last_ticks) in self._members.items():
            # gone: its reaper's cutime holds it if the reaper was one of ours, else it is lost
            if pid not in table and last_ppid not in self._members and pid != self.root_pid:
                self._lost_ticks += last_ticks
        self._members = {pid: (table[pid][0], table[pid][1] + table[pid][2]) for pid in members}
        live_ticks = sum(ticks for _ppid, ticks in self._members.values())
        # never backwards: a child reaped between reading it and reading its parent dips once
        self._total_ticks = max(self._total_ticks, live_ticks + self._lost_ticks)
        return self._total_ticks


class _Instance:
    """One chromium instance with a profile of its own, showing one page."""

    def __init__(self, executable: str, url: str):
        self.profile = Path(tempfile.mkdtemp(prefix="nao-lab-chromium-"))
        self.log_path = self.profile / "chromium.log"
        with open(self.log_path, "wb") as log:
            # a session of its own: the tree is one process group, killed as one
            self.process = subprocess.Popen(
                [executable, *CHROMIUM_FLAGS, f"--user-data-dir={self.profile}", url],
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        self.tree = _ProcessTree(self.process.pid)

    def exit_reason(self) -> str | None:
        """Why it is no longer running ("chromium exited ..."), or None while it runs."""
        code = self.process.poll()
        if code is None:
            return None
        try:
            lines = [line for line in self.log_path.read_text(errors="replace").splitlines() if line.strip()]
        except OSError:
            lines = []
        return f"chromium exited (code {code})" + (f": {lines[-1].strip()[:200]}" if lines else "")

    def kill(self) -> None:
        """Kill the whole tree (its process group and every process seen in it), reap the
        root, and remove the profile."""
        deadline = time.monotonic() + KILL_WAIT_S
        while True:
            running = self._running_pids()
            if not running or time.monotonic() > deadline:
                break
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.process.pid, signal.SIGKILL)  # the group: also children not sampled yet
            for pid in running:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.kill(pid, signal.SIGKILL)
            time.sleep(0.05)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.process.wait(timeout=KILL_WAIT_S)
        shutil.rmtree(self.profile, ignore_errors=True)

    def _running_pids(self) -> set[int]:
        """The instance's live processes: its tree as sampled and as /proc shows it now, each
        checked by the profile its command line names (a pid reused since is not ours)."""
        marker = str(self.profile).encode()
        running = set()
        for pid in self.tree.pids | _descendants(self.process.pid):
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as cmdline:
                    ours = marker in cmdline.read()
            except OSError:
                continue
            if ours and _alive(pid):
                running.add(pid)
        return running


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie does not: it only waits to be reaped)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as stat:
            data = stat.read()
    except OSError:
        return False
    return data[data.rindex(b")") + 2 :].split()[0] != b"Z"


def _descendants(root_pid: int) -> set[int]:
    """The live descendants of ``root_pid`` now, itself included if alive."""
    table = _read_proc_table()
    children: dict[int, list[int]] = {}
    for pid, (ppid, *_rest) in table.items():
        children.setdefault(ppid, []).append(pid)
    found, pending = set(), [root_pid]
    while pending:
        pid = pending.pop()
        if pid in table and table[pid][3] != "Z" and pid not in found:
            found.add(pid)
            pending.extend(children.get(pid, ()))
    return found


def _established_ports(pids: set[int]) -> set[int]:
    """The remote ports of the established TCP connections held by ``pids``."""
    inodes = set()
    for pid in pids:
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) > 9 and fields[3] == _TCP_ESTABLISHED and fields[9] in inodes:
                ports.add(int(fields[2].rsplit(":", 1)[1], 16))
    return ports


class BrowserPages:
    """``pages`` headless chromium pages of ``url``, one instance each; a context manager.

    ::

        with BrowserPages(server.url, pages=1) as browser:
            browser.wait_connected()        # the pages hold a connection to the server
            browser.restart_measurement()   # from now on (start-up not counted)
            ...                             # the load runs
            report = browser.report()       # CPU share since the restart

    Without chromium (:attr:`available` False) entering does nothing and :meth:`report` says
    why in ``not_measured``.

    Args:
        url: The page.
        pages: How many pages (chromium instances).
        executable: The chromium to run (default: :func:`find_chromium`).
    """

    def __init__(self, url: str, pages: int = 1, executable: str | None = None):
        if pages < 1:
            raise ValueError(f"pages must be at least 1, got {pages}")
        self.url = url
        self.pages = pages
        self.executable = executable or find_chromium()
        self._instances: list[_Instance] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._sampler: threading.Thread | None = None
        self._window_start: tuple[float, int] | None = None  # (monotonic s, ticks) at the window's start
        self._last: tuple[float, int] | None = None  # (monotonic s, ticks) at the last sample
        self._closed_report: BrowserLoadReport | None = None
        self._failure: str | None = None

    @property
    def available(self) -> bool:
        """Whether there is a chromium to run."""
        return self.executable is not None

    @property
    def pids(self) -> set[int]:
        """Every process seen in the instances' trees (to check that none outlives the load)."""
        return set().union(*(instance.tree.pids for instance in self._instances)) if self._instances else set()

    @property
    def user_data_dirs(self) -> list[Path]:
        """The instances' temporary profiles (every process of an instance names its own in
        its command line; the profiles are removed on close)."""
        return [instance.profile for instance in self._instances]

    # ------------------------------------------------------------------ life
    def __enter__(self) -> BrowserPages:
        if not self.available:
            return self
        try:
            for _page in range(self.pages):
                self._instances.append(_Instance(self.executable, self.url))
        except OSError as error:  # found but not runnable: a measurement missing, not a crash
            self._failure = f"chromium could not start ({self.executable}: {error})"
            self._close()
            return self
        try:
            self._sample()
            self._window_start = self._last
            self._sampler = threading.Thread(target=self._sample_until_stopped, name="chromium-cpu", daemon=True)
            self._sampler.start()
        except BaseException:
            self._close()
            raise
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._close()

    def _close(self) -> None:
        self._stop.set()
        if self._sampler is not None:
            self._sampler.join()
        if self._instances and self._closed_report is None:
            # the window ends before the kill: shutting down is no part of the load
            self._closed_report = self.report()
        for instance in self._instances:
            instance.kill()

    # ------------------------------------------------------------------ measurement
    def _sample(self) -> None:
        table = _read_proc_table()
        with self._lock:
            ticks = sum(instance.tree.sample(table) for instance in self._instances)
            self._last = (time.monotonic(), ticks)
            if self._failure is None:
                self._failure = next(filter(None, (instance.exit_reason() for instance in self._instances)), None)

    def _sample_until_stopped(self) -> None:
        while not self._stop.wait(SAMPLE_PERIOD_S):
            self._sample()

    def restart_measurement(self) -> None:
        """Start the measurement window now (e.g. once the pages have loaded)."""
        if self._instances and self._closed_report is None:
            self._sample()
            self._window_start = self._last

    def report(self) -> BrowserLoadReport:
        """Chromium's CPU from the window's start (the opening, or the last
        :meth:`restart_measurement`) to now, or to the close once closed."""
        if self._closed_report is not None:
            return self._closed_report
        if not self.available:
            return BrowserLoadReport(self.pages, None, None, None, NO_CHROMIUM)
        if not self._instances or self._window_start is None:
            why = self._failure or "the pages were never opened"
            return BrowserLoadReport(self.pages, None, None, None, f"not measured: {why}")
        self._sample()
        if self._failure is not None:  # an instance that died took its page's load with it
            return BrowserLoadReport(self.pages, None, None, None, f"not measured: {self._failure}")
        (start_s, start_ticks), (now_s, now_ticks) = self._window_start, self._last
        wall_s = now_s - start_s
        cpu_s = (now_ticks - start_ticks) / _CLOCK_TICKS_PER_S
        return BrowserLoadReport(self.pages, cpu_s, wall_s, cpu_s / wall_s if wall_s > 0 else None)

    # ------------------------------------------------------------------ the pages' connections
    def connected(self) -> bool:
        """Whether every instance holds an established connection to the URL's port (the
        page loaded, and the live page keeps its WebSocket open)."""
        port = urllib.parse.urlsplit(self.url).port
        if port is None or not self._instances:
            return False
        return all(port in _established_ports(_descendants(instance.process.pid)) for instance in self._instances)

    def wait_connected(self, timeout_s: float = 30.0) -> bool:
        """Wait until :meth:`connected` (True), an instance exits or ``timeout_s`` passes (False)."""
        deadline = time.monotonic() + timeout_s
        while self._instances and time.monotonic() < deadline:
            if any(instance.exit_reason() for instance in self._instances):
                return False
            if self.connected():
                return True
            time.sleep(0.2)
        return False
