"""`nao-lab replay` of real trial logs: the trial's own metrics to 1e-9, the same figures
computed independently from the raw topics, a log cut short, the figures, and bad logs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from nao_lab.log import schemas
from nao_lab.replay.metrics import NOT_IN_LOG, replay_log, tag_dropouts
from nao_lab.replay.trial_data import TagSightings
from nao_lab.trial.metrics import Foothold, convergence_time_s, step_lengths_m


def _assert_same_metrics(replayed: dict, trial: dict) -> float:
    """Every key both hold is equal (numbers to 1e-9), except those no log holds; the largest difference."""
    worst = 0.0
    shared = set(replayed) & set(trial) - {"plot_path"}
    assert {
        "rms_x_error_m",
        "max_abs_x_error_m",
        "final_x_error_m",
        "rms_y_error_m",
        "max_abs_foot_y_error_m",
        "steps",
        "overruns",
        "lost_ticks",
        "abort_reason",
        "abort_message",
        "loop_lateness_p50_ms",
        "loop_lateness_p99_ms",
        "rms_estimate_error_m",
        "duration_s",
        "ticks",
        "metrics_window_s",
    } <= shared
    for key in sorted(shared):
        ours, theirs = replayed[key], trial[key]
        if key in NOT_IN_LOG or (key.startswith("frame_to_command") and key in replayed["not_in_log"]):
            assert ours is None, key
            continue
        if isinstance(theirs, float) or isinstance(ours, float):
            assert ours == pytest.approx(theirs, abs=1e-9, nan_ok=True), key
            worst = max(worst, abs(ours - theirs)) if math.isfinite(theirs) else worst
        elif isinstance(theirs, list):
            np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9, err_msg=key)
        else:
            assert ours == theirs, key
    return worst


def test_replay_json_equals_the_trials_own_json_and_summary(closed_loop, cli):
    code, stdout, _ = cli("replay", str(closed_loop["log"]), "--json")
    assert code == 0
    replayed = json.loads(stdout)
    assert _assert_same_metrics(replayed, closed_loop["metrics"]) <= 1e-9
    assert _assert_same_metrics(replayed, closed_loop["summary"]) <= 1e-9
    assert replayed["open_loop"] is False and replayed["robot"] == "kinematic" and replayed["camera"] == "synthetic"
    assert replayed["ticks"] == 151 and replayed["truncated"] is False
    assert replayed["messages_per_topic"]["/control/status"] == 151
    assert replayed["not_in_log"] == list(NOT_IN_LOG)  # the frame-to-command times and the counters are logged


def test_open_loop_replay_equals_its_trial(open_loop):
    _, replayed = replay_log(open_loop["log"])
    assert _assert_same_metrics(replayed, open_loop["metrics"]) <= 1e-9
    assert replayed["open_loop"] is True


def test_rms_and_final_x_error_computed_from_the_raw_topics(closed_loop):
    """x_b from /sim/ground_truth's torso, x_d = h_d[0] from /control/desired, t from the
    deadlines on /control/status, the window the second half of the config's duration."""
    by_topic: dict[str, list[tuple[int, dict]]] = {"/control/status": [], "/control/desired": [], "/sim/ground_truth": []}
    with open(closed_loop["log"], "rb") as stream:
        reader = make_reader(stream)
        duration_s = json.loads({m.name: m for m in reader.iter_metadata()}["config"].metadata["resolved_json"])["_run"]["duration_s"]
        for _, channel, message in reader.iter_messages(topics=list(by_topic)):
            by_topic[channel.topic].append((message.log_time, json.loads(message.data)))
    first_tick_ns = by_topic["/control/desired"][0][0]
    truth = [m for stamp, m in by_topic["/sim/ground_truth"] if stamp >= first_tick_ns]
    start_ns = by_topic["/control/status"][0][0]
    assert by_topic["/control/status"][0][1]["tick_index"] == 0
    t_s = np.array([(stamp - start_ns) * 1e-9 for stamp, _ in by_topic["/control/status"]])
    x_error = np.array([m["torso"]["position"]["x"] for m in truth]) - np.array([m["values"][0] for _, m in by_topic["/control/desired"]])
    inside = (t_s >= 0.5 * duration_s - 1e-9) & (t_s <= duration_s + 1e-9)
    rms = math.sqrt(float(np.mean(x_error[inside] ** 2)))
    _, replayed = replay_log(closed_loop["log"])
    assert inside.sum() == 76
    assert replayed["rms_x_error_m"] == pytest.approx(rms, abs=1e-9)
    assert replayed["final_x_error_m"] == pytest.approx(float(x_error[-1]), abs=1e-9)
    assert closed_loop["metrics"]["rms_x_error_m"] == pytest.approx(rms, abs=1e-9)
    assert 0.0005 < rms < 0.01  # closed loop tracks within millimetres


def test_replay_adds_step_lengths_convergence_and_tag_dropouts(closed_loop):
    data, replayed = replay_log(closed_loop["log"])
    assert len(replayed["step_lengths_m"]) == replayed["steps"] - 1 == 4
    assert replayed["step_lengths_m"] == pytest.approx(list(np.diff([f.x_m for f in data.footholds])), abs=1e-12)
    assert 0.015 < replayed["mean_step_length_m"] < 0.035  # the gait's 30 mm, less the mock's shortfall
    for side, tag_id in (("left", 10), ("right", 11)):
        assert replayed["tag_dropouts"][side] == {"tag_id": tag_id, "frames": 90, "frames_seen": 90, "dropouts": 0, "longest_gap_s": 0.0}
    errors = np.abs(data.x_base_m - data.x_desired_m)
    converged = replayed["convergence_time_s"]
    if converged is None:
        assert errors[-1] > 0.002
    else:
        assert np.all(errors[data.times_s >= converged] <= 0.002)


