"""Inter-process plumbing shared by the helper processes (recorder, vision, dashboard)."""

from __future__ import annotations

import os
from typing import Any

from nao_lab.priorities import HELPER_NICE, yield_this_thread


def enlarge_pipe(fd: int, size_bytes: int = 1 << 20) -> None:
    """Give a pipe room for a whole 1080p JPEG (Linux), so one write() sends a whole message.

    With the default 64 KiB a large message goes in pieces, and a reader that saw the first
    bytes waits for a writer that may not be scheduled: that wait would land in a control tick.
    """
    try:
        import fcntl

        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), size_bytes)
    except (ImportError, OSError):
        pass  # other systems, or a lower pipe-max-size: smaller writes, same correctness


def send_quietly(connection: Any, message: Any) -> None:
    """Send ``message`` on a pipe whose other end may be gone (reporting a failure, or telling
    a worker to stop): a broken pipe then is no news."""
    try:
        connection.send(message)
    except OSError:
        pass


def stop_process(process: Any, wait_s: float = 5.0) -> None:
    """Give a worker process ``wait_s`` to finish, then kill it, so that closing never hangs."""
    process.join(timeout=wait_s)
    if process.is_alive():
        process.kill()
        process.join(timeout=2.0)


def yield_to_the_control_loop(niceness: int = HELPER_NICE) -> None:
    """Put this helper process (the dashboard server) after the trial and any ordinary
    program (see :mod:`nao_lab.priorities`), and on the last core only, so that the loop's
    core is its own when it wakes. Where the system cannot do either, nothing changes."""
    yield_this_thread(niceness)
    keep_to_the_last_core()


def keep_to_the_last_core() -> None:
    """Run this thread (and the threads it starts) on the last core only: the control loop
    keeps to the first (:func:`nao_lab.trial.runner`), so neither preempts the other."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) >= 2:
            os.sched_setaffinity(0, {cpus[-1]})
    except (OSError, AttributeError):
        pass


def name_this_process(name: str) -> None:
    """Give this process a name that ``ps``, ``top`` and ``/proc/PID/comm`` show (Linux; at
    most 15 bytes): a lab can tell the log writer, the vision worker and the dashboard apart
    from the trial itself. Elsewhere, nothing."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_name = 15
        libc.prctl(pr_set_name, name.encode()[:15], 0, 0, 0)
    except (OSError, AttributeError):
        pass
