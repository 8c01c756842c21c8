"""`nao-lab simulate` end to end: feedback closes the gap that the open loop leaves."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nao_lab.cli import main
from nao_lab.trial.simulate import run_simulation


@pytest.fixture(scope="module")
def closed(default_config):
    return run_simulation(default_config, duration_s=30.0)


@pytest.fixture(scope="module")
def open_loop(default_config):
    return run_simulation(default_config, duration_s=30.0, open_loop=True)


def test_starts_from_the_papers_initial_error(closed):
    assert closed.x_base_m[0] - closed.x_desired_m[0] == pytest.approx(0.01, abs=1e-6)


def test_closed_loop_tracks_x_d(closed):
    m = closed.metrics
    assert m["rms_x_error_m"] <= 0.002
    assert m["max_abs_foot_y_error_m"] <= 0.010
    assert not m["fell"] and not m["aborted"]
    assert 40 <= m["steps"] <= 55  # 15 % short steps need ~47 for 1.2 m


def test_open_loop_drifts_by_the_shortfall(open_loop):
    m = open_loop.metrics
    assert abs(m["final_x_error_m"]) >= 0.030
    # each planned 3 cm step loses ~15 %: the drift is about steps x 4.5 mm
    assert m["final_x_error_m"] == pytest.approx(-0.15 * 0.03 * m["steps"], rel=0.35)


def test_every_landing_falls_short_by_the_configured_fraction(open_loop):
    x = np.array([f.x_m for f in open_loop.footholds])
    advances = x[2:] - x[:-2]  # same foot, two steps apart: planned 2 x 3 cm
    assert np.median(advances) == pytest.approx(2 * 0.85 * 0.03, rel=0.1)


def test_same_seed_same_walk_other_seed_other_walk(default_config):
    a = run_simulation(default_config, duration_s=4.0, seed=5).metrics
    b = run_simulation(default_config, duration_s=4.0, seed=5).metrics
    c = run_simulation(default_config, duration_s=4.0, seed=6).metrics
    assert a == b
    assert a["rms_x_error_m"] != c["rms_x_error_m"]


def test_estimate_stays_close_to_truth(closed):
    error = np.hypot(closed.x_base_estimate_m - closed.x_base_m, closed.y_base_estimate_m - closed.y_base_m)
    assert np.sqrt(np.mean(error**2)) < 0.003


def test_joint_targets_are_always_within_limits_and_finite(closed, model):
    targets = np.array([o.joint_targets_rad for o in closed.outputs])
    assert np.all(np.isfinite(targets))
    assert np.all(targets >= model.lower_rad - 1e-12) and np.all(targets <= model.upper_rad + 1e-12)
    assert not any(o.ik_failed for o in closed.outputs)


def test_cli_json_has_the_metric_names(capsys, tmp_path):
    code = main(["simulate", "--duration", "3", "--json", "--plot", str(tmp_path / "fig.png")])
    assert code == 0
    payload = json.loads(capsys.readouterr().out)
    for key in ("duration_s", "steps", "rms_x_error_m", "max_abs_x_error_m", "final_x_error_m",
                "rms_y_error_m", "max_abs_foot_y_error_m", "fell", "aborted"):  # fmt: skip
        assert key in payload
    assert (tmp_path / "fig.png").stat().st_size > 10_000
    assert payload["plot_path"] == str(tmp_path / "fig.png")


def test_cli_summary_table(capsys, tmp_path):
    assert main(["simulate", "--duration", "2", "--open-loop", "--no-plot"]) == 0
    out = capsys.readouterr().out
    assert "open loop" in out and "rms x error" in out
