"""Shared fixtures: one model per test module (pinocchio data is per user)."""

from __future__ import annotations

# qi must load before pinocchio in a process that uses both (see nao_lab.robot.qi_sdk.preload_qi)
from nao_lab.robot.qi_sdk import preload_qi

preload_qi()

import pytest  # noqa: E402

from nao_lab.config import load_config  # noqa: E402
from nao_lab.model.nao_model import NaoModel  # noqa: E402


@pytest.fixture(scope="module")
def model() -> NaoModel:
    """The default V6 model."""
    return NaoModel()


@pytest.fixture(scope="module")
def default_config():
    """The embedded default config, loaded."""
    return load_config()
