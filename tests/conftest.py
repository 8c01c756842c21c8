"""Shared fixtures: one model per test module (pinocchio data is per user)."""

from __future__ import annotations

import pytest

from nao_lab.config import load_config
from nao_lab.model.nao_model import NaoModel


@pytest.fixture(scope="module")
def model() -> NaoModel:
    """The default V6 model."""
    return NaoModel()


@pytest.fixture(scope="module")
def default_config():
    """The embedded default config, loaded."""
    return load_config()
