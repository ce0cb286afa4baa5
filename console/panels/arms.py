"""Always in view: which arm the controls act on (the Arm selector) and each arm's state in one line (issue 26).

The selector lists the arms of the console's scene (``SceneModel.arms``: the registry's, ``era_common.arms``,
the first first) and is the one writer of ``ConsoleContext.arm``: the Joints sliders and Apply, the ghost,
Take command and the grapple act on the arm it names; the first arm's tasks say why they are off while
another is selected (``ConsoleContext.first_arm_block``). Stop (and Esc) stays every arm's (``P/tc/stop``).

Under it, one line per arm (``console.text.arm_line_html``): its joint states live or not, moving or still,
who holds command over it (you, another operator, nobody) and, for an arm with a grapple, the grapple's
state from its ``P/arm/<arm>/tm/grapple`` (``console.text.grapple_words``: "holding the client", or "free ·
759 mm, 18.3° from the fixture"; "not telemetered" while none has come: an older sim). The lines are sent at
the text rate (at once when the selection, an arm's liveness or a grapple's holding changed) and only when
they changed, as the banner.

This panel also draws the other arms' telemetered bodies (``console.arm_figure``), from their own
``P/arm/<arm>/tm/joint_states``, and is the one writer of ``ConsoleContext.others_live``.
"""

from __future__ import annotations

import logging

import numpy as np

from console import text
from console.panels.always import POSE_RESOLUTION_RAD, TELEMETRY_LOST_S
from console.panels.base import ConsoleContext, Panel, Snapshot, set_content
from era_common.arms import FIRST_ARM, arm_spec
from era_common.rest import AT_REST_RADPS
from era_common.wire import SimInfo

log = logging.getLogger("era.console")

ORDER = 2.2  # after Stop (2) and its note (2.1), before a command in flight's line (2.5) and the tabs (3)
BASE_TOLERANCE_M = 1e-6  # P/sim/info's base this far from the console's model's: said once in the log


def joint_states_kind(arm: str) -> str:
    """The client's kind of ``arm``'s joint states (``TeleopClient.since_last``)."""
    return "joint_states" if arm == FIRST_ARM else f"arm/{arm}/joint_states"


class ArmsPanel(Panel):
    """The Arm selector, each arm's state line, and the other arms drawn where their joint states put them."""

    TAB = None

    def __init__(self, ctx: ConsoleContext):
        super().__init__(ctx)
        gui = ctx.gui
        self.arm_names: tuple[str, ...] = tuple(ctx.scene_model.arms) or (FIRST_ARM,)
        self.selector = gui.add_dropdown(
            "Arm",
            self.arm_names,
            initial_value=ctx.arm,
            hint="the arm the Joints sliders, the ghost, Take command and the grapple act on (Stop stops every arm)",
            order=ORDER,
        )
        self.selector.on_update(lambda _e: self.select(str(self.selector.value)))
        self._sim_arms: set[str] | None = None  # the arms P/sim/info lists (None: none said yet)
        self._warned_bases: set[str] = set()
        self._shown_now: tuple | None = None  # (selected arm, arms lost) the lines last sent with
        self.lines = gui.add_html(self._lines_html({}), order=ORDER + 0.01)

    def select(self, arm: str) -> None:
        """Make ``arm`` the arm the controls act on (the selector's callback; a test's too)."""
        if arm not in self.arm_names or arm == self.ctx.arm:
            return
        self.ctx.arm = arm
        if self.selector.value != arm:
            self.selector.value = arm
        log.info("the controls act on arm %s", arm)

    def refresh_info(self, info: SimInfo) -> None:
        if info.arms is None:
            return
        self._sim_arms = {a.name for a in info.arms}
        for arm in info.arms:  # the sim's base against the console's model: the 3D view draws the model's
            ids = self.ctx.scene_model.arms.get(arm.name)
            far = ids is not None and not np.allclose(
                arm.base.position_m, ids.spec.base_position_m, atol=BASE_TOLERANCE_M
            )
            if far and arm.name not in self._warned_bases:
                self._warned_bases.add(arm.name)
                log.warning(
                    "the sim's %s base %s is not this console's model's: drawn at the model's", arm.name, arm.base
                )

    def _lines_html(self, states: dict[str, tuple[float | None, dict | None]]) -> str:
        ctx = self.ctx
        lines = []
        for arm in self.arm_names:
            since, state = states.get(arm, (None, None))
            if self._sim_arms is not None and arm not in self._sim_arms:
                lines.append(text.arm_absent_html(arm))
                continue
            moving = None if state is None else bool(np.abs(np.asarray(state["velocity"])).max() > AT_REST_RADPS)
            lines.append(
                text.arm_line_html(
                    arm,
                    selected=arm == ctx.arm,
                    since_s=since,
                    live=ctx.arm_live(arm),
                    moving=moving,
                    holder=ctx.arm_holder(arm),
                    operator=ctx.client.operator,
                    grapple=text.grapple_words(ctx.client.grapple_state(arm=arm))
                    if arm_spec(arm).grapple is not None
                    else None,
                )
            )
        return "<div id='era-arms' style='padding-bottom:4px'>" + "".join(lines) + "</div>"

    def _holding(self) -> tuple[bool | None, ...]:
        """Each grapple arm's ``holding`` as telemetered (None: no grapple state yet)."""
        found = []
        for arm in self.arm_names:
            if arm_spec(arm).grapple is not None:
                state = self.ctx.client.grapple_state(arm=arm)
                found.append(None if state is None else bool(state["holding"]))
        return tuple(found)

    def refresh(self, snapshot: Snapshot) -> None:
        ctx, client = self.ctx, self.ctx.client
        states: dict[str, tuple[float | None, dict | None]] = {
            FIRST_ARM: (snapshot.since_joint_states_s, snapshot.state)
        }
        for arm, figure in ctx.scene.figures.items():
            state, since = client.state(arm=arm), client.since_last(joint_states_kind(arm))
            live = state is not None and since is not None and since <= TELEMETRY_LOST_S
            if ctx.others_live.get(arm) != live:
                ctx.others_live = ctx.others_live | {arm: live}
            states[arm] = (since, state)
            if state is not None:
                q = np.asarray(state["position"], dtype=float)
                if np.abs(q - figure.arm_q).max() > POSE_RESOLUTION_RAD:  # a still arm sends nothing
                    figure.set_arm(q)
        # At the text rate, and at once when the selection or an arm's liveness changed.
        now = (ctx.arm, tuple(not ctx.arm_live(arm) for arm in self.arm_names), self._holding())
        if snapshot.text or now != self._shown_now:
            self._shown_now = now
            set_content(self.lines, self._lines_html(states))
