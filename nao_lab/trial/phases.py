"""The trial as a state machine: its phases, the transitions allowed between them, and the
one place that decides what a fault in each phase does.

::

    preflight ──> move_to_start ──> walk ──> stop ──> stand ──> done
        │               │                     ^          └────> aborted
        └──> refused    └─────────────────────┘

* preflight: the robot's checks, wake-up, the plan of the move. Nothing the trial commands
  has moved yet: a fault refuses the trial (exit 2). (The robot's own start may have put it
  on its feet: a fault after the checks still goes through the stop.)
* move_to_start, walk: the robot moves under the trial's commands. A fault, an e-stop or a
  signal ends the phase, and the stop is the only way out.
* stop: the command that ends the walk (the robot's own stand). stand: waiting for the
  posture and confirming it from the robot's sensors. Nothing interrupts these two: a fault
  in them is noted and the stop goes on (a lost link is said, not hidden).

Every transition is an event on /trial/events (name :data:`PHASE_EVENT_NAME`) and a state
message to the dashboard.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from nao_lab.status import FINAL_STATES, TRIAL_STATES

#: Name of the phase events on /trial/events.
PHASE_EVENT_NAME = "nao_lab.trial.phase"

#: Where each phase may go next.
TRANSITIONS: dict[str, tuple[str, ...]] = {
    "idle": ("preflight",),
    "preflight": ("move_to_start", "refused", "stop"),
    "move_to_start": ("walk", "stop"),
    "walk": ("stop",),
    "stop": ("stand", "aborted"),
    "stand": ("done", "aborted"),
    "done": (),
    "refused": (),
    "aborted": (),
}

#: What a fault does in each phase: "refuse" (nothing moved), "stop" (the safe stop), or
#: "continue" (the stop itself goes on to its end).
FAULT_POLICY: dict[str, str] = {
    "preflight": "refuse",
    "move_to_start": "stop",
    "walk": "stop",
    "stop": "continue",
    "stand": "continue",
}

assert set(TRANSITIONS) == set(TRIAL_STATES), "every dashboard state is a phase"


@dataclass(frozen=True)
class PhaseChange:
    """One transition, as logged."""

    phase: str
    stamp_ns: int
    reason: str | None = None
    message: str | None = None


class TrialPhases:
    """The current phase, moved on only along :data:`TRANSITIONS`.

    Args:
        on_change: Called with each :class:`PhaseChange` (the runner logs and publishes it).
    """

    def __init__(self, on_change: Callable[[PhaseChange], None]):
        self.current = "idle"
        self.history: list[PhaseChange] = []
        self._on_change = on_change

    @property
    def ended(self) -> bool:
        """Whether the trial is in a final phase."""
        return self.current in FINAL_STATES

    @property
    def moving(self) -> bool:
        """Whether the trial's commands move the robot (a fault makes the safe stop)."""
        return FAULT_POLICY.get(self.current) == "stop"

    def enter(self, phase: str, stamp_ns: int, reason: str | None = None, message: str | None = None) -> None:
        """Move on to ``phase`` (entering the current one again does nothing).

        Raises:
            ValueError: The transition is not allowed (a bug in the caller: the trial's
                course is fixed here).
        """
        if phase == self.current:
            return
        if phase not in TRANSITIONS[self.current]:
            raise ValueError(f"a trial cannot go from {self.current} to {phase}")
        self.current = phase
        change = PhaseChange(phase, stamp_ns, reason, message)
        self.history.append(change)
        self._on_change(change)
