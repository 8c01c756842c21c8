"""The offline tools as a lab's newcomer meets them: report's figures readable with 2 and 5
trials, simulate --compare's numbers of both modes, the full-order summary's log, a re-run
refused for a log the closed loop did not make, sweep's --param errors in the user's words, and
the replay of a cut log up to its last complete message, as far as recovery keeps."""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from nao_lab.cli import main
from nao_lab.log.reader import read_log
from nao_lab.log.recover import recover_log
from nao_lab.replay.trial_data import load_trial
from nao_lab.trial import plots


@pytest.mark.parametrize("count", [2, 5])
def test_report_figures_keep_their_axes_and_legend_inside_with_no_warning(count, closed_loop, open_loop, cli, tmp_path, recwarn, monkeypatch):
    saved = {}  # each figure's width and its axes' (width, height) as drawn [px], by file stem

    def save(figure, plt, stem, formats):
        paths = original_save(figure, plt, stem, formats)
        saved[Path(stem).name] = (figure.bbox.width, [tuple(ax.get_window_extent().size) for ax in figure.axes])
        return paths

    original_save = plots._save
    monkeypatch.setattr(plots, "_save", save)
    logs = tmp_path / "logs"
    logs.mkdir()
    for i in range(count):  # named as run-trial names them: the legend's labels are that long
        shutil.copy((closed_loop, open_loop)[i % 2]["log"], logs / f"20261224T11194{i}Z_default.mcap")
    code, _, stderr = cli("report", str(logs), "--output", str(tmp_path / "out"))
    assert code == 0 and stderr == ""
    assert [str(w.message) for w in recwarn] == []  # e.g. constrained_layout's "axes sizes collapsed to zero"
    for name in ("tracking.png", "footholds.png"):
        image = imread(tmp_path / "out" / name)
        height, width = image.shape[:2]
        assert height >= 0.35 * width, (name, image.shape)
        # nothing drawn is cut off: the image's outermost pixels are all background
        border = np.concatenate([image[0], image[-1], image[:, 0], image[:, -1]])
        assert np.all(border[:, :3] == 1.0), name
        # and the axes are not squashed into a strip by what surrounds them
        figure_width, axes = saved[name.removesuffix(".png")]
        for ax_width, ax_height in axes:
            assert ax_width >= 0.7 * figure_width and ax_height >= 0.25 * ax_width, (name, ax_width, ax_height)


def test_simulate_compare_prints_and_reports_both_modes(cli):
    code, stdout, _ = cli("simulate", "--duration", "1.5", "--compare", "--no-plot", "--json")
    assert code == 0
    payload = json.loads(stdout)
    modes = payload["modes"]
    assert list(modes) == ["closed_loop", "open_loop"]  # the asked-for mode first
    assert modes["closed_loop"]["open_loop"] is False and modes["open_loop"]["open_loop"] is True
    assert payload["rms_x_error_m"] == modes["closed_loop"]["rms_x_error_m"]  # the top level stays the asked-for mode's
    assert modes["open_loop"]["rms_x_error_m"] != modes["closed_loop"]["rms_x_error_m"]

    code, stdout, _ = cli("simulate", "--duration", "1.5", "--compare", "--no-plot")
    assert code == 0
    assert stdout.splitlines()[0] == "nao-lab simulate: summary of both modes"
    cells = {name: values for name, *values in (re.split(r"\s{2,}", line.strip()) for line in stdout.splitlines()[1:])}  # name, closed, open
    for name, key, sign in (("rms x error (2nd half)", "rms_x_error_m", ""), ("final x error", "final_x_error_m", "+")):
        assert cells[name] == [f"{1000 * modes[mode][key]:{sign}.2f} mm" for mode in ("closed_loop", "open_loop")], name
    assert cells["mode"] == ["closed loop (θ = x_b - x_st)", "open loop (θ_d, planned footholds)"]


@pytest.fixture(scope="module")
def full_order(tmp_path_factory):
    """A short full-order walk's log, and the summary simulate printed for it."""
    log = tmp_path_factory.mktemp("full-order") / "walk.mcap"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(io.StringIO()):
        code = main(["simulate", "--model", "full-order", "--duration", "0.3", "--log", str(log), "--no-plot"])
    assert code == 0
    return log, stdout.getvalue()


def test_the_full_order_summary_names_its_log(full_order):
    log, summary = full_order
    assert log.stat().st_size > 10_000
    assert [line.split()[1:] for line in summary.splitlines() if line.split()[:1] == ["log"]] == [[str(log)]]


def test_a_full_order_log_is_not_rerun_but_says_why(full_order, cli):
    log, _ = full_order
    code, stdout, stderr = cli("replay", str(log), "--rerun")
    assert code == 2 and stdout == ""
    assert stderr.count("\n") == 1 and "Traceback" not in stderr and "diverges" not in stderr
    assert stderr.startswith(f"nao-lab replay: error: {log}: the log is of the full-order model") and "no controller inputs to re-run" in stderr
    assert cli("replay", str(log))[0] == 0  # its metrics replay as ever


@pytest.mark.parametrize(
    ("param", "message"),
    [
        ("trial.sed=1,2", "--param trial.sed=1: unknown field 'trial.sed'; did you mean 'trial.seed'?"),
        ("trail.seed=1", "--param trail.seed=1: unknown field 'trail.seed'; did you mean 'trial.seed'?"),
        ("trial.seed=abc", "--param trial.seed=abc: Input should be a valid integer"),
        ("controller.servo_lead_s=-5", "--param controller.servo_lead_s=-5: Input should be greater than or equal to 0"),
    ],
    ids=["misspelt-field", "misspelt-section", "bad-value", "out-of-range"],
)
def test_sweep_param_errors_name_the_users_field_and_value(param, message, cli, tmp_path):
    code, stdout, stderr = cli("sweep", "--param", param, "--duration", "1", "--output", str(tmp_path / "out"))
    assert code == 2 and stdout == ""
    assert stderr.count("\n") == 1 and "Traceback" not in stderr
    assert stderr.startswith(f"nao-lab sweep: error: {message}"), stderr
    assert "sweep_trial.yaml" not in stderr and tempfile.gettempdir() not in stderr  # no file the user never wrote
    assert not (tmp_path / "out").exists()  # refused before any trial ran


def test_replay_of_a_cut_log_reaches_what_recover_keeps(closed_loop, cli, tmp_path):
    data = closed_loop["log"].read_bytes()
    for share in (0.35, 0.6, 0.85):  # inside a chunk each time: the stream reader dropped it whole
        cut, fixed = tmp_path / f"cut_{share}.mcap", tmp_path / f"fixed_{share}.mcap"
        cut.write_bytes(data[: int(len(data) * share)])
        kept = recover_log(cut, fixed).messages_per_topic  # the ground truth: every complete message
        read = Counter(message.topic for message in read_log(cut).messages)
        assert abs(sum(read.values()) - sum(kept.values())) <= 1 and all(abs(read[t] - kept[t]) <= 1 for t in kept), share
        code, stdout, _ = cli("replay", str(cut), "--json")
        assert code == 0
        replayed, recovered = json.loads(stdout), load_trial(fixed)
        assert replayed["truncated"] is True
        assert replayed["ticks"] == recovered.ticks and replayed["log_end_s"] == pytest.approx(recovered.log_end_s, abs=0.02), share
