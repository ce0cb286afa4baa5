"""Shared fixtures. Everything is real: MuJoCo model, Zenoh sessions on loopback, Chromium."""

from __future__ import annotations

import hypothesis
import pytest

from era_common.model import SceneModel


@pytest.fixture(scope="session")
def scene() -> SceneModel:
    return SceneModel()


# Property-based tests draw the same examples on every run and keep no example database, so a
# run in CI is reproducible and leaves nothing behind (tests/fuzz_cases.py sets the same itself).
hypothesis.settings.register_profile("era", derandomize=True, database=None, deadline=None)
hypothesis.settings.load_profile("era")