def test_convergence_time_is_the_first_time_after_which_the_error_stays_in_the_band():
    t_s = np.arange(6) * 0.5
    assert convergence_time_s(t_s, np.array([9, 1, 3, 1, -1.5, 0.5]) * 1e-3) == 1.5
    assert convergence_time_s(t_s, np.array([1, 1, 1, 1, 1, 1]) * 1e-3) == 0.0
    assert convergence_time_s(t_s, np.array([1, 1, 1, 1, 1, 3]) * 1e-3) is None
    assert step_lengths_m(
        [Foothold(0, "left", 0.01, 0.05, 0, 0.05), Foothold(1, "right", 0.035, -0.05, 0, -0.05), Foothold(2, "left", 0.055, 0.05, 0, 0.05)]
    ) == pytest.approx([0.025, 0.02])


def test_tag_dropouts_count_runs_and_their_longest_gap():
    times_s = np.arange(8) / 30.0
    seen = np.array([True, False, False, True, True, False, True, False])
    dropouts = tag_dropouts(TagSightings("left", 10, times_s, seen))
    assert dropouts["dropouts"] == 3 and dropouts["frames_seen"] == 4
    assert dropouts["longest_gap_s"] == pytest.approx(3 / 30.0)  # seen at frame 0, next at frame 3


def test_a_log_cut_short_replays_and_says_it_is_truncated(closed_loop, cli, tmp_path):
    data = closed_loop["log"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    code, stdout, stderr = cli("replay", str(cut), "--json")
    assert code == 0
    replayed = json.loads(stdout)
    assert replayed["truncated"] is True
    assert 0 < replayed["ticks"] < 151
    assert 0.0 < replayed["log_end_s"] < 3.0
    assert replayed["duration_s"] == pytest.approx((replayed["ticks"] - 1) * 0.02, abs=1e-9)
    assert "stopped early; 3.0 s planned" in replayed["metrics_window"]
    assert f"truncated: the log ends at t = {replayed['log_end_s']:.2f} s" in stderr
    assert replayed["messages_per_topic"]["/control/status"] >= replayed["ticks"]
    code, stdout, _ = cli("replay", str(cut))
    assert code == 0 and "truncated: the log ends at t =" in stdout


def test_plots_writes_the_papers_figures_as_png_and_svg(closed_loop, cli, tmp_path):
    code, stdout, _ = cli("replay", str(closed_loop["log"]), "--plots", str(tmp_path / "plots"))
    assert code == 0
    stem = closed_loop["log"].stem
    for name in (f"{stem}_tracking", f"{stem}_footholds"):
        png, svg = tmp_path / "plots" / f"{name}.png", tmp_path / "plots" / f"{name}.svg"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
        assert "<svg" in svg.read_text()[:2000]
        assert str(png) in stdout
    assert "rms x error" in stdout and "convergence into ±2 mm" in stdout


def _raw_log(path: Path, channels: dict[str, str], metadata: dict[str, dict[str, str]] | None = None) -> Path:
    """A log of the given topics -> schema names (our schema texts, renamed), one message each."""
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        for name, record in (metadata or {}).items():
            writer.add_metadata(name, record)
        for topic, schema_name in channels.items():
            schema_id = writer.register_schema(schema_name, "jsonschema", schemas.TOPICS[topic].schema_text.encode())
            channel_id = writer.register_channel(topic, "json", schema_id)
            message = schemas.example_messages(1_800_000_000_000_000_000)[topic]
            writer.add_message(channel_id, 1_800_000_000_000_000_000, json.dumps(message).encode(), 1_800_000_000_000_000_000)
        writer.finish()
    return path


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda tmp: tmp / "absent.mcap", "cannot open the log"),
        (lambda tmp: (tmp / "text.mcap").write_text("not a log") and tmp / "text.mcap", "not an MCAP file"),
        (
            lambda tmp: _raw_log(tmp / "events.mcap", {"/trial/events": "foxglove.Log"}),
            "not a nao-lab trial log: it has no /control/status, /control/desired, /estimate/base, /control/phase topics",
        ),
        (
            lambda tmp: _raw_log(
                tmp / "old.mcap",
                {
                    t: schemas.TOPICS[t].schema_name.replace("nao_lab.", "nao_lab_v0.")
                    for t in ("/trial/events", "/control/status", "/control/desired", "/estimate/base", "/control/phase")
                },
                {"software": {"nao-lab": "0.0.1"}},
            ),
            "written by an incompatible version (nao-lab 0.0.1): /control/status has schema 'nao_lab_v0.ControlStatus', replay reads 'nao_lab.ControlStatus'",
        ),
        (
            lambda tmp: _raw_log(
                tmp / "noconfig.mcap",
                {t: schemas.TOPICS[t].schema_name for t in ("/trial/events", "/control/status", "/control/desired", "/estimate/base", "/control/phase")},
            ),
            "its metadata has no config record",
        ),
    ],
    ids=["missing", "not-mcap", "missing-topics", "incompatible-version", "no-config"],
)
def test_bad_logs_exit_2_with_one_line(make, message, cli, tmp_path):
    path = make(tmp_path)
    code, stdout, stderr = cli("replay", str(path))
    assert code == 2
    assert stdout == ""
    assert stderr.count("\n") == 1 and "Traceback" not in stderr
    assert stderr.startswith(f"nao-lab replay: error: {path}: ")
    assert message in stderr
