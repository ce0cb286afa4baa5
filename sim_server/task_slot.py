"""The one task the arm runs at a time (a cut, a tool change, or none), and what its state changes send down."""

from __future__ import annotations

from sim_server.cut import CutTask
from sim_server.downlink import Downlink


class TaskSlot:
    """Holds the current ``CutTask`` and reports each of its state changes once: task telemetry, and an
    event for a start (``cut_started``), a hold (``cut_hold``, with the hold) and a resume
    (``cut_resumed``), and each end (``cut_done``, ``cut_aborted``, ``cut_failed``).

    Used on the physics thread only.
    """

    def __init__(self, downlink: Downlink):
        self.task: CutTask | None = None
        self._downlink = downlink
        self._reported_state = "idle"

    @property
    def running(self) -> bool:
        """A task is there and has not finished."""
        return self.task is not None and not self.task.finished

    def start(self, task: CutTask) -> None:
        """Hold ``task`` (its motion already started) and report its first state."""
        self.task = task
        self._reported_state = ""
        self.report()

    def cancel(self, reason: str) -> None:
        """Cancel the running task, if any (a command superseded it)."""
        if self.running:
            self.task.cancel(reason)
            self.report()

    def fail(self, reason: str) -> None:
        """Fail the running task, if any (a safety stop); the change is reported on the next ``report``."""
        if self.running:
            self.task.fail(reason)

    def clear(self) -> None:
        """No task any more (a reset), nothing reported."""
        self.task = None
        self._reported_state = "idle"

    def publish(self) -> None:
        """Send the task status now."""
        self._downlink.task(self.task)

    def report(self) -> None:
        """If the task's state changed since the last report: its telemetry now, and its event."""
        task = self.task
        if task is None or task.state == self._reported_state:
            return
        was, state = self._reported_state, task.state
        self._reported_state = state
        self.publish()
        event_for = getattr(task, "event_for", None)  # a task other than the cut says its own events
        if event_for is not None:
            event = event_for(state)
            if event is not None:
                self._downlink.event(*event)
            return
        if state == "held":
            self._downlink.event("warning", "cut_hold", task.hold.message, hold=task.hold)
        elif was == "held" and state == "cutting":
            self._downlink.event("info", "cut_resumed", task.message)
        elif state == "approach":
            self._downlink.event("info", "cut_started", "autonomous cut started: approach")
        elif state == "done":
            self._downlink.event("info", "cut_done", f"cut done: {task.message}", result=task.result())
        elif state == "aborted":
            self._downlink.event("warning", "cut_aborted", task.message)
        elif state == "failed":
            self._downlink.event("error", "cut_failed", task.message)
