"""`nao-lab replay --rerun` and `--calibration` on real trial logs: the code reproduces its own
trials bit for bit, a changed setting diverges at the first tick it affects, and the soles
seen through a shifted calibration move p_b by the shift."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import Writer

from nao_lab.log.reader import read_log
from nao_lab.log.trial_log import read_trial_log
from nao_lab.replay.recalibrate import recalibrated_rerun
from nao_lab.replay.rerun import COMPARED, rerun_log


def test_a_rerun_reproduces_every_logged_output_of_its_own_version(closed_loop, cli):
    code, stdout, stderr = cli("replay", str(closed_loop["log"]), "--rerun", "--json")
    assert code == 0, stderr
    report = json.loads(stdout)
    assert report["ticks"] == closed_loop["metrics"]["ticks"] and report["diverged"] is False and not report["counterfactual"]
    assert set(report["outputs"]) == set(COMPARED)
    assert all(output["max_abs_diff"] <= 1e-9 for output in report["outputs"].values()), report["outputs"]
    # faster than the trial ran, by a margin a busy machine keeps (6-10x there, more when idle);
    # its speed is measured by tools/bench_replay.py on 30 s, not here
    assert report["realtime_factor"] > 2


def test_a_changed_setting_diverges_at_the_first_tick_it_affects_and_exits_1(closed_loop, cli, tmp_path):
    """The startup band decides the tick at which θ turns from θ_d(t) to the state's x_b - x_st:
    a narrower band changes nothing before that tick, and the targets from it on."""
    phases = [m.message for m in read_log(closed_loop["log"], topics=["/control/phase"]).messages]
    statuses = [m.message for m in read_log(closed_loop["log"], topics=["/control/status"]).messages]
    first_state = next(k for k, phase in enumerate(phases) if phase["source"] == "state")
    assert 0 < first_state < len(phases) - 1, "the trial must leave the startup band within its duration"
    narrower = tmp_path / "band.yaml"
    narrower.write_text("controller:\n  startup_band_m: 0.0002\n")  # a user's partial config
    result = rerun_log(closed_loop["log"], str(narrower))
    summary = result.summary()
    assert summary["counterfactual"] and summary["diverged"]
    assert summary["first_divergence"]["tick"] == statuses[first_state]["tick_index"]
    assert summary["first_divergence"]["output"] in ("joint_targets", "theta")
    assert np.all(result.rerun_targets_rad[:first_state] == result.logged_targets_rad[:first_state])
    # a counterfactual exits 0 and draws its targets beside the logged ones, labelled
    code, stdout, stderr = cli("replay", str(closed_loop["log"]), "--rerun", "--config", str(narrower), "--plots", str(tmp_path), "--json")
    assert code == 0, stderr
    assert {Path(p).suffix for p in json.loads(stdout)["plot_paths"]} == {".png", ".svg"}


def test_a_rerun_of_a_trial_run_with_another_code_exits_1_naming_the_tick(closed_loop, cli, tmp_path, monkeypatch):
    """A change of the code (here: the controller's servo lead, read from its config at build)
    between the trial and the re-run is a divergence: exit 1, one line naming the tick."""
    from nao_lab.trial import factory

    original = factory.build_feedback

    def changed(loaded, open_loop, rate_hz, start_ns):
        feedback = original(loaded, open_loop, rate_hz, start_ns)
        feedback.controller.config = type(feedback.controller.config)(**{**feedback.controller.config.__dict__, "servo_lead_s": 0.0})
        return feedback

    monkeypatch.setattr("nao_lab.replay.rerun.build_feedback", changed)
    code, stdout, stderr = cli("replay", str(closed_loop["log"]), "--rerun")
    assert code == 1
    assert stderr.count("\n") == 1 and "diverges from the log at tick 0 (joint_targets" in stderr
    assert "first divergence       tick 0" in stdout


@pytest.mark.slow  # a trial of several seconds
def test_a_live_trial_reruns_exactly_too(tmp_path, cli):
    """Real time: the frames come from the vision process, whenever they are ready; each
    tick's frames are logged with the tick that used them."""
    code, stdout, _ = cli("run-trial", "--duration", "2", "--output", str(tmp_path), "--json", "--no-dashboard")
    assert code == 0
    log = json.loads(stdout)["log_path"]
    result = rerun_log(log)
    assert result.ticks >= 90 and not result.diverged
    assert max(d.max_abs for d in result.diffs.values()) <= 1e-9


def test_a_log_cut_short_reruns_the_ticks_it_holds(closed_loop, tmp_path):
    # wherever the cut falls (inside a tick's messages too), the ticks the log holds whole re-run exactly
    data = closed_loop["log"].read_bytes()
    cut = tmp_path / "cut.mcap"
    for share in (0.35, 0.5, 0.6, 0.7, 0.85):
        cut.write_bytes(data[: int(len(data) * share)])
        result = rerun_log(cut)
        assert 0 < result.ticks < closed_loop["metrics"]["ticks"] and not result.diverged, share


def _shifted_calibration(calibration: dict, dx_m: float, dy_m: float) -> dict:
    """The same camera, with the world's origin moved by -(dx, dy): every floor point reads (dx, dy) further."""
    shifted = dict(calibration)
    shift = np.array([[1.0, 0.0, -dx_m], [0.0, 1.0, -dy_m], [0.0, 0.0, 1.0]])
    shifted["homography_floor_to_image"] = (np.array(calibration["homography_floor_to_image"]) @ shift).tolist()
    move = np.eye(4)
    move[:2, 3] = (-dx_m, -dy_m)
    shifted["transform_world_to_camera"] = (np.array(calibration["transform_world_to_camera"]) @ move).tolist()
    return shifted


def test_the_trials_own_calibration_reproduces_p_b_and_a_shifted_one_moves_it(closed_loop, tmp_path, cli):
    own = read_trial_log(closed_loop["log"]).yaml_attachment("calibration.yaml")
    (tmp_path / "own.yaml").write_text(yaml.safe_dump(own))
    _, report = recalibrated_rerun(closed_loop["log"], tmp_path / "own.yaml")
    assert max(report["p_b_shift_max_abs_m"].values()) <= 1e-9 and report["joint_targets_max_abs_diff_rad"] <= 1e-9
    (tmp_path / "moved.yaml").write_text(yaml.safe_dump(_shifted_calibration(own, 0.010, -0.004)))
    code, stdout, stderr = cli("replay", str(closed_loop["log"]), "--calibration", str(tmp_path / "moved.yaml"), "--json")
    assert code == 0, stderr
    moved = json.loads(stdout)
    assert moved["p_b_shift_final_m"]["x"] == pytest.approx(0.010, abs=2e-4)
    assert moved["p_b_shift_final_m"]["y"] == pytest.approx(-0.004, abs=2e-4)
    assert moved["p_b_shift_max_abs_m"]["x"] == pytest.approx(0.010, abs=1e-3)


def _as_format_1(source: Path, target: Path) -> Path:
    """The log as an older version wrote it: log_format 1, no tick on its detections."""
    with open(source, "rb") as stream_in, open(target, "wb") as stream_out:
        reader = make_reader(stream_in)
        writer = Writer(stream_out)
        writer.start()
        schema_ids, channel_ids = {}, {}
        for record in reader.iter_metadata():
            metadata = dict(record.metadata)
            if record.name == "nao_lab.recorder":
                metadata.pop("log_format")
            writer.add_metadata(record.name, metadata)
        for schema, channel, message in reader.iter_messages():
            if schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channel_ids:
                channel_ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, schema_ids[schema.id])
            data = message.data
            if channel.topic == "/vision/detections":
                decoded = json.loads(data)
                decoded.pop("tick_index", None)
                data = json.dumps(decoded).encode()
            writer.add_message(channel_ids[channel.id], message.log_time, data, message.publish_time)
        writer.finish()
    return target


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--config", "{tmp}/x.yaml"], "--config goes with --rerun"),
        (["--rerun", "--calibration", "{tmp}/x.yaml"], "give one"),
        (["--rerun", "--tolerance", "nan"], "--tolerance must be a non-negative number"),
        (["--rerun", "--config", "{tmp}/missing.yaml"], "missing.yaml"),
        (["--rerun", "--config", "{tmp}/bad.yaml"], "controller.kp"),
        (["--calibration", "{tmp}/missing.yaml"], "missing.yaml"),
    ],
)
def test_bad_rerun_inputs_exit_2_with_one_line(closed_loop, cli, tmp_path, argv, message):
    (tmp_path / "bad.yaml").write_text("controller:\n  kp: 3\n")
    code, stdout, stderr = cli("replay", str(closed_loop["log"]), *[a.format(tmp=tmp_path) for a in argv])
    assert code == 2 and stdout == ""
    assert stderr.count("\n") == 1 and message in stderr and "Traceback" not in stderr


def test_a_log_of_an_older_format_is_refused_for_a_rerun(closed_loop, cli, tmp_path):
    old = _as_format_1(closed_loop["log"], tmp_path / "old.mcap")
    code, stdout, stderr = cli("replay", str(old), "--rerun")
    assert code == 2 and stderr.count("\n") == 1 and "log format 1" in stderr
