"""Who gets the CPU during a live trial: the control loop and vision first, all else after.

On a lab's laptop the trial shares two cores with a browser showing its own dashboard, an
editor and Choregraphe. The order this module sets up:

1. the control loop (the trial's main thread) and the vision worker: real-time scheduling
   (SCHED_FIFO, the loop above vision) where the user allows it, else a negative nice where
   allowed, else the ordinary priority (nice 0) of any program the user runs;
2. the trial's helpers after any ordinary program: the dashboard server and the live view's
   JPEG encoder at nice +:data:`HELPER_NICE`, the log writer at nice +:data:`WRITER_NICE`
   (its queue is long, see :mod:`nao_lab.log.writer`; not SCHED_IDLE: beside two busy
   programs an idle-class writer got a few thousandths of a core, and a 30 s trial's log was
   still not written two minutes after the trial).

An unprivileged process may always lower its own priority, never raise it: so vision runs at
the loop's priority, not below it (a browser at nice 0 would otherwise take its core), and the
helpers give way. Real-time scheduling needs one of, run once by the lab::

    sudo setcap cap_sys_nice+ep "$(readlink -f "$(which python3)")"    # this interpreter may
    # or, in /etc/security/limits.d/nao-lab.conf: "<user> - rtprio 20" (log in again: `ulimit -r` says 20)

``trial.realtime: auto`` (the default) takes what is allowed and says which, ``off`` keeps the
ordinary priority for loop and vision (the helpers still give way). The kernel keeps 5 % of
each second for ordinary tasks whatever the real-time ones do (sched_rt_runtime_us), and the
loop sleeps most of each tick, so a real-time loop cannot lock the machine up.

Scheduling is per thread on Linux (``pid`` 0 below is the calling thread). The threads of one
process share its GIL: a thread preempted by a browser while it holds the GIL would hold up
the loop (or the detection) as surely as the browser itself. So under real time a favoured
thread's companions (the log's and the dashboard's feeder threads beside the loop, the JPEG
encoder beside the detection) run on its cores at the lowest real-time priority
(:data:`COMPANION_RT_PRIORITY`): they run whenever the favoured thread waits, and give the GIL
back at once when it wakes. Elsewhere than Linux nothing changes, and says so.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass
from typing import Literal

#: Real-time priorities (SCHED_FIFO, 1-99): the loop preempts vision, both preempt the rest,
#: and their processes' other threads come just after them.
LOOP_RT_PRIORITY = 20
VISION_RT_PRIORITY = 10
COMPANION_RT_PRIORITY = 1
#: The nice of the loop and vision where a negative nice is allowed but real time is not.
FAVOURED_NICE = -5
#: The nice of the trial's helpers: the dashboard server, the live view's encoder.
HELPER_NICE = 10
#: The nice of the log writer: after the loop and vision, yet a share of the CPU against a
#: busy program (nice 0 weighs 3x nice +5): the log of a trial is written whatever else runs.
WRITER_NICE = 5
#: Without real time the loop wakes this long before each tick and waits on the CPU [s]: a
#: woken task waits for the running one's time slice (a browser's, 1-4 ms p99 here), one that
#: is already running does not. It costs 7.5 % of a core at 50 Hz; real time needs none.
WAKE_SPIN_S = 0.0015
#: The GIL's switch interval in a trial's loop and vision processes [s] (CPython's default is
#: 5 ms, a quarter of a tick): a thread woken for its work (the loop for its tick, the detection
#: for a frame) gets the GIL from a helper thread of its process (the log's feeder, the
#: encoder and its camera checks) within this.
GIL_SWITCH_INTERVAL_S = 0.0005
#: What the lab runs once to allow real-time scheduling (said when it is not allowed).
REALTIME_HINT = (
    'allow real-time scheduling once: sudo setcap cap_sys_nice+ep "$(readlink -f "$(which python3)")", or rtprio 20 in /etc/security/limits.d (ulimit -r)'
)

Mode = Literal["realtime", "nice", "normal"]


@dataclass(frozen=True)
class PriorityPlan:
    """The priorities a live trial runs with (decided once, before the trial, by probing).

    Attributes:
        requested: ``trial.realtime``: "auto" or "off".
        mode: What loop and vision get: "realtime" (SCHED_FIFO), "nice" (a negative nice) or
            "normal" (nice 0, as any program).
        detail: Why, for a person (what was allowed, and how to allow more).
    """

    requested: str = "off"
    mode: Mode = "normal"
    detail: str = "ordinary priority"

    def for_role(self, role: str) -> str:
        """The priority of ``role`` ("loop", "vision", "companion", "helper", "writer") in words."""
        if role == "writer":
            return f"nice +{WRITER_NICE}"
        if role == "helper" or (role == "companion" and self.mode != "realtime"):
            return f"nice +{HELPER_NICE}"
        if role == "companion":
            return f"SCHED_FIFO {COMPANION_RT_PRIORITY}"
        if self.mode == "realtime":
            return f"SCHED_FIFO {LOOP_RT_PRIORITY if role == 'loop' else VISION_RT_PRIORITY}"
        return f"nice {FAVOURED_NICE}" if self.mode == "nice" else "nice 0"

    @property
    def loop_on_first_core(self) -> bool:
        """Whether the loop keeps to the first core (vision and the dashboard server keep to
        the last): under real time, where nothing ordinary can hold the loop's core. Without
        it a browser may be running on that core when the loop wakes, and a loop free to take
        the other core when that one is idle waited less: unprivileged beside one page, six
        rounds side by side, loop lateness p99 0.53-2.53 ms (median 1.0) against 1.43-2.65
        (median 1.8) on the first core only, lower in each round. Beside two busy programs at
        nice 0, which leave no core idle, it waits more (6.9-10.2 ms against 3.8-5.4, three
        rounds; no tick lost either way): a lab's laptop runs a browser more often."""
        return self.mode == "realtime"

    @property
    def wake_spin_s(self) -> float:
        """How early the loop wakes before each tick to wait on the CPU [s] (:data:`WAKE_SPIN_S`)."""
        return 0.0 if self.mode == "realtime" else WAKE_SPIN_S

    def as_metadata(self) -> dict[str, str]:
        """The plan for the log's metadata (strings)."""
        return {
            "requested": self.requested,
            "mode": self.mode,
            "detail": self.detail,
            "loop": self.for_role("loop"),
            "vision": self.for_role("vision"),
            "dashboard_server": self.for_role("helper"),
            "live_view_encoder": self.for_role("companion"),
            "log_writer": self.for_role("writer"),
            "autogroup": _autogroup(),
            "loop_wakes_early_ms": f"{1e3 * self.wake_spin_s:g}",
            "loop_cores": "the first" if self.loop_on_first_core else "any",
        }


