"""A trial's timing and thresholds, as the runner takes them (built from the config by
:func:`nao_lab.trial.factory.build_trial`; each field's setting is declared in
:mod:`nao_lab.config`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from nao_lab.priorities import PriorityPlan
from nao_lab.trial.metrics import DEFAULT_MAX_LOST_TICK_SHARE, DEFAULT_MIN_FRAME_SHARE


@dataclass(frozen=True)
class RunnerSettings:
    """Timing of a trial.

    Attributes:
        duration_s: Trial length [s].
        rate_hz: Control rate [Hz].
        capture_lead_s: A driven camera (the synthetic one) captures this long before the
            control tick that uses the frame [s]: time to render and detect, so that the
            frame's feedback is this old when the command leaves, not a whole period more. The
            capture then falls mid-period, when the loop is idle and the vision worker has a
            core to itself. Live, this is where the lead starts: it then follows the measured
            render-plus-detect time (:mod:`nao_lab.trial.capture_lead`).
        settle_s: Time given to the safe stop [s].
        nominal_foot_y_m: Nominal lateral foothold per side [m], for the metrics.
        frame_check_s: Window of the share of camera frames processed [s].
        min_frame_share: A trial that processes less than this share of the camera's frames
            (over a window, or over the whole trial) runs degraded, and says so.
        max_lost_tick_share: A trial whose base estimate is lost on more than this share of
            its ticks runs degraded, and says so.
        priorities: Who gets the CPU in a live trial (see :mod:`nao_lab.priorities`).
        robot_read_lead_s: The robot's sensors are requested this long before each tick
            (a backend behind a link collects the reply at the tick) [s].
        transition_speed_fraction: Joint speeds of the move into the start posture, as a
            fraction of the joints' limits.
        fsr_landing: A step ends on the swing foot's pressure sensors (with its kinematic
            height) when the robot reads them; else on the kinematic height alone.
        fsr_contact_kg, fsr_release_kg: The FSR contact thresholds (with hysteresis) [kg].
        fsr_min_total_kg: FSR totals of both feet below this are implausible for a robot on
            its feet (a peer that does not simulate them): the landing then uses kinematics [kg].
        landing_needs_weight_shift: A landing the kinematics see counts only once the FSR
            totals showed the swing foot bearing no weight in the step and bearing weight now
            (a robot whose FSR sense contact; see :mod:`nao_lab.estimation.weight_shift`).
        max_unmoved_landing_s: Landings refused for this long stop the trial
            (``weight_not_moved``) [s].
        max_reading_age_s: A joint reading older than this at its tick is not used: the tick
            holds the previous target [s]; None: two control periods.
        max_stale_ticks: Ticks in a row with an old reading before the link counts as lost.
        max_step_gap_s: No landing (so no advance of s) for this long is a stalled walk [s];
            None: not watched.
        disk_reserve_s: Seconds of log that must always fit on the disk (a safe stop,
            ``disk_low``, below that); None: not watched.
    """

    duration_s: float = 30.0
    rate_hz: float = 50.0
    capture_lead_s: float = 0.011
    settle_s: float = 1.0
    nominal_foot_y_m: dict[str, float] = field(default_factory=lambda: {"left": 0.05, "right": -0.05})
    frame_check_s: float = 5.0
    min_frame_share: float = DEFAULT_MIN_FRAME_SHARE
    max_lost_tick_share: float = DEFAULT_MAX_LOST_TICK_SHARE
    priorities: PriorityPlan = field(default_factory=PriorityPlan)
    robot_read_lead_s: float = 0.0
    transition_speed_fraction: float = 0.25
    fsr_landing: bool = False
    fsr_contact_kg: float = 0.8
    fsr_release_kg: float = 0.4
    fsr_min_total_kg: float = 1.5
    landing_needs_weight_shift: bool = False
    max_unmoved_landing_s: float = 1.0
    max_reading_age_s: float | None = None
    max_stale_ticks: int = 25
    max_step_gap_s: float | None = None
    disk_reserve_s: float | None = 10.0
