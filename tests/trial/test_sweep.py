"""`nao-lab sweep`: one row per simulated trial with its parameters, on a process pool and on Dask."""

from __future__ import annotations

import csv
import json
import os

import pytest

from nao_lab.cli import main
from nao_lab.trial.sweep import SweepTrial, _run_on_pool, grid, parse_parameter, plan_trials, run_sweep, sample, summarise

#: Short trials keep the suite quick; two seconds cover the start and a few steps.
DURATION_S = 1.5
PARAMS = ["--param", "controller.servo_lead_s=0,0.03", "--param", "trial.seed=0..1"]


def test_parameters_parse_lists_and_ranges():
    assert parse_parameter("controller.servo_lead_s=0,0.03").values == (0, 0.03)
    assert parse_parameter("trial.seed=0..3").values == (0, 1, 2, 3)
    assert parse_parameter("mock.ideal=true,false").values == (True, False)
    combos = grid([parse_parameter("a=1,2"), parse_parameter("b=x,y,z")])
    assert len(combos) == 6 and combos[0] == {"a": 1, "b": "x"} and combos[-1] == {"a": 2, "b": "z"}
    drawn = sample([parse_parameter("a=1,2"), parse_parameter("b=0..9")], 5, seed=3)
    assert drawn == sample([parse_parameter("a=1,2"), parse_parameter("b=0..9")], 5, seed=3) and len(drawn) == 5


def _check_rows(rows):
    assert len(rows) == 4
    assert sorted((r["controller.servo_lead_s"], r["trial.seed"]) for r in rows) == [(0, 0), (0, 1), (0.03, 0), (0.03, 1)]
    for row in rows:
        assert row["error"] is None, row["error"]
        assert row["duration_s"] == pytest.approx(DURATION_S, abs=0.05) and row["rms_x_error_m"] < 0.02
        assert row["success"] == (not row["aborted"])


@pytest.mark.slow
def test_a_sweep_on_the_process_pool_writes_one_row_per_trial(tmp_path, capsys):
    assert main(["sweep", *PARAMS, "--duration", str(DURATION_S), "--workers", "2", "--output", str(tmp_path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["trials"] == 4 and summary["success_rate"] == 1.0
    assert set(summary["by_parameter"]["trial.seed"]) == {"0", "1"}
    with open(summary["csv"]) as handle:
        csv_rows = list(csv.DictReader(handle))
    assert len(csv_rows) == 4 and "rms_x_error_m" in csv_rows[0] and "abort_reason" in csv_rows[0]
    rows = json.loads(open(summary["json"]).read())["rows"]
    _check_rows(rows)
    assert [r["index"] for r in rows] == [0, 1, 2, 3]
    assert (tmp_path / summary["figure"]).stat().st_size > 0


def _row_or_native_crash(trial: SweepTrial) -> dict:
    if trial.index == 1:
        os.abort()  # what a segfault in a simulator does to the worker: no exception, a dead process
    return {"index": trial.index, "success": True}


@pytest.mark.slow
def test_a_worker_that_dies_loses_no_other_row_and_its_trial_says_so():
    trials = [SweepTrial(i, {"trial.seed": i}, {}, "kinematic", 1.0) for i in range(5)]
    seen: list[dict] = []
    rows = _run_on_pool(trials, 2, seen.append, run=_row_or_native_crash)
    assert sorted(r["index"] for r in rows) == [0, 1, 2, 3, 4] and len(seen) == 5
    crashed = next(r for r in rows if r["index"] == 1)
    assert crashed["abort_reason"] == "worker_crashed" and not crashed["success"]
    assert "died twice" in crashed["error"] and crashed["trial.seed"] == 1
    assert all(r["success"] for r in rows if r["index"] != 1)


@pytest.mark.slow
def test_a_sweep_on_a_dask_cluster_returns_the_same_rows():
    distributed = pytest.importorskip("distributed")
    combos = grid([parse_parameter("controller.servo_lead_s=0,0.03"), parse_parameter("trial.seed=0..1")])
    trials = plan_trials(None, combos, "kinematic", DURATION_S)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        rows = run_sweep(trials, dask_address=cluster.scheduler_address)
    _check_rows(rows)
    assert summarise(rows, ["trial.seed"])["trials"] == 4


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--param", "controller.servo_lead_s"], "NAME=V1,V2"),
        (["--param", "controller.servo_lead_s=0,5"], "servo_lead_s"),
        (["--param", "trial.seed=3..1"], "empty"),
    ],
)
def test_a_bad_parameter_exits_2_before_any_trial(argv, message, tmp_path, capsys):
    assert main(["sweep", *argv, "--output", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
