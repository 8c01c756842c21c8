"""Every output a command cannot write is refused before any work (exit 2, one line naming the
path and why, no traceback), and a command creates the directories it writes into."""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import time
from pathlib import Path

import pytest

from nao_lab.cli import build_parser, main
from nao_lab.commands.common import writable_dir, writable_file
from nao_lab.config import load_config
from nao_lab.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
CALIBRATION = REPO / "configs" / "calibration" / "default_synthetic.yaml"
#: A path no process can create: /proc takes no new files or directories, even from root
#: (a directory made read-only would not stop root, who runs the tests in CI).
UNWRITABLE = "/proc/nao-lab-x"

#: Each output flag: its id, the command line ({out} the output, {tmp} the test's directory),
#: whether the output is a directory or a file, and the function that starts the command's
#: work: it must not be called when the output is refused.
OUTPUTS = [
    ("run-trial --output", ["run-trial", "--fast", "--duration", "1", "--no-dashboard", "--output", "{out}"], "dir", "nao_lab.commands.run_trial.build_trial"),
    ("simulate --plot", ["simulate", "--duration", "1", "--plot", "{out}"], "file", "nao_lab.commands.simulate.run_simulation"),
    (
        "simulate full-order --log",
        ["simulate", "--model", "full-order", "--duration", "1", "--no-plot", "--log", "{out}"],
        "file",
        "nao_lab.commands.simulate.run_full_order_simulation",
    ),
    (
        "simulate full-order --plot",
        ["simulate", "--model", "full-order", "--duration", "1", "--no-log", "--plot", "{out}"],
        "file",
        "nao_lab.commands.simulate.run_full_order_simulation",
    ),
    ("report --output", ["report", "{tmp}/trial.mcap", "--output", "{out}"], "dir", "nao_lab.commands.report.write_report"),
    ("sweep --output", ["sweep", "--duration", "1", "--output", "{out}"], "dir", "nao_lab.commands.sweep.run_sweep"),
    ("calibrate --output", ["calibrate", "--image", "{tmp}/floor.png", "--output", "{out}"], "file", "nao_lab.vision.detector.TagDetector"),
    (
        "calibrate --annotated",
        ["calibrate", "--image", "{tmp}/floor.png", "--output", "{tmp}/calibration/floor.yaml", "--annotated", "{out}"],
        "file",
        "nao_lab.vision.detector.TagDetector",
    ),
    ("calibrate-intrinsics --output", ["calibrate-intrinsics", "{tmp}", "--output", "{out}"], "file", "cv2.imread"),
    (
        "track --output",
        ["track", "{tmp}/video.mp4", "--calibration", str(CALIBRATION), "--output", "{out}"],
        "file",
        "nao_lab.vision.calibration.load_calibration",
    ),
    ("replay --plots", ["replay", "{tmp}/trial.mcap", "--plots", "{out}"], "dir", "nao_lab.commands.replay.replay_log"),
    ("replay --rerun --plots", ["replay", "{tmp}/trial.mcap", "--rerun", "--plots", "{out}"], "dir", "nao_lab.commands.replay.rerun_log"),
    ("plan-gait --output", ["plan-gait", "--output", "{out}"], "file", "nao_lab.commands.plan_gait.plan_gait"),
    ("recover --output", ["recover", "{tmp}/trial.mcap", "--output", "{out}"], "file", "nao_lab.log.recover.recover_log"),
]

#: The bad outputs of each kind: (id, path with {file} a regular file and {dir} a directory,
#: what the message must say).
BAD = {
    "dir": [
        ("unwritable", UNWRITABLE, "cannot create"),
        ("a regular file", "{file}", "it is a file, not a directory"),
        ("under a regular file", "{file}/sub", "{file} is a file, not a directory"),
    ],
    "file": [
        ("unwritable", UNWRITABLE, "cannot create"),
        ("under a regular file", "{file}/sub", "{file} is a file, not a directory"),
        ("deep under a regular file", "{file}/sub/deeper.out", "{file} is a file, not a directory"),
        ("a directory", "{dir}", "it is a directory"),
    ],
}

CASES = [
    pytest.param(argv, flag_id.split()[-1], bad_path, reason, forbidden, id=f"{flag_id}: {bad_id}")
    for flag_id, argv, kind, forbidden in OUTPUTS
    for bad_id, bad_path, reason in BAD[kind]
]


def _not_started(*args, **kwargs):
    raise AssertionError("the command started its work before refusing its output")


