"""`nao-lab fake-naoqi` on a clock 7 s ahead of this machine's, as an emulator on another
machine, or one whose UTC origin was taken long before the trial's, has (its arguments are
fake-naoqi's)."""

from __future__ import annotations

import sys

from nao_lab import clock
from nao_lab.cli import main

#: How far the emulator's clock runs ahead of the trial's [ns].
SKEW_NS = 7_000_000_000


class SkewedClock(clock.MonotonicClock):
    """The monotonic UTC clock, 7 s ahead."""

    def now_ns(self) -> int:
        return super().now_ns() + SKEW_NS


clock.MonotonicClock = SkewedClock  # fake-naoqi builds its clock when it runs
sys.exit(main(["fake-naoqi", *sys.argv[1:]]))
