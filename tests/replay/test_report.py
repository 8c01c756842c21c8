"""`nao-lab report` of a closed-loop and an open-loop trial: one table row per trial with the
trials' own figures, the overlaid figures, and bad inputs refused in one line."""

from __future__ import annotations

import csv
import shutil

import pytest


@pytest.fixture(scope="module")
def two_trials(closed_loop, open_loop, tmp_path_factory):
    directory = tmp_path_factory.mktemp("both")
    for trial in (closed_loop, open_loop):
        shutil.copy(trial["log"], directory / trial["log"].name.replace("_default", "_open" if trial is open_loop else "_closed"))
    return directory


def test_report_of_a_directory_tabulates_and_overlays_every_trial(two_trials, closed_loop, open_loop, cli, tmp_path):
    code, stdout, _ = cli("report", str(two_trials), "--output", str(tmp_path / "out"))
    assert code == 0
    assert "nao-lab report: 2 trials" in stdout
    with open(tmp_path / "out" / "report.csv", newline="") as stream:
        rows = {row["mode"]: row for row in csv.DictReader(stream)}
    assert set(rows) == {"closed loop", "open loop"}
    for mode, trial in (("closed loop", closed_loop), ("open loop", open_loop)):
        row, metrics = rows[mode], trial["metrics"]
        for column, key in (
            ("rms_x_error_mm", "rms_x_error_m"),
            ("max_abs_x_error_mm", "max_abs_x_error_m"),
            ("final_x_error_mm", "final_x_error_m"),
            ("rms_y_error_mm", "rms_y_error_m"),
        ):
            assert float(row[column]) == pytest.approx(1e3 * metrics[key], abs=1e-9)
        assert int(row["steps"]) == metrics["steps"] and float(row["duration_s"]) == pytest.approx(metrics["duration_s"])
        assert row["robot"] == "kinematic" and row["abort_reason"] == "" and row["date"].endswith("Z")
    # the open loop falls behind x_d: NAO's steps fall short
    assert float(rows["open loop"]["final_x_error_mm"]) < float(rows["closed loop"]["final_x_error_mm"]) - 5
    markdown = (tmp_path / "out" / "report.md").read_text()
    assert markdown.count("| kinematic |") == 2 and "![tracking](tracking.png)" in markdown
    for name in ("tracking.png", "tracking.svg", "footholds.png", "footholds.svg"):
        assert (tmp_path / "out" / name).stat().st_size > 10_000


def test_report_of_files_takes_them_in_order(closed_loop, open_loop, cli, tmp_path):
    code, _, _ = cli("report", str(open_loop["log"]), str(closed_loop["log"]), "--output", str(tmp_path))
    assert code == 0
    with open(tmp_path / "report.csv", newline="") as stream:
        assert [row["mode"] for row in csv.DictReader(stream)] == ["open loop", "closed loop"]


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda tmp: (tmp / "empty").mkdir() or tmp / "empty", "no trial logs (*.mcap) in this directory"),
        (lambda tmp: (tmp / "junk.mcap").write_bytes(b"junk") and tmp / "junk.mcap", "not an MCAP file"),
        (lambda tmp: tmp / "absent.mcap", "no such file or directory"),
    ],
    ids=["no-logs", "not-mcap", "missing"],
)
def test_bad_inputs_exit_2_with_one_line(make, message, cli, tmp_path):
    path = make(tmp_path)
    code, stdout, stderr = cli("report", str(path), "--output", str(tmp_path / "out"))
    assert code == 2 and stdout == ""
    assert stderr.count("\n") == 1 and "Traceback" not in stderr
    assert stderr.startswith(f"nao-lab report: error: {path}: ") and message in stderr
