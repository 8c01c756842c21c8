"""The robot's stand at either end of a walk: the command, the wait for rest, the confirmation.

A trial ends through one path, :meth:`SafeStop.stop`: the robot's own stand is commanded
(it never is skipped), the posture is given time to come to rest while the joints are logged,
and the robot's own sensors say whether it stands (:func:`nao_lab.robot.standing.check_standing`).
It never raises and always says how it ended: standing, not standing, or not known. The start
uses the same pieces to put a robot found off its feet on both (:meth:`SafeStop.stand_up`).
"""

from __future__ import annotations

import threading
import time

from nao_lab.clock import Clock
from nao_lab.errors import RobotConnectionError
from nao_lab.log import schemas
from nao_lab.model.nao_model import NaoModel
from nao_lab.robot.robot import Robot
from nao_lab.robot.standing import StandCheck, check_standing
from nao_lab.trial.outcome import STOP_CONFIRMED_EVENT, STOP_FAILED_EVENT, STOP_UNKNOWN_EVENT, StopOutcome
from nao_lab.trial.phases import TrialPhases
from nao_lab.trial.safety import Abort
from nao_lab.trial.stop_signals import StopSignals
from nao_lab.trial.tick_log import TickLog

#: Three SIGINTs stop the wait for the stand command no sooner than this after it was
#: given [s]: by then the command is on its way, and the robot finishes its stand alone.
STAND_COMMAND_GRACE_S = 0.5


class SafeStop:
    """Stands the robot and confirms it, for the runner.

    Args:
        robot: The robot.
        model: The robot's kinematics, for the standing check.
        clock: The run's clock.
        log: The trial's log.
        signals: The run's stop signals (three SIGINTs skip the waits).
        settle_s: How long the stand is given to come to rest [s].
        rate_hz: The loop's rate, at which the joints are logged meanwhile [Hz].
    """

    def __init__(self, robot: Robot, model: NaoModel, clock: Clock, log: TickLog, signals: StopSignals, settle_s: float, rate_hz: float):
        self.robot = robot
        self.model = model
        self.clock = clock
        self.log = log
        self.signals = signals
        self.settle_s = settle_s
        self.rate_hz = rate_hz

    def check(self) -> StandCheck:
        """Whether the robot stands, by its own fresh readings."""
        return check_standing(self.model, self.robot.read(stiffness=True))

    def stand_up(self) -> Exception | None:
        """Command the stand and wait for it to come to rest; the failure, if any."""
        return self.command() or self.settle()

    def stop(self, abort: Abort | None, phases: TrialPhases) -> StopOutcome:
        """The one path out of the walk: the command that stops it (the robot's own stand),
        the wait for the posture, and its confirmation from the robot's sensors. Never
        raises, and runs to its end whatever fails (see :mod:`nao_lab.trial.phases`)."""
        self.signals.stopping()
        now_ns = self.clock.now_ns()
        if abort is not None:
            self.log.event(abort.stamp_ns, "ERROR", schemas.abort_event_text(abort.reason, abort.message), name=schemas.ABORT_EVENT_PREFIX + abort.reason)
        phases.enter("stop", now_ns, abort.reason if abort else None, abort.message if abort else None)
        if abort is not None and abort.reason == "fell":
            # on the floor, a stand would be a get-up motion: leave it to the operator
            return self._outcome(
                False, "the robot fell: no stand was attempted (the fall manager has it); it lies where it fell, check it before the next trial"
            )
        stand_error = self.command()  # the command that ends the walk: it never is skipped
        phases.enter("stand", self.clock.now_ns())
        if stand_error is None and not self.signals.skip_wait.is_set():
            stand_error = self.settle()
        if self.signals.skip_wait.is_set():
            return self._outcome(
                None, "the wait for the final posture was skipped (Ctrl-C 3 times): the stand was commanded, the robot's state is not confirmed"
            )
        found = None
        if stand_error is None:
            try:
                found = self.check()
            except Exception as error:
                stand_error = error
        if isinstance(stand_error, RobotConnectionError):
            return self._outcome(None, f"safe stop failed: robot link lost ({first_line(stand_error)}); the robot's state is unknown")
        if stand_error is not None:
            return self._outcome(None, f"safe stop failed: {type(stand_error).__name__}: {first_line(stand_error)}; the robot's state is unknown")
        if found.standing:
            return self._outcome(True, f"the robot stopped safely: {found.detail}")
        return self._outcome(False, f"safe stop failed: the robot does not stand: {found.detail}")

    def command(self) -> Exception | None:
        """``robot.stand()``: the robot's own stand (a NAO's goToPosture blocks for seconds).

        In real time it runs in a thread of its own, so that the main thread stays free to
        acknowledge signals: three SIGINTs then stop the waiting for it, never before
        :data:`STAND_COMMAND_GRACE_S` (the command is on its way by then), and the robot
        finishes its stand on its own. The failure, if any."""
        failure: list[Exception] = []

        def stand() -> None:
            try:
                self.robot.stand()
            except Exception as error:
                failure.append(error)

        if not self.clock.realtime:  # simulated time: nothing to wait for, no one to answer
            stand()
            return failure[0] if failure else None
        thread = threading.Thread(target=stand, name="nao-lab-stand", daemon=True)
        began = time.monotonic()
        thread.start()
        while thread.is_alive():
            thread.join(0.05)
            if self.signals.skip_wait.is_set() and time.monotonic() - began >= STAND_COMMAND_GRACE_S:
                return None
        return failure[0] if failure else None

    def settle(self) -> Exception | None:
        """Wait ``settle_s`` for the stand to come to rest, logging the joints (three
        SIGINTs skip it); the failure to read, if any."""
        settle_until = self.clock.now_ns() + int(self.settle_s * 1e9)
        period_ns = int(round(1e9 / self.rate_hz))
        try:
            while self.clock.now_ns() < settle_until and not self.signals.skip_wait.is_set():
                self.clock.sleep_until_ns(self.clock.now_ns() + period_ns)
                joint_state = self.robot.read()
                self.log.record("/robot/joint_states", joint_state.stamp_ns, schemas.joint_states(joint_state))
        except Exception as error:
            return error
        return None

    def _outcome(self, standing: bool | None, summary: str) -> StopOutcome:
        """The stop's ending, logged under the name that says it (confirmed, failed, unknown)."""
        name = STOP_CONFIRMED_EVENT if standing else (STOP_FAILED_EVENT if standing is False else STOP_UNKNOWN_EVENT)
        self.log.event(self.clock.now_ns(), "INFO" if standing else "ERROR", summary, name=name)
        return StopOutcome(standing, summary)


def first_line(error: BaseException) -> str:
    """An error's first line, or its type's name when it has no text."""
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__
