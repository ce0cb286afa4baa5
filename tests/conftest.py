"""Shared fixtures and the test tiers. Everything is real: MuJoCo model, Zenoh sessions on loopback, Chromium.

Every test carries at least one tier marker (registered in pyproject.toml, ``--strict-markers``); a test
with none fails collection, so no new test slips out of the tiers:

- ``unit``: runs in the pytest process alone, waits for nothing and is cheap (well under a second
  of CPU, a few seconds at most): computation, parsing, a short MuJoCo run stepped as fast as it
  goes, a viser server or a Zenoh session opened and queried synchronously.
- ``slow``: as ``unit`` (in-process, no waiting), but seconds to minutes of CPU: whole cuts planned
  and simulated in MuJoCo (tests/test_cut.py). Too costly for the inner loop.
- ``process``: starts another process (a program under test, a renderer process, pip or a wheel).
- ``browser``: drives headless Chromium.
- ``realtime``: waits on the wall clock: a sim server thread and its latency link, a rate, a
  message crossing Zenoh, a timeout, anything awaited with ``tests.helpers.eventually``.

``unit`` and ``slow`` each stand alone; a test may carry several of the other three.
``scripts/test.sh --fast`` runs ``unit`` only (the developer's inner loop, under 90 s on 2 cores);
``scripts/test.sh`` runs every tier (CI). Mark a whole file with ``pytestmark = [...]`` at its top,
or each test with its own marks where a file mixes tiers.
"""

from __future__ import annotations

import hypothesis
import pytest

from era_common import gl
from era_common.model import SceneModel

#: The tier markers; pyproject.toml's ``[tool.pytest.ini_options] markers`` says what each means.
TIERS = ("unit", "slow", "process", "browser", "realtime")
#: The in-process tiers: a test in one of them carries no other tier marker.
ALONE = ("unit", "slow")


@pytest.hookimpl(tryfirst=True)  # before ``-m`` deselects: an unmarked test fails every run, not only a full one
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Fail collection for a test without a tier marker, or in ``unit`` or ``slow`` and another tier too."""
    errors = []
    for item in items:
        tiers = [tier for tier in TIERS if item.get_closest_marker(tier) is not None]
        if not tiers:
            errors.append(f"{item.nodeid}: no tier marker (one of {', '.join(TIERS)})")
        elif len(tiers) > 1 and set(tiers) & set(ALONE):
            errors.append(f"{item.nodeid}: marked {', '.join(tiers)}, but {' and '.join(ALONE)} stand alone")
    if errors:
        raise pytest.UsageError(
            "tests outside the tiers (tests/conftest.py says what each tier means):\n  " + "\n  ".join(errors)
        )
    group_for_workers(items)


#: The tiers that wait on the clock, start programs or drive Chromium: their bounds are set for a
#: machine with at most one busy loop beside them.
CLOCK_TIERS = ("process", "browser", "realtime")


def group_for_workers(items: list[pytest.Item]) -> None:
    """Groups for pytest-xdist's ``--dist loadgroup`` (``scripts/test.sh`` runs two workers).

    Every module with a test of the ``CLOCK_TIERS`` is in one group, ``clock``, run by one worker in
    the files' order: its tests never run beside each other (two software-WebGL pages, two sims
    keeping real time), as in a one-process run. The modules of computation alone (``unit`` and
    ``slow``: the random cuts simulated, the fuzzing) are groups of their own, run by the other
    worker meanwhile: one busy loop beside the clock tiers, the load their bounds are set for. A
    module stays whole on one worker (its module fixtures are made once). ``clock`` goes first: it
    is the longest, so it starts at once.

    A clock-tier module marked ``beside_clock`` (``pytestmark``) is a group of its own instead, run
    by the other worker before the computation: it drives no browser and bounds nothing on the
    wall clock tighter than a loaded machine keeps (its sim may run slower than asked and the test
    still holds), so it is the one load beside the clock group, as the computation is. It takes
    its load off the clock group, which sets the run's length.

    Without xdist the marks do nothing and only the order changes (clock modules first)."""
    beside = {item.module.__name__ for item in items if item.get_closest_marker("beside_clock")}
    clock = {item.module.__name__ for item in items if any(item.get_closest_marker(t) for t in CLOCK_TIERS)} - beside

    def group(item: pytest.Item) -> str:
        return "clock" if item.module.__name__ in clock else item.module.__name__

    def order(item: pytest.Item) -> int:
        return 0 if group(item) == "clock" else 1 if item.module.__name__ in beside else 2

    for item in items:
        item.add_marker(pytest.mark.xdist_group(group(item)))
    items.sort(key=order)  # stable: the files' own order within


def pytest_configure(config) -> None:
    # The test run is a program too: it chooses MuJoCo's GL backend (MUJOCO_GL, unless set) for the
    # renderer processes that in-process sim servers and camera rigs spawn, as era-sim's main does.
    gl.choose_mujoco_gl()


@pytest.fixture(scope="session")
def scene() -> SceneModel:
    return SceneModel()


# Property-based tests draw the same examples on every run and keep no example database, so a
# run in CI is reproducible and leaves nothing behind (tests/fuzz_cases.py sets the same itself).
hypothesis.settings.register_profile("era", derandomize=True, database=None, deadline=None)
hypothesis.settings.load_profile("era")
