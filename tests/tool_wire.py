"""The tool tests' sim server on the wire, and how they wait on it (shared by the tool, fold and console tool tests)."""

from __future__ import annotations

import contextlib

from era_common.link_settings import LinkSettings
from tests.helpers import answer, at_rest, client_for, running_server

__all__ = ["answer", "at_rest"]  # the tool tests import them from here with the rest

#: The wire tests run the physics faster than real time (the clock is not their subject), but no faster
#: than a loaded machine keeps up with: the server applies commands between its catch-up runs of up to
#: 0.25 s x speed of sim time, and a stop must land within a phase of a few seconds.
FAST = 8.0
#: A change takes about 35 s of sim time; a loaded 2-core machine steps ~1500 ticks/s (6x real time).
CHANGE_TIMEOUT_S = 60.0


def change_ends(arm, timeout: float = CHANGE_TIMEOUT_S, answered: dict | None = None) -> dict:
    """Wait until a tool change runs, then until it ends; its last task status.

    ``answered``: the ``accepted`` event of the change to wait for. Then only task samples stamped at or
    after it count: a change that ended before it (its ``done``, repeated at 1 Hz) is not this one.
    """
    since_s = float(answered["stamp"]) if answered is not None else 0.0

    def this_change(c) -> bool:
        task = c.latest("task") or {}
        return task.get("task") == "tool_change" and float(task.get("stamp", 0.0)) >= since_s

    arm.wait_for(this_change, timeout=20)
    arm.wait_for(lambda c: this_change(c) and c.latest("task")["state"] in ("done", "aborted", "failed"), timeout)
    return arm.latest("task")


def wait_tool(arm, predicate, timeout: float = 10.0) -> dict:
    arm.wait_for(lambda c: c.latest("tool") is not None and predicate(c.latest("tool")), timeout=timeout)
    return arm.latest("tool")


@contextlib.contextmanager
def fast_server(scene):
    """A sim server on loopback, no delay, no cameras, at ``FAST``; a client that has its state and tools."""
    with (
        running_server(LinkSettings(0.0, 0.0), scene=scene, cameras=False, speed=FAST) as (server, endpoint),
        client_for(endpoint) as arm,
    ):
        arm.wait_for(lambda c: c.state() is not None and c.latest("tool") is not None, timeout=10)
        yield server, arm
