"""Shared fixtures. Everything is real: MuJoCo model, Zenoh sessions on loopback, Chromium."""

from __future__ import annotations

import pytest

from sim_server.model import SceneModel


@pytest.fixture(scope="session")
def scene() -> SceneModel:
    return SceneModel()