def _tree(directory: Path) -> set[str]:
    return {str(path.relative_to(directory)) for path in directory.rglob("*")}


@pytest.mark.parametrize("argv, flag, bad_path, reason, forbidden", CASES)
def test_an_output_that_cannot_be_written_is_refused_before_any_work(tmp_path, monkeypatch, capsys, argv, flag, bad_path, reason, forbidden):
    work = tmp_path / "work"
    work.mkdir()
    (work / "file").write_text("a regular file\n")
    (work / "dir").mkdir()
    monkeypatch.chdir(work)  # a default output would land here, where the test sees it
    names = {"file": str(work / "file"), "dir": str(work / "dir")}
    out = bad_path.format(**names)
    command = [word.format(out=out, tmp=work) for word in argv]
    monkeypatch.setattr(forbidden, _not_started)
    before = _tree(work)
    build_parser(only=command[0])  # the command's imports are not its work: not timed
    load_config()  # nor is the first load's import of the config's models and gait

    began = time.perf_counter()
    code = main(command)
    elapsed_s = time.perf_counter() - began

    captured = capsys.readouterr()
    assert "Traceback" not in captured.out + captured.err
    assert code == 2, captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"nao-lab {command[0]}: error: cannot write {flag} {out}: "), lines[0]
    assert reason.format(**names) in lines[0]
    assert not Path(UNWRITABLE).exists()
    if command[0] == "run-trial":
        # nothing was started: no log, no directory, no probe left behind, and at once
        assert _tree(work) == before
        assert elapsed_s < 1.0, f"the refusal took {elapsed_s:.2f} s"


@pytest.mark.parametrize(
    "code, words",
    [(errno.EACCES, "permission denied"), (errno.EPERM, "permission denied"), (errno.EROFS, "read-only file system"), (errno.ENOSPC, "no space left")],
)
def test_the_refusal_says_why_in_the_words_a_user_looks_for(tmp_path, monkeypatch, code, words):
    # root writes anywhere: the file system's refusal is simulated where the probe is made
    def refuse(*args, **kwargs):
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr("nao_lab.commands.common.tempfile.mkstemp", refuse)
    with pytest.raises(ConfigError, match=f"cannot write --output {tmp_path}: cannot create files in it \\({words}\\)"):
        writable_dir(tmp_path, "--output")
    with pytest.raises(ConfigError, match=f"cannot create files in {tmp_path} \\({words}\\)"):
        writable_file(tmp_path / "out.csv", "--output")


def test_a_writable_output_is_created_with_its_parents_and_no_probe_left(tmp_path):
    assert writable_dir(tmp_path / "a" / "b", "--output") == tmp_path / "a" / "b"
    assert writable_file(tmp_path / "c" / "d" / "out.csv", "--output") == tmp_path / "c" / "d" / "out.csv"
    assert sorted(_tree(tmp_path)) == ["a", "a/b", "c", "c/d"]


@pytest.fixture(scope="module")
def full_order_run(tmp_path_factory) -> tuple[Path, dict]:
    """A short full-order simulation run in an empty directory: the directory and its summary."""
    directory = tmp_path_factory.mktemp("empty-cwd")
    stdout = io.StringIO()
    with contextlib.chdir(directory), contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(io.StringIO()):
        code = main(["simulate", "--model", "full-order", "--duration", "0.3", "--json"])
    assert code == 0
    return directory, json.loads(stdout.getvalue())


def test_simulate_full_order_creates_trials_in_an_empty_directory(full_order_run):
    directory, summary = full_order_run
    log = directory / summary["log_path"]
    assert log.parent == directory / "trials" and log.stat().st_size > 0
    assert all((directory / path).parent == directory / "trials" for path in summary["plot_paths"])


def test_recover_creates_its_output_directory(full_order_run, tmp_path, capsys):
    directory, summary = full_order_run
    output = tmp_path / "fixed" / "deeper" / "out.mcap"
    assert main(["recover", str(directory / summary["log_path"]), "--output", str(output), "--json"]) == 0
    assert output.stat().st_size > 0 and "Traceback" not in capsys.readouterr().err


def test_a_counterfactual_beside_an_unwritable_log_is_refused_before_the_rerun(monkeypatch, capsys):
    monkeypatch.setattr("nao_lab.commands.replay.rerun_log", _not_started)
    code = main(["replay", f"{UNWRITABLE}.mcap", "--rerun", "--config", str(REPO / "configs" / "default.yaml")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("nao-lab replay: error: cannot write --plots /proc: cannot create files in it (") and err.count("\n") == 1, err
