"""A slower machine for a benchmark: this process and its children limited to a share of the
machine's CPU by the kernel's CFS bandwidth control (root; cgroup v2 or v1's cpu controller).

``with cpu_capacity(0.5):`` runs what follows (trials, chromium, busy loops: every process
started inside inherits the group) as on a machine with half of this one's CPU capacity: the
group may use 0.5 x cores x PERIOD_US of CPU time in each period, whichever cores it runs on.
It is not a slower clock: a thread runs at this machine's speed until the group's quota is
spent, then waits for the next period. The short period keeps those waits within a few ms,
which is what a laptop twice as slow, or one whose other programs take half of it, does to a
trial's deadlines. Real-time threads (the trial's loop, where allowed) get the same share of
each CPU. The group is removed, and this process moved back, when the block ends.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

#: The bandwidth period [us]: the longest a thread of the group can be held when the quota is
#: spent (the kernel's default, 100 ms, would stall a 50 Hz loop for whole periods).
PERIOD_US = 5000
_V2_ROOT = Path("/sys/fs/cgroup")
_V1_CPU = Path("/sys/fs/cgroup/cpu")


class CpuCapacityError(RuntimeError):
    """The limit cannot be set here (not root, no cgroup CPU controller)."""


def _v2_root() -> Path | None:
    for root in (_V2_ROOT, _V2_ROOT / "unified"):
        controllers = root / "cgroup.controllers"
        if controllers.exists() and "cpu" in controllers.read_text().split():
            return root
    return None


@contextlib.contextmanager
def cpu_capacity(share: float):
    """This process, and all it starts, limited to ``share`` (0 < share <= 1) of the CPU."""
    if not 0.0 < share <= 1.0:
        raise CpuCapacityError(f"the CPU capacity is a share of this machine's, in (0, 1], not {share:g}")
    if os.geteuid() != 0:
        raise CpuCapacityError("limiting the CPU capacity needs root (a cgroup of the kernel's CPU controller)")
    quota_us = max(1000, round(share * (os.cpu_count() or 1) * PERIOD_US))
    root = _v2_root()
    if root is not None:
        group = root / f"nao-lab-bench-{os.getpid()}"
        limit = lambda: (group / "cpu.max").write_text(f"{quota_us} {PERIOD_US}\n")  # noqa: E731
    elif (_V1_CPU / "cpu.cfs_quota_us").exists():
        root = _V1_CPU
        group = root / f"nao-lab-bench-{os.getpid()}"

        def limit() -> None:
            (group / "cpu.cfs_period_us").write_text(f"{PERIOD_US}\n")
            (group / "cpu.cfs_quota_us").write_text(f"{quota_us}\n")
            # a v1 group gets no real-time time of its own unless given some: the trial's
            # SCHED_FIFO loop would fall back to nice; given the same share per CPU it runs as
            # it would on the slower machine with real-time priority allowed
            if (group / "cpu.rt_runtime_us").exists():
                with contextlib.suppress(OSError):
                    (group / "cpu.rt_period_us").write_text(f"{PERIOD_US}\n")
                    (group / "cpu.rt_runtime_us").write_text(f"{round(share * PERIOD_US)}\n")
    else:
        raise CpuCapacityError("no cgroup CPU controller on this machine (cgroup v2 cpu, or v1 cpu)")
    group.mkdir()
    try:
        limit()
        (group / "cgroup.procs").write_text(f"{os.getpid()}\n")
        yield quota_us / PERIOD_US
    finally:
        (root / "cgroup.procs").write_text(f"{os.getpid()}\n")
        # children still in it (a straggler of a killed chromium) go back to the root too
        with contextlib.suppress(OSError):
            for pid in (group / "cgroup.procs").read_text().split():
                with contextlib.suppress(OSError):
                    (root / "cgroup.procs").write_text(f"{pid}\n")
        with contextlib.suppress(OSError):
            group.rmdir()
