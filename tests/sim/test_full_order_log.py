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
