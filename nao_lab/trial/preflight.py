"""The start before a walk: the robot's own start, both feet down, the checklist, the plan.

Logged as the start (events named ``START_EVENT_NAME``), in this order:

1. the robot's own start (``robot.stand(start=True)``: its checks, stiffness on, a NAO's
   wake-up), each line it reports;
2. its posture from its own sensors: a robot off its feet (mid-step, say) is stood up first,
   and refused when even that does not put both soles down;
3. the pre-trial checklist (:mod:`nao_lab.trial.checklist`);
4. the plan of the move into the controller's start posture
   (:func:`nao_lab.control.start_transition.plan_start_transition`), which the runner then
   plays at the control rate.

Nothing moves toward the walk here; a refusal raises with what to do.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from nao_lab.control.position_controller import PositionController
from nao_lab.control.start_transition import StartTransition, plan_start_transition
from nao_lab.errors import NaoLabError, RobotNotReadyError
from nao_lab.robot.robot import Robot
from nao_lab.trial.checklist import CheckItem, ChecklistContext, calibration_item, format_item, robot_items, visibility_items
from nao_lab.trial.runner_settings import RunnerSettings
from nao_lab.trial.safe_stop import SafeStop
from nao_lab.vision.pipeline import TagSurvey

#: A robot within this of the start posture on every joint stands in it already [rad].
IN_START_POSTURE_RAD = math.radians(1.0)


class Preflight:
    """The start's steps for a trial's runner.

    Args:
        robot: The robot.
        stand: The robot's stand, confirmed by its sensors.
        controller: The controller, whose start posture the move goes to.
        settings: The trial's settings (the move's speed, the control rate).
        event: Logs one event of the start: (level, message).
        checklist_context: What the checklist compares with (None: no checklist).
        min_battery_percent: The checklist's lowest battery charge [%].
    """

    def __init__(
        self,
        robot: Robot,
        stand: SafeStop,
        controller: PositionController,
        settings: RunnerSettings,
        event: Callable[[str, str], None],
        checklist_context: ChecklistContext | None,
        min_battery_percent: float,
    ):
        self.robot = robot
        self.stand = stand
        self.controller = controller
        self.settings = settings
        self.event = event
        self.checklist_context = checklist_context
        self.min_battery_percent = min_battery_percent

    def robot_start(self) -> list[str]:
        """The robot's own start; what it did, one line each (also logged)."""
        report = self.robot.stand(start=True)
        for line in report:
            self.event("INFO", f"start: {line}")
        return list(report)

    def stand_on_both_feet(self) -> None:
        """The robot's posture from its own sensors: one with a sole off the floor (left
        mid-step, say) or in no known posture goes to StandInit first; refused when even
        that does not put both soles down."""
        found = self.stand.check()
        if found.standing:
            self.event("INFO", f"start: standing already: {found.detail}")
            return
        self.event("WARNING", f"start: not standing on both feet ({found.detail}): going to StandInit first")
        failure = self.stand.stand_up()  # (a robot whose stand only sets targets gets there in its settling)
        if failure is not None:
            raise failure
        found = self.stand.check()
        if not found.standing:
            raise RobotNotReadyError(
                f"the robot does not stand on both feet even after StandInit ({found.detail}): "
                "set it on its feet (ALRobotPosture.goToPosture('StandInit', 0.5)) and start again"
            )
        self.event("INFO", f"start: now standing: {found.detail}")

    def checklist(self, survey: Callable[[], TagSurvey]) -> list[CheckItem]:
        """The pre-trial checklist, logged ([] without a context); ``survey`` looks at the tags."""
        if self.checklist_context is None:
            return []  # (and no robot info asked for: over a link it is several calls)
        items = [
            calibration_item(self.checklist_context),
            *visibility_items(self.checklist_context, survey().tag_ids),
            *robot_items(self.robot.info(), self.min_battery_percent),
        ]
        for item in items:
            self.event("INFO" if item.ok else "WARNING", f"checklist: {format_item(item)}")
        return items

    def plan_start(self) -> StartTransition | None:
        """The move from the posture the robot stands in to the controller's start posture
        (None: it stands there already)."""
        measured = self.robot.read()
        target = self.controller.initial_joints_rad
        if np.max(np.abs(target - measured.positions_rad)) < IN_START_POSTURE_RAD:
            self.event("INFO", "start: the robot stands in the start posture already")
            return None
        speed_fraction = self.settings.transition_speed_fraction
        try:
            transition = plan_start_transition(
                self.controller.model, measured.positions_rad, target, self.controller.stance, speed_fraction, self.settings.rate_hz
            )
        except NaoLabError as error:
            raise RobotNotReadyError(
                f"cannot plan the move from the robot's posture into the start posture ({error}); bring the robot to "
                "StandInit (ALRobotPosture.goToPosture('StandInit', 0.5)) and start again"
            ) from None
        phases = ", ".join(f"{name} {end - begin:.1f} s" for name, begin, end in transition.phases)
        self.event(
            "INFO",
            f"start: planned the move into the start posture, {transition.duration_s:.1f} s ({phases}), joints "
            f"at most {100 * speed_fraction:.0f} % of their speed limits",
        )
        return transition
