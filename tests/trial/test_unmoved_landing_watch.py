"""The watch over refused landings: a control period's lag is no disagreement, a longer one is
reported once a step, a lasting one stops the trial, and an IK failure during one is named
as the stall it comes from."""

from __future__ import annotations

import pytest

from nao_lab.trial.safety import LANDING_DISAGREEMENT_S, Abort, UnmovedLandingWatch

DT_S = 0.02  # 50 Hz


def _run(watch, refused_ticks, t0_s=1.0, step=2, stance="right"):
    reports, aborts = [], []
    for k, refused in enumerate(refused_ticks):
        report, abort = watch.check(t0_s + k * DT_S, step, stance, refused, (4.8, 0.0), 1000 + k)
        reports += [report] if report else []
        aborts += [abort] if abort else []
    return reports, aborts


def test_a_landing_the_sensors_confirm_a_tick_later_is_not_reported():
    watch = UnmovedLandingWatch(1.0)
    reports, aborts = _run(watch, [False, True, False] * 20)
    assert reports == [] and aborts == [] and watch.refused_steps == 0


def test_a_lasting_disagreement_is_reported_once_a_step_with_the_readings():
    watch = UnmovedLandingWatch(1.0)
    ticks = round(LANDING_DISAGREEMENT_S / DT_S) + 1
    reports, aborts = _run(watch, [True] * ticks + [False] + [True] * ticks)
    assert len(reports) == 1 and aborts == [] and watch.refused_steps == 1
    assert "step 3" in reports[0] and "left foot" in reports[0] and "left 4.80 kg, right 0.00 kg" in reports[0]
    reports, _ = _run(watch, [False] + [True] * ticks, t0_s=3.0, step=3, stance="left")
    assert len(reports) == 1 and "right foot" in reports[0] and watch.refused_steps == 2


def test_a_refusal_that_lasts_stops_the_trial_naming_the_weight_shift():
    watch = UnmovedLandingWatch(0.5)
    _, aborts = _run(watch, [True] * 26)  # 0.50 s from the first refused tick
    assert len(aborts) == 1
    assert aborts[0].reason == "weight_not_moved" and "0.5 s" in aborts[0].message and "roll servos" in aborts[0].message


def test_an_ik_failure_during_a_refusal_is_the_stall_and_otherwise_itself():
    failed = Abort("ik_failures", "the IK failed 5 ticks in a row", 7)
    watch = UnmovedLandingWatch(1.0)
    assert watch.explain(failed) is failed
    _run(watch, [True] * 10)
    explained = watch.explain(failed)
    assert explained.reason == "weight_not_moved" and "ik_failures: the IK failed" in explained.message and explained.stamp_ns == 7
    _run(watch, [False])
    assert watch.explain(failed) is failed


def test_the_limit_must_be_positive():
    with pytest.raises(ValueError, match="positive"):
        UnmovedLandingWatch(0.0)


def test_the_progress_line_shows_the_refused_landings(capsys):
    from nao_lab.commands.run_trial import _ProgressLine
    from nao_lab.trial.outcome import TickStatus

    def line(refused: int) -> str:
        progress = _ProgressLine(enabled=True)
        progress(TickStatus(3.0, 30.0, 0.1, 0.1, 0.0, "left", 4, 1.0, "feedback", "vision", 0, 0.1, refused_landings=refused))
        return capsys.readouterr().err

    assert "LANDINGS REFUSED (weight not moved): 2" in line(2)
    assert "REFUSED" not in line(0)
