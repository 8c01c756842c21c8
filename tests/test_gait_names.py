"""A gait is named by a file of the user's or by a library gait's name, from any directory:
check-gait, analyze-gains --gait, a config's `gait:` and a sweep's `--param gait=`."""

from __future__ import annotations

import json

import pytest

from nao_lab.cli import main
from nao_lab.config import gait_library, load_config, resolve_gait
from nao_lab.errors import ConfigError
from nao_lab.trial.sweep import with_values

LIBRARY = {g.name: g.path for g in gait_library()}


@pytest.fixture()
def empty_dir(tmp_path, monkeypatch):
    """The current directory: an empty one, far from the source tree."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_library_names_its_gaits_by_their_files():
    assert {"default", "walk_0.02_m_s", "walk_0.03_m_s", "walk_0.05_m_s", "walk_0.06_m_s"} <= set(LIBRARY)


@pytest.mark.parametrize("name", sorted(LIBRARY))
def test_every_library_gait_resolves_by_name_from_an_empty_directory(empty_dir, name):
    assert resolve_gait(name) == LIBRARY[name]


@pytest.mark.parametrize("written", ["default.yaml", "gaits/default.yaml", "configs/gaits/default.yaml"])
def test_the_shipped_paths_resolve_from_anywhere(empty_dir, written):
    assert resolve_gait(written) == LIBRARY["default"]


def test_a_users_file_wins_over_a_library_name(empty_dir):
    (empty_dir / "gaits").mkdir()
    mine = empty_dir / "gaits" / "default.yaml"
    mine.write_text(LIBRARY["walk_0.03_m_s"].read_text())
    assert resolve_gait("gaits/default.yaml").resolve() == mine.resolve()
    assert resolve_gait(str(mine)) == mine


def test_an_unknown_gait_lists_the_librarys_names(empty_dir):
    with pytest.raises(ConfigError, match="gait file not found") as caught:
        resolve_gait("walk_0.04_m_s")
    assert all(name in str(caught.value) for name in LIBRARY)
    with pytest.raises(ConfigError):
        resolve_gait(str(empty_dir / "default"))  # a path that is not there is not taken for a name


def test_check_gait_takes_a_library_name_from_an_empty_directory(empty_dir, capsys):
    assert main(["check-gait", "default", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["gait"] == "default"


def test_check_gait_refuses_an_unknown_name_in_one_line(empty_dir, capsys):
    assert main(["check-gait", "gaits/nope.yaml"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "walk_0.03_m_s" in err and "Traceback" not in err


def test_analyze_gains_takes_a_library_name(empty_dir, capsys):
    assert main(["analyze-gains", "--gait", "walk_0.03_m_s", "--json"]) in (0, 1)
    assert "continuous" in json.loads(capsys.readouterr().out)


def test_a_config_names_a_library_gait(tmp_path):
    (tmp_path / "lab.yaml").write_text("gait: walk_0.03_m_s\n")
    assert load_config(tmp_path / "lab.yaml").gait.source == LIBRARY["walk_0.03_m_s"]


def test_a_sweep_parameter_names_a_library_gait(empty_dir):
    assert with_values({}, {"gait": "walk_0.05_m_s"})["gait"] == str(LIBRARY["walk_0.05_m_s"].resolve())
