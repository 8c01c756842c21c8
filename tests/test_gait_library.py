"""The gait library: a config that names no gait walks with the gait designed for its speed."""

from __future__ import annotations

import pytest

from nao_lab.config import default_config_path, gait_library, load_config, nearest_library_gait


def test_the_library_covers_0_02_to_0_06_m_s():
    speeds = [g.speed_m_s for g in gait_library()]
    assert speeds == sorted(speeds) and min(speeds) <= 0.02 and max(speeds) >= 0.06 and len(speeds) >= 3
    assert all(g.path.is_file() for g in gait_library())


@pytest.mark.parametrize("speed_m_s", [0.015, 0.02, 0.026, 0.034, 0.04, 0.047, 0.055, 0.07])
def test_a_config_without_a_gait_gets_the_nearest_speed(tmp_path, speed_m_s):
    (tmp_path / "c.yaml").write_text(f"trajectory: {{speed_m_s: {speed_m_s}}}\n")
    loaded = load_config(tmp_path / "c.yaml")
    distances = {g.path: abs(g.speed_m_s - speed_m_s) for g in gait_library()}
    assert distances[loaded.gait.source] == min(distances.values())
    assert loaded.gait.source == nearest_library_gait(speed_m_s).path


@pytest.mark.slow  # one of many seconds: .ci/run runs it after the default suite
def test_the_mean_speed_is_that_of_x_d_over_the_trial(tmp_path):
    # 0.02 m/s for 10 s, then 0.06 m/s for 10 s: the mean over the 20 s trial is 0.04
    (tmp_path / "c.yaml").write_text("trial: {duration_s: 20}\ntrajectory: {kind: piecewise_linear, waypoints: [[0, 0], [10, 0.2], [20, 0.8]]}\n")
    assert load_config(tmp_path / "c.yaml").gait.source == nearest_library_gait(0.04).path


def test_an_explicit_gait_always_wins(tmp_path):
    shipped = default_config_path().parent / "gaits" / "walk_0.06_m_s.yaml"
    (tmp_path / "c.yaml").write_text(f"gait: {shipped}\ntrajectory: {{speed_m_s: 0.02}}\n")
    assert load_config(tmp_path / "c.yaml").gait.source == shipped


def test_the_embedded_default_keeps_its_gait():
    loaded = load_config()
    assert loaded.gait.source.name == "default.yaml"
    assert nearest_library_gait(0.04).path == loaded.gait.source
