"""How a trial reports: each tick's status, how its safe stop ended, its result, and the names
of the events that say so in the log.

The runner (:class:`nao_lab.trial.runner.TrialRunner`) makes them; the progress line, the
dashboard's feed, ``run-trial --json``, the bench and the tests read them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from nao_lab.log import schemas
from nao_lab.model.motor_model import temperature_state
from nao_lab.trial.metrics import Foothold
from nao_lab.trial.safety import Abort

#: Name of the start phase's events on /trial/events (the trial's own are schemas.TRIAL_EVENT_NAME).
START_EVENT_NAME = "nao_lab.trial.start"
#: Names of the event that says how the safe stop ended: the robot's sensors confirm it
#: stands; they show it does not (or it fell); or its state is not known (a lost link, a
#: skipped wait).
STOP_CONFIRMED_EVENT = schemas.STOP_EVENT_PREFIX + "confirmed"
STOP_FAILED_EVENT = schemas.STOP_EVENT_PREFIX + "failed"
STOP_UNKNOWN_EVENT = schemas.STOP_EVENT_PREFIX + "unknown"
#: Name of the event of a landing the kinematics saw that moved no weight (the FSR disagree).
LANDING_REFUSED_EVENT = "nao_lab.trial.landing_refused"


@dataclass(frozen=True)
class StopOutcome:
    """How the safe stop ended.

    Attributes:
        standing: True: the robot's sensors confirm both soles down and flat, stiffness on;
            False: they show it does not stand (or it fell); None: not known (the link is
            gone, the wait was skipped).
        summary: The ending's line for a person ("the robot stopped safely: ...").
    """

    standing: bool | None
    summary: str


@dataclass(frozen=True)
class TickStatus:
    """What the dashboard and the progress line show of one tick."""

    t_s: float
    duration_s: float
    x_base_m: float
    x_desired_m: float
    y_base_m: float
    stance: str
    step_index: int
    s: float
    theta_source: str
    estimate_mode: str
    overruns: int
    lateness_ms: float
    frame_share: float | None = None
    lost_ticks: int = 0
    y_desired_m: float = 0.0
    degraded: tuple[str, ...] = ()
    refused_landings: int = 0
    #: The hottest joint motors, hottest first: (NAOqi name, temperature [deg C], NAOqi's
    #: temperature state); empty for a robot that reports no temperatures.
    hottest_joints: tuple[tuple[str, float, int], ...] = ()


#: How many of the hottest joints the dashboard shows.
HOTTEST_JOINTS_SHOWN = 3


def hottest_joints(joint_state) -> tuple[tuple[str, float, int], ...]:
    """The reading's :data:`HOTTEST_JOINTS_SHOWN` hottest joint motors, hottest first, each with
    NAOqi's temperature state; empty when the robot reports no temperatures."""
    temperatures_c = getattr(joint_state, "temperatures_c", None)
    if temperatures_c is None:
        return ()
    known = [(float(t), name) for name, t in zip(joint_state.names, temperatures_c) if t is not None and math.isfinite(t)]
    known.sort(reverse=True)
    return tuple((name, t, temperature_state(t)) for t, name in known[:HOTTEST_JOINTS_SHOWN])


@dataclass
class TrialResult:
    """The outcome of a trial.

    Attributes:
        metrics: The metric dictionary (trial.metrics.walk_metrics plus the trial's own keys).
        abort: Why it stopped early, or None (also None when a recording simply ended).
        ticks: Ticks run.
        overruns: Ticks that overran their period.
        lateness_ms: Wake-up lateness of every tick that ran, overruns included [ms].
        frame_to_command_ms: Capture-to-command latency of every frame used [ms].
        times_s: Tick times [s].
        x_base_m, y_base_m: Base position per tick (true when simulated, else estimated) [m].
        x_desired_m: x_d(t) per tick [m].
        footholds: Where the feet landed.
        ground_truth: Whether the positions are the truth (else the estimate p_b).
        camera_ended: The recording played its last frame before the trial's end.
        stop: How the safe stop ended.
    """

    metrics: dict
    abort: Abort | None
    ticks: int
    overruns: int
    lateness_ms: np.ndarray
    frame_to_command_ms: np.ndarray
    times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    x_base_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    y_base_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    x_desired_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    footholds: list[Foothold] = field(default_factory=list)
    ground_truth: bool = True
    camera_ended: bool = False
    stop: StopOutcome | None = None
