"""The recorded trials as the dashboard serves them, from a short simulated trial's log: the
listing, one trial's plots and frames, and the files it refuses to serve."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from nao_lab.cli import main
from nao_lab.dashboard.app import DashboardSettings, create_app
from nao_lab.dashboard.security import TrialNotFound, trial_file
from nao_lab.dashboard.trials import TrialLibrary
from nao_lab.log.reader import read_log

BASE = "http://127.0.0.1:8765"


@pytest.fixture(scope="module")
def trials(tmp_path_factory) -> dict:
    """A trials directory: a complete log with the summary run-trial writes beside it, the same
    log without one, a log cut short, a file that is not a log, and a link out of the directory."""
    root = tmp_path_factory.mktemp("dashboard-trials")
    directory = root / "trials"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(io.StringIO()):
        code = main(["run-trial", "--fast", "--duration", "2", "--output", str(directory), "--json", "--no-dashboard"])
    assert code == 0
    metrics = json.loads(stdout.getvalue())
    log = Path(metrics["log_path"])
    assert log.with_suffix(".json").is_file()  # run-trial writes the summary beside the log
    bare = directory / "20200101T000000Z_bare.mcap"
    shutil.copy(log, bare)
    cut = directory / "20200102T000000Z_cut.mcap"
    data = log.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    (directory / "20200103T000000Z_junk.mcap").write_bytes(b"this is not an MCAP file")
    outside = root / "outside.mcap"
    shutil.copy(log, outside)
    (directory / "20200104T000000Z_link.mcap").symlink_to(outside)
    (directory / "20200107T000000Z_loop.mcap").symlink_to(directory / "20200107T000000Z_loop.mcap")
    return {"dir": directory, "log": log, "name": log.stem, "metrics": metrics, "outside": outside}


@pytest.fixture(scope="module")
def client(trials):
    app = create_app(DashboardSettings(trials_dir=trials["dir"]))
    with TestClient(app, base_url=BASE) as test_client:
        yield test_client


def test_listing_has_one_row_per_log_newest_first(client, trials):
    rows = client.get("/api/trials").json()
    names = [row["name"] for row in rows]
    assert names == [trials["name"], "20200103T000000Z_junk", "20200102T000000Z_cut", "20200101T000000Z_bare"]
    row = rows[0]
    m = trials["metrics"]
    assert row["summary"] == "ok" and row["error"] is None
    assert row["robot"] == "kinematic" and row["robot_kind"] == "mock" and row["mode"] == "closed loop" and row["config"] == "default"
    assert row["rms_x_error_m"] == m["rms_x_error_m"] and row["final_x_error_m"] == m["final_x_error_m"]
    assert row["steps"] == m["steps"] and row["abort_reason"] is None
    assert row["date"].endswith("Z") and row["date"][:4].isdigit()
    bare = next(r for r in rows if r["name"] == "20200101T000000Z_bare")
    assert bare["summary"] == "no summary" and bare["robot"] == "kinematic" and bare["rms_x_error_m"] is None
    assert bare["date"] == "2020-01-01T00:00:00Z"
    junk = next(r for r in rows if r["name"] == "20200103T000000Z_junk")
    assert "not an MCAP file" in junk["error"]
    assert "20200104T000000Z_link" not in names  # it points out of the directory
    assert "20200107T000000Z_loop" not in names  # a link to itself


def test_a_summary_written_later_shows(trials):
    library = TrialLibrary(trials["dir"])
    bare = trials["dir"] / "20200101T000000Z_bare.json"
    assert library.row("20200101T000000Z_bare")["summary"] == "no summary"
    try:
        bare.write_text(json.dumps(dict(trials["metrics"], steps=99)))  # as --json prints it
        assert library.row("20200101T000000Z_bare")["steps"] == 99
    finally:
        bare.unlink()


def test_one_trial_has_its_metrics_series_and_footholds(client, trials):
    answer = client.get(f"/api/trials/{trials['name']}").json()
    assert answer["metrics"] == json.loads(trials["log"].with_suffix(".json").read_text())
    assert {k: answer["metrics"][k] for k in trials["metrics"]} == trials["metrics"]
    series = answer["series"]
    n = len(series["t_s"])
    assert n == answer["metrics"]["ticks"] and series["stride"] == 1 and series["source"] == "ground_truth"
    for key in ("x_b_m", "x_d_m", "error_m", "y_b_m", "y_d_m", "x_estimate_m", "y_estimate_m"):
        assert len(series[key]) == n, key
    assert series["t_s"][0] == 0.0 and series["t_s"] == sorted(series["t_s"])
    np.testing.assert_allclose(series["error_m"], np.subtract(series["x_b_m"], series["x_d_m"]), atol=1e-12)
    # the second half's RMS of the plotted error is the summary's
    t = np.asarray(series["t_s"])
    error = np.asarray(series["error_m"])[t >= t[-1] / 2 - 1e-9]
    assert np.sqrt(np.mean(error**2)) == pytest.approx(answer["metrics"]["rms_x_error_m"], rel=0.05)
    assert answer["footholds"] and {f["side"] for f in answer["footholds"]} <= {"left", "right"}
    assert all(abs(f["y_m"]) > 0.02 for f in answer["footholds"])  # a foot lands beside the path
    assert any("trial started" in e["message"] for e in answer["events"])
    assert answer["truncated"] is False and answer["start_ns"] > 0
    decimated = client.get(f"/api/trials/{trials['name']}", params={"max_points": 10}).json()["series"]
    assert len(decimated["t_s"]) <= 10 and decimated["stride"] > 1


def test_the_footholds_and_events_are_the_logs_read_model(client, trials):
    """One definition of a foothold: the page's are replay's, where the runner scored them."""
    from nao_lab.log.trial_log import read_trial_log
    from nao_lab.replay.trial_data import load_trial

    answer = client.get(f"/api/trials/{trials['name']}").json()
    replayed = load_trial(trials["log"]).footholds
    assert [(f["side"], f["x_m"], f["y_m"], f["t_s"]) for f in answer["footholds"]] == [(f.side, f.x_m, f.y_m, f.t_s) for f in replayed]
    assert [f["step"] for f in answer["footholds"]] == list(range(1, len(replayed) + 1))
    assert [(e["name"], e["message"]) for e in answer["events"]] == [(e.name, e.text) for e in read_trial_log(trials["log"]).events]


def test_frames_their_jpegs_and_detections(client, trials):
    frames = client.get(f"/api/trials/{trials['name']}/frames").json()
    log = read_log(trials["log"])
    images = log.topic("/camera/image")
    assert [f["stamp_ns"] for f in frames] == [m.stamp_ns for m in images]
    assert [f["index"] for f in frames] == list(range(len(images)))
    last = len(frames) - 1
    response = client.get(f"/api/trials/{trials['name']}/frames/{last}.jpg")
    assert response.status_code == 200 and response.headers["content-type"] == "image/jpeg"
    assert response.content[:2] == b"\xff\xd8"
    from nao_lab.log.reader import decode_image

    assert response.content == decode_image(images[last].message)
    detections = client.get(f"/api/trials/{trials['name']}/frames/{last}/detections").json()
    assert detections["index"] == last and detections["offset_ms"] == 0.0  # each logged frame was detected
    overlay = detections["detections"]
    assert overlay["type"] == "detections" and {f["side"] for f in overlay["feet"]} == {"left", "right"}
    assert all(len(f["corners_px"]) == 4 for f in overlay["feet"])
    # the base and the path, drawn as live, with the trial's own calibration: the base lies
    # between the feet's tags, on the path's line through the image
    feet_px = np.array([c for f in overlay["feet"] for c in f["corners_px"]])
    base_px = np.array(overlay["base_px"])
    assert np.linalg.norm(base_px - feet_px.mean(axis=0)) < 0.5 * np.ptp(feet_px, axis=0).max() + 40
    path_px = np.array(client.get(f"/api/trials/{trials['name']}").json()["path_px"])
    assert path_px.shape == (31, 2) and np.all((path_px >= 0) & (path_px < [1920, 1080]))
    along = path_px[-1] - path_px[0]
    offset = base_px - path_px[0]
    assert abs(along[0] * offset[1] - along[1] * offset[0]) / np.linalg.norm(along) < 60  # px from the path's line
    assert client.get(f"/api/trials/{trials['name']}/frames/{last + 1}.jpg").status_code == 404


def test_a_log_cut_short_still_plots_and_shows_its_frames(client):
    answer = client.get("/api/trials/20200102T000000Z_cut").json()
    assert answer["truncated"] is True and answer["summary"] == "no summary"
    assert 0 < len(answer["series"]["t_s"])
    frames = client.get("/api/trials/20200102T000000Z_cut/frames").json()
    assert frames
    assert client.get("/api/trials/20200102T000000Z_cut/frames/0.jpg").content[:2] == b"\xff\xd8"


def test_an_unreadable_log_is_a_422_not_a_500(client):
    response = client.get("/api/trials/20200103T000000Z_junk")
    assert response.status_code == 422 and "not an MCAP file" in response.json()["detail"]
    assert client.get("/api/trials/20200103T000000Z_junk/frames/0.jpg").status_code == 422


TRAVERSALS = [
    "../x",
    "..%2Fx",
    "%2e%2e%2fx",
    "%2e%2e",
    "..",
    ".hidden",
    "%2Fetc%2Fpasswd",
    "/etc/passwd",
    "..%5Cx",
    "%00",
    "a%00b",
    "20200104T000000Z_link",
    "20200104T000000Z_link.mcap",
    "20200107T000000Z_loop",
    "x" * 300,
]


@pytest.mark.parametrize("name", TRAVERSALS)
def test_names_that_leave_the_directory_are_refused(client, name):
    for route in ("/api/trials/{}", "/api/trials/{}/frames", "/api/trials/{}/frames/0.jpg", "/api/trials/{}/frames/0/detections"):
        response = client.get(route.format(name))
        assert response.status_code in (400, 404, 422), (route, name, response.status_code)
    page = client.get(f"/trials/{name}")
    # the client resolves a bare ".." as browsers do ("/trials/.." is "/"): a page, never a file
    assert page.status_code in (400, 404, 422) or ("/" in name or name == "..") and page.headers["content-type"].startswith("text/html")


@pytest.mark.parametrize("name", ["../x", "..", "/etc/passwd", "a/b", "a\\b", ".x", "20200104T000000Z_link", "x\x00"])
def test_trial_file_accepts_only_plain_names_inside_the_directory(trials, name):
    with pytest.raises(TrialNotFound):
        trial_file(trials["dir"], name)


def test_trial_file_follows_links_that_stay_inside(trials, tmp_path):
    inside = trials["dir"] / "20200105T000000Z_inside.mcap"
    inside.symlink_to(trials["log"])
    try:
        assert trial_file(trials["dir"], inside.stem) == trials["log"].resolve()
        assert trial_file(trials["dir"], inside.name) == trials["log"].resolve()
    finally:
        inside.unlink()


JUNK = ["-1", "abc", "1e3", "99999999999999999999", "..", "%2e%2e%2f", "%00", "null", "x" * 500, "%FF", " ", "0x10"]


def test_no_get_route_answers_500_to_junk(client, trials):
    paths = client.get("/openapi.json").json()["paths"]
    names = [trials["name"], "20200103T000000Z_junk", *JUNK]
    checked = 0

    def check(path: str, query: dict) -> None:
        nonlocal checked
        response = client.get(path, params=query)
        assert response.status_code < 500, (path, query, response.status_code, response.text[:200])
        checked += 1

    for template, operations in paths.items():
        if "get" not in operations:
            continue
        parameters = operations["get"].get("parameters", [])
        queries = [p["name"] for p in parameters if p["in"] == "query"]
        for name in names if "{name}" in template else [""]:
            for index in ["0", *JUNK] if "{index}" in template else [""]:
                check(template.replace("{name}", name).replace("{index}", index), {})
        valid = template.replace("{name}", trials["name"]).replace("{index}", "0")
        for junk in JUNK if queries else []:
            check(valid, {q: junk for q in queries})
    assert checked > 300


def test_the_log_cache_is_bounded_and_rereads_a_changed_file(trials, tmp_path):
    copy = tmp_path / "20200106T000000Z_copy.mcap"
    shutil.copy(trials["log"], copy)
    library = TrialLibrary(tmp_path, cache_size=1)
    first = library.detail(copy.stem)
    shutil.copy(trials["dir"] / "20200102T000000Z_cut.mcap", copy)  # the file changes under the cache
    os.utime(copy, ns=(1, 1))
    second = library.detail(copy.stem)
    assert first["truncated"] is False and second["truncated"] is True