def plan_priorities(requested: str = "auto") -> PriorityPlan:
    """What this process may have: probed in a throwaway thread, so nothing here changes.

    Args:
        requested: "auto" (the best allowed) or "off" (the ordinary priority).
    """
    if requested == "off":
        return PriorityPlan("off", "normal", "trial.realtime is off: the loop and vision at nice 0, the helpers below")
    if _probe(lambda: _set_fifo(LOOP_RT_PRIORITY)):
        return PriorityPlan(requested, "realtime", f"real-time scheduling allowed: loop SCHED_FIFO {LOOP_RT_PRIORITY}, vision {VISION_RT_PRIORITY}")
    if _probe(lambda: _set_nice(FAVOURED_NICE)):
        return PriorityPlan(
            requested, "nice", f"real-time scheduling not allowed, a negative nice is: loop and vision at nice {FAVOURED_NICE}; " + REALTIME_HINT
        )
    return PriorityPlan(
        requested, "normal", "neither real-time scheduling nor a negative nice is allowed: the loop and vision at nice 0, the helpers below; " + REALTIME_HINT
    )


def favour_this_thread(plan: PriorityPlan, role: str) -> str:
    """Give the calling thread the priority of ``role`` ("loop" or "vision") under ``plan``.

    Returns:
        What it got, in words, as the kernel has it (less than planned where it refused).
    """
    refused = ""
    try:
        if plan.mode == "realtime":
            _set_fifo(LOOP_RT_PRIORITY if role == "loop" else VISION_RT_PRIORITY)
        elif plan.mode == "nice":
            _set_nice(FAVOURED_NICE)
    except (OSError, AttributeError) as error:
        refused = f" ({plan.for_role(role)} refused: {error})"
    return describe_thread() + refused


