"""The full-order walk's log: `nao-lab replay` reads it like any trial's and scores it the same."""

from __future__ import annotations

import contextlib
import io
import json

import pytest

from nao_lab.cli import main
from nao_lab.log.reader import read_log, validate_log


def _json(*argv: str) -> tuple[int, dict]:
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(io.StringIO()):
        code = main(list(argv))
    return code, json.loads(stdout.getvalue())


def test_replay_of_a_full_order_log_gives_the_simulations_own_metrics(tmp_path):
    log = tmp_path / "walk.mcap"
    code, simulated = _json("simulate", "--model", "full-order", "--duration", "2.4", "--json", "--no-plot", "--log", str(log))
    assert code == 0 and simulated["log_path"] == str(log)
    assert validate_log(log).ok
    code, replayed = _json("replay", str(log), "--json")
    assert code == 0
    for key in ("rms_x_error_m", "max_abs_x_error_m", "final_x_error_m", "rms_y_error_m", "max_abs_foot_y_error_m"):
        assert replayed[key] == pytest.approx(simulated[key], abs=1e-9), key
    assert replayed["steps"] == simulated["steps"] >= 2 and replayed["robot"] == "full-order"
    events = [m.message["message"] for m in read_log(log, topics=["/trial/events"]).messages]
    assert sum(e.endswith("foot down") for e in events) == simulated["steps"]


@pytest.mark.slow  # a trial of several seconds
def test_compare_draws_the_full_order_walk_beside_the_mock_and_the_physics_nao(tmp_path):
    pytest.importorskip("mujoco")
    code, summary = _json("simulate", "--model", "full-order", "--duration", "1.2", "--compare", "--json", "--no-log", "--plot", str(tmp_path / "fig2.png"))
    assert code == 0
    assert sorted(p.rsplit("/", 1)[-1] for p in summary["plot_paths"]) == ["fig2.png", "fig2.svg", "fig2_footholds.png", "fig2_footholds.svg"]
    svg = (tmp_path / "fig2.svg").read_text()
    assert "full-order (Eq. 15)" in svg and "kinematic mock" in svg and "physics NAO (MuJoCo" in svg