def favour_companions(plan: PriorityPlan) -> list[int]:
    """This process's other threads on the calling thread's cores, and under real time at
    :data:`COMPANION_RT_PRIORITY` (see the module's note on the GIL): a companion that holds
    the GIL when the favoured thread wakes is then on its core, and runs at once to give it
    back, not after a browser's time slice on the other core.

    Returns:
        The thread ids changed (for :func:`ordinary_threads`).
    """
    me = threading.get_native_id()
    changed = []
    try:
        cpus = os.sched_getaffinity(0)
        tids = [int(name) for name in os.listdir("/proc/self/task")]
    except (OSError, AttributeError, ValueError):
        return []
    for tid in tids:
        if tid == me:
            continue
        try:
            if plan.mode == "realtime":
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(COMPANION_RT_PRIORITY))
            os.sched_setaffinity(tid, cpus)
            changed.append(tid)
        except (OSError, AttributeError):
            pass  # a thread that ended meanwhile, or a system that refuses: it keeps its own
    return changed


def ordinary_threads(tids: list[int]) -> None:
    """Threads :func:`favour_companions` changed back to the ordinary policy (their nice as it
    was), on every core."""
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            os.sched_setaffinity(tid, range(os.cpu_count() or 1))
        except (OSError, AttributeError):
            pass


def companion_this_thread(plan: PriorityPlan) -> str:
    """The calling thread as a companion of a favoured one whose cores it keeps: under real
    time the lowest real-time priority, else after any ordinary program (nice +10)."""
    if plan.mode == "realtime":
        try:
            _set_fifo(COMPANION_RT_PRIORITY)
            return f"SCHED_FIFO {COMPANION_RT_PRIORITY}"
        except (OSError, AttributeError):
            pass
    return yield_this_thread(HELPER_NICE)


def ordinary_this_thread() -> None:
    """Back to the ordinary policy at nice 0 where allowed (after the walk), else as it is."""
    try:
        _set_other()
        _set_nice(0)
    except (OSError, AttributeError):
        pass  # a nice can only be raised back with the privilege that lowered it


def yield_this_thread(niceness: int = HELPER_NICE) -> str:
    """The calling thread after any ordinary program: the ordinary policy (a thread made by a
    real-time one inherits real time) at nice ``niceness``. What it got, in words."""
    try:
        _set_other()
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), niceness)
        return f"nice +{niceness}"
    except (OSError, AttributeError) as error:
        return f"unchanged ({error})"


def describe_thread(tid: int = 0) -> str:
    """A thread's priority as the kernel has it, in the words :meth:`PriorityPlan.for_role`
    uses ("SCHED_FIFO 20", "nice 0", "nice +10", "SCHED_IDLE"); ``tid`` 0: the calling
    thread (any thread or process id of the machine may be given)."""
    try:
        policy = os.sched_getscheduler(tid)
        if policy in (getattr(os, "SCHED_FIFO", None), getattr(os, "SCHED_RR", None)):
            name = "SCHED_FIFO" if policy == os.SCHED_FIFO else "SCHED_RR"
            return f"{name} {os.sched_getparam(tid).sched_priority}"
        if policy == getattr(os, "SCHED_IDLE", None):
            return "SCHED_IDLE"
        nice = os.getpriority(os.PRIO_PROCESS, tid or threading.get_native_id())
    except (OSError, AttributeError):
        return "unknown"
    return f"nice {nice:+d}" if nice else "nice 0"


def _set_fifo(priority: int) -> None:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))


def _set_other() -> None:
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _set_nice(nice: int) -> None:
    os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)


def _probe(change) -> bool:
    """Whether ``change`` is allowed, tried in a thread of its own that ends at once (a
    thread's policy and nice are its own: the caller's stay as they are)."""
    allowed: list[bool] = []

    def attempt() -> None:
        try:
            change()
            allowed.append(True)
        except (OSError, AttributeError):
            allowed.append(False)

    thread = threading.Thread(target=attempt, name="nao-lab-priority-probe", daemon=True)
    thread.start()
    thread.join()
    return bool(allowed and allowed[0])


def _autogroup() -> str:
    """The scheduler's autogroup of this process (Linux): where it is on, nice counts only
    within one terminal session, and the sessions share the CPU evenly."""
    try:
        enabled = open("/proc/sys/kernel/sched_autogroup_enabled").read().strip() == "1"
        group = open("/proc/self/autogroup").read().strip()
    except OSError:
        return "n/a"
    return group if enabled else "off"
