"""Supervised autonomy (issue 25): the flap procedure run onboard against a move-and-wait operator.

Three parts, each on ``era-sim`` processes started here (``--no-cameras``, the link delays below, the
arm at home), driven by a scripted ground (a ``TeleopClient`` that holds command authority, so its
heartbeat runs as the console's does):

* **(a) the flap procedure from a cold start** (``--delay`` each way, default 2.5 s): the whole flap of
  ``harness.flap``: three cuts that free a flap (three sides of a rectangle on the blanket, ``FLAP_UV``:
  a 0.15 m side, the 0.30 m free edge, the other 0.15 m side; the fourth side is the hinge), each
  starting where the last one ended, the change to the gripper, the fold of the flap's free edge to
  120°, and the change back to the cutter (``--no-back``: without it). It runs at each autonomy level
  (``--variants``: ``anomaly``, ``contact``, ``step``), the ground answering each gate with ``go`` as
  soon as it sees the hold in ``P/tm/procedure``, and the **baseline**: a move-and-wait operator that
  sends each step as its own telecommand (``P/tc/cut`` start, ``P/tc/tool`` change, ``P/tc/fold``) only
  once it has seen the previous one's ending event. Each variant runs on a fresh ``era-sim`` (cold: the
  arm at home, the blanket whole, the cutter in hand). Reported: wall time from the first command sent
  to the ground seeing the end (the procedure ``done``; the last ending event), from the ``start`` too,
  the ground's round trips (the commands whose answer or outcome it waited for), the onboard work on
  the arm's clock (each step from its begin: the start's answer, its gate's ``go`` reaching the arm, or
  the previous step's end, to its ``procedure_step`` event; the baseline: each command's answer to its
  ending event), the same in sim time (the steps' ``actual_s`` of ``P/tm/procedure``; the baseline's
  from the joint states' clock), the onboard checks (the answer's onboard stamp minus the command's
  arrival: the procedure's whole check at load and at start, each command's plan), the overhead =
  wall - work in round trips against the issue's targets, the RTF and the load average.
* **(b) an anomaly injected**: ``era-sim --blanket-feature hard_point,U,V,R`` with the hard point on
  the second line (``HARD_POINT``), autonomy ``anomaly``; two answers (``--answers``): ``skip`` (the
  held cut retracts, the procedure goes on with the third) and ``go`` then ``skip`` (on through the
  hard point: it holds again, then skip). Reported: every hold (its id, reason, where along the line),
  the blade's distance past the hard point's edge when the cut held (the hold's ``along``) and where it
  stopped (the furthest point of the cut on that line in ``P/tm/blanket`` by the time the answer reached
  the arm), against the budget of tests/test_cut_holds.py, how much more was cut on that line after the
  last answer (the skip: must be 0), the steps' end states, and the procedure's end; (b) and (c) share
  one ``era-sim``, reset between runs; the raw ``P/tm/blanket`` at the end goes to ``--json``. The
  procedure here is the three cuts alone: a skipped free edge frees no flap, so a fold after it could
  only fail.
* **(c) crossing go**: a procedure of short joint moves and waits, autonomy ``step`` (a hold before
  every step), ``--races`` steps; the ground answers each hold with ``go`` at once and again after a
  seeded random delay (``--seed``): the second ``go`` names the hold just answered, and reaches the arm
  around when the next hold appears (at once after a wait; after a move, near its planned time). Every
  stale ``go`` must be rejected and release nothing: each hold is released by its own ``go`` only,
  which is accepted. Reported: the races, how many stale ``go`` reached the arm after the next hold
  was up (``is not the current one``) or before it (``no hold is waiting``), the onboard time from the
  new hold to the stale answer, and any stale ``go`` accepted (must be 0).
* **(d) a capture outside the envelope**: the whole flap procedure at autonomy ``anomaly`` on an
  ``era-sim --tool-misalign`` (default 8 mm and 1°: beyond the 5 mm, 2° envelope; every slot off), so the
  change to the gripper fails onboard (the cutter's stow refused, backed out) and holds the procedure
  (``capture_failed``). The ground answers with each of ``--capture-answers`` (``abort``: end it there;
  ``skip``: leave the change out, then skip each ``step_failed`` hold that follows), a reset between.
  Reported: every hold (reason, step, how long it held until the answer reached the arm and how far the
  joints moved meanwhile), the steps' end states, folds and changes started, the tool in hand and the
  tool box at the end (``P/tm/tool``), round trips and wall time.

Run from the repository root::

    MUJOCO_GL=egl python benchmarks/bench_procedure.py              # about 30 minutes
    MUJOCO_GL=egl python benchmarks/bench_procedure.py --variants anomaly baseline --skip-races
    MUJOCO_GL=egl python benchmarks/bench_procedure.py --quick      # proves it runs (< 90 s)
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import threading
import time

import harness
import numpy as np
from harness import spread
from harness.flap import (
    FLAP_UV,
    SPEED_MPS,
    SimClock,
    answer_of,
    arrival_s,
    cut_steps,
    events_after,
    flap_lines,
    flap_steps,
    load1,
    move_and_wait,
    step_name,
)
from harness.flap import sim_and_ground as flap_sim

from era_client import TeleopClient
from era_common.cut import plan_cut
from era_common.kinematics import DEFAULT_ACCEL_LIMIT_RADPS2
from era_common.model import SceneModel
from sim_server.cut.task import hold_brake_mps2

#: A fastener under the free edge, at its middle: u, v, radius (m).
HARD_POINT = (0.0, 0.075, 0.02)
FEATURE = "hard_point," + ",".join(f"{x:g}" for x in HARD_POINT)
VARIANTS = ("anomaly", "contact", "step", "baseline")
ANSWERS = ("skip", "go-skip")
ENDS = ("done", "aborted", "failed")
CUT_ENDS = ("cut_done", "cut_aborted", "cut_failed")
DT_S = 0.002
#: The crossing-go procedure's joint moves: out and back from home, alternating with waits.
RACE_OUT = [0.08, -0.05, 0.05, 0.0, 0.0, 0.1]
HOME = [0.0] * 6


# -- the ground -------------------------------------------------------------------------------------


def sim_and_ground(args, *extra: str):
    """A fresh ``era-sim`` at ``--delay`` and ``--speed`` with ``extra`` flags, and the ground (``harness.flap``)."""
    return flap_sim(args.delay, args.speed, *extra)


def fresh(client: TeleopClient, delay: float) -> None:
    """``P/sim/reset`` (the arm home, the blanket whole, the procedure dropped) and the link ``delay``
    each way; once the ground sees all of it."""
    client.reset()
    client.set_link(up_delay_s=delay, down_delay_s=delay)
    client.wait_for(
        lambda c: (
            (c.procedure() or {}).get("state") == "none"
            and not (c.blanket() or {}).get("cuts")
            and np.abs(c.state()["velocity"]).max() < 1e-4
            and np.abs(c.state()["position"]).max() < 1e-3
        ),
        timeout=60 + 4 * delay,
    )
    client.link()


def onboard_s(client: TeleopClient, seq: int, timeout: float) -> float:
    """From the command's arrival onboard to its answer's onboard stamp (s): the onboard check."""
    return answer_of(client, seq, timeout)["stamp"] - arrival_s(client, seq)


def run_procedure(client: TeleopClient, name: str, steps: list[dict], autonomy: str, on_hold, timeout: float):
    """Load, start and answer a procedure to its end as the scripted ground; ``on_hold(status, hold)``
    returns ``("go" | "skip" | "abort", hold id)`` (or None: the ground sends nothing). Returns what it saw."""
    seen_hold = max([0, *holds_in(client)])
    clock = SimClock(client)
    after = client.event_count
    t0 = time.monotonic()
    load_seq = client.load_procedure(name, steps, autonomy)
    loaded = answer_of(client, load_seq, timeout)
    t_loaded = time.monotonic()
    if loaded["code"] != "accepted":
        raise RuntimeError(f"load rejected: {loaded['message']}")
    trips = 1
    start_seq = client.start_procedure()
    t_start = time.monotonic()
    trips += 1  # the ground waits for what the start leads to: a hold, or the end
    holds, answers = [], []
    deadline = time.monotonic() + timeout
    while True:

        def news(c: TeleopClient, seen_hold: int = seen_hold) -> bool:
            p = c.procedure()
            return p is not None and (p["state"] in ENDS or (p["state"] == "held" and p["hold"]["hold"] > seen_hold))

        client.wait_for(news, timeout=max(1.0, deadline - time.monotonic()))
        status, t_seen = client.procedure(), time.monotonic()
        if status["state"] in ENDS:
            break
        hold = status["hold"]
        seen_hold = hold["hold"]
        holds.append({"seen_s": t_seen - t0, "step": status["step"], **hold})
        reply = on_hold(status, hold)
        if reply is None:
            continue
        action, hold_id = reply
        send = {"go": client.go, "skip": client.skip, "abort": lambda _hold: client.abort_procedure()}[action]
        seq = send(hold_id)
        answers.append({"action": action, "hold": hold_id, "seq": seq, "sent_s": time.monotonic() - t0})
        trips += 1
    t_end = time.monotonic()
    clock.close()
    for a in answers:
        a["answer"] = answer_of(client, a["seq"], 30)["code"]
    start = answer_of(client, start_seq, 30)
    if start["code"] != "accepted":
        raise RuntimeError(f"start rejected: {start['message']}")
    walls = step_walls(client, after, start, holds, answers)
    return {
        "step_wall_s": walls,
        "work_wall_s": sum(walls),
        "wall_s": t_end - t0,
        "from_start_s": t_end - t_start,
        "load_answer_s": t_loaded - t0,
        "load_check_s": onboard_s(client, load_seq, 30),
        "start_check_s": onboard_s(client, start_seq, 30),
        "trips": trips,
        "holds": holds,
        "answers": answers,
        "status": status,
        "work_sim_s": sum(s.get("actual_s") or 0.0 for s in status["steps"]),
        "step_sim_s": [s.get("actual_s") for s in status["steps"]],
        "rtf": clock.rtf(),
    }


def step_walls(client: TeleopClient, after: int, start: dict, holds: list[dict], answers: list[dict]) -> list[float]:
    """Each step's onboard wall time (s, stamps of the arm's clock): from its begin (the start's answer;
    the go past its gate reaching the arm; else the previous step's end) to its ``procedure_step``
    event. A step that held on an anomaly counts its wait for the ground too."""
    ends = [e["stamp"] for e in events_after(client, after) if e["code"] == "procedure_step"]
    go_at = {a["hold"]: arrival_s(client, a["seq"]) for a in answers if a["action"] == "go"}
    gate_of = {h["step"]: h["hold"] for h in holds if h["reason"] == "gate"}
    begin, walls = start["stamp"], []
    for k, end in enumerate(ends):
        if k in gate_of:
            begin = go_at[gate_of[k]]
        walls.append(end - begin)
        begin = end
    return walls


def holds_in(client: TeleopClient) -> list[int]:
    p = client.procedure() or {}
    return [p["hold"]["hold"]] if p.get("hold") else []


def cut_results(client: TeleopClient, after: int) -> list[dict]:
    """The ``cut_done`` / ``cut_aborted`` / ``cut_failed`` results among the events after ``after``."""
    return [e.get("result") or {"state": e["code"][4:]} for e in events_after(client, after) if e["code"] in CUT_ENDS]


# -- (a) the flap procedure ------------------------------------------------------------------------


def run_flap(args, scene: SceneModel, variant: str) -> dict:
    rtt = 2 * args.delay
    steps = flap_steps(scene, back_to_cutter=not args.no_back)
    load_start = load1()
    with sim_and_ground(args) as (_sim, client):
        if variant == "baseline":
            row = move_and_wait(client, steps)
            row.pop("operations")
        else:

            def gate_go(_status, hold):
                if hold["reason"] != "gate":
                    raise RuntimeError(f"an unexpected hold: {hold['reason']}: {hold['message']}")
                return "go", hold["hold"]

            row = run_procedure(client, "flap", steps, variant, gate_go, timeout=900)
            states = [s["state"] for s in row["status"]["steps"]]
            if row["status"]["state"] != "done" or states != ["done"] * len(steps):
                raise RuntimeError(f"the procedure ended {row['status']['state']}, steps {states}")
            row["checks_s"] = row["load_check_s"] + row["start_check_s"]
            row["gates"] = len(row["holds"])
            row.pop("status")
        row["flaps"] = client.flaps()
        row["in_hand"] = (client.latest("tool") or {}).get("in_hand")
    row["load"] = [load_start, load1()]
    row["steps"] = [step_name(s) for s in steps]
    row["work_s"] = row["work_wall_s"]  # the steps' onboard wall time, from the arm's stamps
    row["overhead_s"] = row["wall_s"] - row["work_s"]
    row["overhead_rt"] = row["overhead_s"] / rtt if rtt else math.nan
    start_work = row["from_start_s"] - row["work_s"]
    row["from_start_overhead_rt"] = start_work / rtt if rtt else math.nan
    row["target_rt"] = {"anomaly": 1, "step": len(steps) + 1, "contact": len(steps) + 1}.get(variant)
    return row


def report_flap(out: harness.Report, runs: dict[str, dict], args) -> None:
    rtt = 2 * args.delay
    rows = []
    for variant, r in runs.items():
        target = r["target_rt"]
        met = "-" if target is None else ("met" if r["from_start_overhead_rt"] <= target else "NOT met")
        rows.append(
            [
                variant,
                f"{r['wall_s']:.1f}",
                f"{r['from_start_s']:.1f}",
                r["trips"],
                r["gates"],
                " + ".join(f"{c:.1f}" for c in r["step_wall_s"]) + f" = {r['work_s']:.1f}",
                " + ".join(f"{c:.1f}" for c in r["step_sim_s"]) + f" = {r['work_sim_s']:.1f}",
                f"{r['checks_s']:.1f}",
                f"{r['overhead_s']:.1f} ({r['overhead_rt']:.2f})",
                f"{r['overhead_s'] - r['trips'] * rtt:.1f}",
                f"{r['from_start_overhead_rt']:.2f}",
                "-" if target is None else f"≤ {target}: {met}",
                f"{r['rtf'] / args.speed:.3f}",
                f"{r['load'][0]:.1f}, {r['load'][1]:.1f}",
            ]
        )
    steps = next(iter(runs.values()))["steps"]
    out.table(
        [
            "variant",
            "wall s",
            "from start s",
            "round trips",
            "gates",
            "onboard work s per step (arm's clock)",
            "sim s per step",
            "onboard checks s",
            "wall − work s (÷ RTT)",
            "wall − work − round trips s",
            "from start: (wall − work) ÷ RTT",
            "target (RTT, from start)",
            "RTF",
            "load (start, end)",
        ],
        rows,
        title=f"(a) the flap procedure from a cold start ({', '.join(steps)}), link {args.delay:g} + "
        f"{args.delay:g} s (RTT {rtt:g} s)",
    )
    base = runs.get("baseline")
    for variant, r in runs.items():
        flaps = [(f["id"], round(f["angle_deg"], 1)) for f in r["flaps"]]
        out.note(f"  {variant}: flaps {flaps}, in hand at the end: {r['in_hand']}")
        if variant == "baseline" or base is None:
            continue
        out.note(
            f"  {variant}: {r['wall_s'] - base['wall_s']:+.1f} s against the baseline "
            f"({r['wall_s'] / base['wall_s']:.3f} x); load answered after {r['load_answer_s']:.1f} s "
            f"(onboard check {r['load_check_s']:.1f} s), start's check {r['start_check_s']:.1f} s"
        )


# -- (b) the anomaly -------------------------------------------------------------------------------


def policy(answer: str):
    """The ground's answer to a force hold: ``skip`` at once; ``go-skip``: go the first time, then skip."""
    force_holds = []

    def on_hold(_status, hold):
        if hold["reason"] == "gate":  # not at autonomy anomaly
            return "go", hold["hold"]
        if hold["reason"] not in ("force_high", "force_low"):
            raise RuntimeError(f"an unexpected hold: {hold['reason']}: {hold['message']}")
        force_holds.append(hold)
        if answer == "go-skip" and len(force_holds) == 1:
            return "go", hold["hold"]
        return "skip", hold["hold"]

    return on_hold


def line_extent_m(blanket_tm: dict, start, end, near_m: float = 0.01) -> float:
    """The furthest point along start -> end (m from start) of the cuts in ``P/tm/blanket`` made along
    that line: the polylines that begin within ``near_m`` of its start (a held cut stays in the material,
    so its polyline runs on after a resume; the next cut begins at this line's end, the one before ends
    at its start); NaN when there is none."""
    start, end = np.asarray(start), np.asarray(end)
    d = (end - start) / float(np.linalg.norm(end - start))
    best = math.nan
    for poly in blanket_tm.get("cuts", []):
        points = np.asarray(poly, dtype=float).reshape(-1, 3) - start
        if len(points) and float(np.linalg.norm(points[0])) <= near_m:
            along = float((points @ d).max())
            best = along if math.isnan(best) else max(best, along)
    return best


def hold_budget_m(scene: SceneModel) -> tuple[float, float, float]:
    """The hard point's edge along the second line (m from its start), the test's budget past it (m)
    and the braking deceleration there (m/s²): the crossing seen within 3 ticks, then braking at the
    joints' limits, 1 mm for the force to reach the band (tests/test_cut_holds.py)."""
    lines = flap_lines(scene)
    first = plan_cut(*lines[0], SPEED_MPS, scene, q_current=scene.home_qpos)
    plan = plan_cut(*lines[1], SPEED_MPS, scene, q_current=first.q_standoff_end)
    (u0, v0), (u1, v1) = FLAP_UV[1]
    d = np.array([u1 - u0, v1 - v0]) / math.hypot(u1 - u0, v1 - v0)
    c = np.array(HARD_POINT[:2]) - [u0, v0]
    along, lateral = float(c @ d), float(abs(c[0] * d[1] - c[1] * d[0]))
    edge = along - math.sqrt(HARD_POINT[2] ** 2 - lateral**2)
    brake = hold_brake_mps2(plan.q_cut_start, plan.direction, DEFAULT_ACCEL_LIMIT_RADPS2)
    return edge, 1e-3 + SPEED_MPS * 3 * DT_S + SPEED_MPS**2 / (2 * brake), brake


def run_anomalies(args, scene: SceneModel, client: TeleopClient) -> dict:
    edge, budget, brake = hold_budget_m(scene)
    line = flap_lines(scene)[1]
    samples: list[tuple[float, float]] = []  # P/tm/blanket: (onboard stamp, the cut's extent on the line)

    def on_sample(kind: str, body: dict) -> None:
        if kind == "blanket":
            samples.append((float(body["stamp"]), line_extent_m(body, *line)))

    def extent_by(stamp: float) -> float:
        return max([x for t, x in samples if t <= stamp and x == x] or [math.nan])

    client.add_listener(on_sample)
    runs = {}
    try:
        for k, answer in enumerate(args.answers):
            if k:
                fresh(client, args.delay)
            samples.clear()
            after = client.event_count
            row = run_procedure(client, f"flap, {answer}", cut_steps(scene), "anomaly", policy(answer), 600)
            time.sleep(1.5)  # the blanket's telemetry comes at its own rate (on change, <= 10 Hz): the last cut
            final = extent_by(math.inf)
            results = cut_results(client, after)
            force = [h for h in row["holds"] if h["reason"] != "gate"]
            replies = {a["hold"]: a for a in row["answers"]}
            for h in force:
                reply = replies[h["hold"]]
                reached = arrival_s(client, reply["seq"])  # the answer onboard: what was cut by then
                h["answer"], h["answer_code"] = reply["action"], reply["answer"]
                h["past_edge_mm"] = (h["along"] - edge) * 1e3
                h["stopped_past_hold_mm"] = (extent_by(reached) - h["along"]) * 1e3
                h["stopped_past_edge_mm"] = (extent_by(reached) - edge) * 1e3
            last = force[-1] if force else None
            row |= {
                "steps": [s["state"] for s in row["status"]["steps"]],
                "end": row["status"]["state"],
                "force_holds": force,
                "extent_m": final,
                "blanket": client.blanket(),
                "extent_samples": list(samples),
                "final_past_edge_mm": (final - edge) * 1e3,
                # After the last hold's skip reached the arm: cut no further (0 but the 2 mm spacing of its points).
                "after_last_answer_mm": (final - extent_by(arrival_s(client, replies[last["hold"]]["seq"]))) * 1e3
                if last
                else math.nan,
                "cut_states": [r["state"] for r in results],
                "completion": [r.get("completion") for r in results],
            }
            row.pop("status")
            runs[answer] = row
    finally:
        client.remove_listener(on_sample)
    return {"edge_m": edge, "budget_m": budget, "brake_mps2": brake, "feature": FEATURE, "runs": runs}


def report_anomalies(out: harness.Report, a: dict, args) -> None:
    budget_mm = a["budget_m"] * 1e3
    rows = []
    for answer, r in a["runs"].items():
        for k, h in enumerate(r["force_holds"]):
            rows.append(
                [
                    answer if k == 0 else "",
                    f"{h['hold']} {h['reason']}",
                    f"{h['along'] * 1e3:.1f}",
                    f"{h['past_edge_mm']:+.2f}",
                    f"{h['stopped_past_hold_mm']:.2f} ({h['stopped_past_edge_mm']:.2f})",
                    "yes" if 0 < h["stopped_past_edge_mm"] <= budget_mm or k else "NO",
                    f"{h['answer']} ({h['answer_code']})",
                    f"{r['after_last_answer_mm']:.2f}" if k == len(r["force_holds"]) - 1 else "(go: cut on)",
                    ", ".join(r["steps"]) if k == 0 else "",
                    r["end"] if k == 0 else "",
                    r["trips"] if k == 0 else "",
                    f"{r['wall_s']:.1f}" if k == 0 else "",
                ]
            )
        if not r["force_holds"]:
            rows.append([answer, "none", *["-"] * 6, ", ".join(r["steps"]), r["end"], r["trips"], f"{r['wall_s']:.1f}"])
    out.table(
        [
            "answer",
            "hold",
            "along the line mm",
            "past the edge mm",
            "stopped past the hold (the edge) mm",
            f"within {budget_mm:.2f} mm of the edge",
            "ground's answer",
            "cut after the answer mm",
            "steps",
            "procedure",
            "round trips",
            "wall s",
        ],
        rows,
        title=f"(b) a hard point on the second line ({a['feature']}, edge at {a['edge_m'] * 1e3:.0f} mm along it), "
        f"autonomy anomaly, link {args.delay:g} + {args.delay:g} s",
    )
    out.note(
        f"  budget past the edge {budget_mm:.2f} mm: 1 mm + 3 ticks at {SPEED_MPS} m/s + braking at "
        f"{a['brake_mps2']:.2f} m/s² (tests/test_cut_holds.py; it holds for the first hold, the tip at speed); "
        "'stopped': the furthest point of the cut on that line in P/tm/blanket by the time the answer reached "
        "the arm; 'cut after': what was cut on that line after the last answer (skip) reached it, to the end"
    )


# -- (d) a capture outside the envelope -----------------------------------------------------------


def run_capture(args, scene: SceneModel) -> dict:
    """The whole flap procedure, autonomy ``anomaly``, on an ``era-sim --tool-misalign`` beyond the
    capture envelope: the change to the gripper fails onboard and holds (``capture_failed``); the ground
    answers it with each of ``--capture-answers`` in turn (a reset between), and ``skip`` every later
    ``step_failed`` hold. What the arm did from the hold to the answer's arrival, what came after."""
    steps = flap_steps(scene, back_to_cutter=not args.no_back)
    change = next(k for k, s in enumerate(steps) if s["kind"] == "tool_change")
    runs = {}
    moves: list[tuple[float, np.ndarray]] = []  # (onboard stamp, joints rad)
    tools: list[dict] = []

    def on_sample(kind: str, body: dict) -> None:
        if kind == "joint_states":
            moves.append((float(body["stamp"]), np.asarray(body["position"], dtype=float)))
        elif kind == "tool":
            tools.append(body)

    load_start = load1()
    with sim_and_ground(args, "--tool-misalign", args.tool_misalign) as (_sim, client):
        client.add_listener(on_sample)
        try:
            for k, answer in enumerate(args.capture_answers):
                if k:
                    fresh(client, args.delay)
                moves.clear()
                tools.clear()
                after = client.event_count

                def on_hold(status, hold, answer=answer):
                    # The change's failure: documented as capture_failed; this code says step_failed.
                    if status["step"] == change and hold["reason"] in ("capture_failed", "step_failed"):
                        return answer, hold["hold"]
                    if hold["reason"] == "step_failed":  # after a skip: the steps that needed the gripper
                        return "skip", hold["hold"]
                    raise RuntimeError(f"an unexpected hold: {hold['reason']}: {hold['message']}")

                row = run_procedure(client, f"flap, {answer}", steps, "anomaly", on_hold, 900)
                time.sleep(1.5)  # P/tm/tool at 1 Hz: the state after the end
                codes = [e["code"] for e in events_after(client, after)]
                replies = {a["hold"]: a for a in row["answers"]}
                for h in row["holds"]:
                    reached = arrival_s(client, replies[h["hold"]]["seq"])
                    window = [q for t, q in moves if h["since"] <= t <= reached]
                    h["moved_rad"] = float(np.abs(np.array(window) - window[0]).max()) if window else math.nan
                    h["waited_s"] = reached - h["since"]
                    h["answer"], h["answer_code"] = replies[h["hold"]]["action"], replies[h["hold"]]["answer"]
                first = row["holds"][0] if row["holds"] else None
                last_tool = tools[-1] if tools else {}
                row |= {
                    "answer": answer,
                    "end": row["status"]["state"],
                    "steps": [s["state"] for s in row["status"]["steps"]],
                    "first_hold_step": None if first is None else first["step"],
                    "capture_hold_at_change": first is not None
                    and first["reason"] == "capture_failed"
                    and first["step"] == change,
                    "folds_started": codes.count("fold_started"),
                    "changes_started": codes.count("tool_change_started"),
                    "in_hand": last_tool.get("in_hand"),
                    "slots": last_tool.get("slots"),
                    "misalignment": last_tool.get("misalignment"),
                    "flaps": client.flaps(),
                }
                row.pop("status")
                runs[answer] = row
        finally:
            client.remove_listener(on_sample)
    return {"misalign": args.tool_misalign, "runs": runs, "change_step": change, "load": [load_start, load1()]}


def report_capture(out: harness.Report, c: dict, args) -> None:
    rows = []
    for answer, r in c["runs"].items():
        for k, h in enumerate(r["holds"]):
            rows.append(
                [
                    answer if k == 0 else "",
                    f"{h['hold']} {h['reason']} at step {h['step']}",
                    f"{h['waited_s']:.1f}",
                    f"{h['moved_rad'] * 1e3:.3f}",
                    f"{h['answer']} ({h['answer_code']})",
                    ", ".join(r["steps"]) if k == 0 else "",
                    r["end"] if k == 0 else "",
                    f"{r['changes_started']}, {r['folds_started']}" if k == 0 else "",
                    r["in_hand"] if k == 0 else "",
                    r["trips"] if k == 0 else "",
                    f"{r['wall_s']:.1f}" if k == 0 else "",
                    f"{r['rtf'] / args.speed:.3f}" if k == 0 else "",
                ]
            )
    out.table(
        [
            "answer",
            "hold",
            "held s (to the answer onboard)",
            "joints moved meanwhile mrad",
            "ground's answer",
            "steps",
            "procedure",
            "changes, folds started",
            "in hand at the end",
            "round trips",
            "wall s",
            "RTF",
        ],
        rows,
        title=f"(d) a capture outside the envelope (era-sim --tool-misalign {c['misalign']}), the whole flap "
        f"procedure, autonomy anomaly, link {args.delay:g} + {args.delay:g} s, load "
        f"{c['load'][0]:.1f} → {c['load'][1]:.1f}",
    )
    for answer, r in c["runs"].items():
        first = r["holds"][0] if r["holds"] else {}
        out.note(f"  {answer}: the hold: {first.get('message')}")
        out.note(f"  {answer}: P/tm/tool at the end: in hand {r['in_hand']}, slots {r['slots']}, {r['misalignment']}")
        at_change = r["first_hold_step"] == c["change_step"]
        ok = at_change and r["folds_started"] == 0 and r["in_hand"] == "cutter"
        out.note(f"  {answer}: held at the change, no fold started, the cutter in hand: {'yes' if ok else 'NO'}")
        out.note(
            f"  {answer}: the hold's reason capture_failed (docs/protocol.md): "
            f"{'yes' if r['capture_hold_at_change'] else 'NO: ' + str(first.get('reason'))}"
        )


# -- (c) crossing go -------------------------------------------------------------------------------


def race_steps(n: int) -> list[dict]:
    """``n`` steps: a joint move out, a wait, a move home, a wait, ..."""
    steps = []
    for k in range(n):
        if k % 2:
            steps.append({"kind": "wait"})
        else:
            steps.append({"kind": "move", "joints": RACE_OUT if k % 4 == 0 else HOME})
    return steps


def run_races(args, client: TeleopClient) -> dict:
    rng = np.random.default_rng(args.seed)
    stale = []  # (hold answered, seq, scheduled delay)
    pending = []  # (send at monotonic s, hold id, delay)
    steps = race_steps(args.races)

    last = {}  # the move just answered: its go's seq and planned wall s; the settle beyond its plan
    extra = [0.2]

    def on_hold(status, hold):
        if last:  # this hold appeared when the move answered last ended: learn how long past its plan
            first = min(c.seq for c in client.sent_commands() if c.payload.get("hold") == last["hold"])
            extra[0] = hold["since"] - arrival_s(client, first) - last["planned_s"]
            last.clear()
        step = status["steps"][status["step"]]
        # The next hold appears when this step ends: at once after a wait, after a move near its plan.
        expected = step["planned_s"] / args.speed + extra[0] if step["kind"] == "move" else 0.0
        delay = max(0.0, expected + float(rng.uniform(-args.race_window, args.race_window)))
        pending.append((time.monotonic() + delay, hold["hold"], delay))
        if step["kind"] == "move":
            last["planned_s"] = step["planned_s"] / args.speed
            last["hold"] = hold["hold"]
        return "go", hold["hold"]

    # The stale answers are sent from this thread while the ground waits for the next hold.
    stop = threading.Event()

    def sender():
        while not stop.is_set():
            now = time.monotonic()
            for item in [p for p in pending if p[0] <= now]:
                pending.remove(item)
                stale.append((item[1], client.go(item[1]), item[2]))
            stop.wait(0.002)

    thread = threading.Thread(target=sender, name="stale-go", daemon=True)
    thread.start()
    try:
        row = run_procedure(client, "crossing go", steps, "step", on_hold, timeout=120 + 20 * args.races)
        end = time.monotonic() + 10
        while pending and time.monotonic() < end:
            time.sleep(0.05)
    finally:
        stop.set()
        thread.join(timeout=5)
    status = row["status"]
    holds = {h["hold"]: h for h in row["holds"]}
    order = sorted(holds)
    races = []
    for hold_id, seq, delay in stale:
        event = answer_of(client, seq, 30)
        later = [h for h in order if h > hold_id]
        new = holds[later[0]] if later else None
        races.append(
            {
                "hold": hold_id,
                "delay_s": delay,
                "code": event["code"],
                "message": event["message"],
                "crossed": "is not the current one" in event["message"],
                "early": "no hold is waiting" in event["message"],
                "after_new_hold_s": None if new is None else event["stamp"] - new["since"],
            }
        )
    own = row["answers"]
    return {
        "races": races,
        "holds": len(holds),
        "own_accepted": sum(a["answer"] == "accepted" for a in own),
        "own": len(own),
        "end": status["state"],
        "steps_done": sum(s["state"] == "done" for s in status["steps"]),
        "steps": len(status["steps"]),
        "wall_s": row["wall_s"],
    }


def report_races(out: harness.Report, r: dict, args) -> None:
    races = r["races"]
    crossed = [x for x in races if x["crossed"]]
    early = [x for x in races if x["early"]]
    accepted = [x for x in races if x["code"] == "accepted"]
    after = [x["after_new_hold_s"] * 1e3 for x in crossed if x["after_new_hold_s"] is not None]
    before = [x["after_new_hold_s"] * 1e3 for x in early if x["after_new_hold_s"] is not None]
    rows = [
        ["stale go sent (one per hold)", len(races)],
        ["reached the arm after the next hold was up: 'is not the current one'", len(crossed)],
        ["  onboard ms from the new hold to the stale answer, median (min..max)", spread(after, ".0f")],
        ["reached it while the step ran or after the end: 'no hold is waiting'", len(early)],
        ["  ms before the next hold, median (min..max)", spread([-b for b in before], ".0f")],
        ["stale go accepted (released a hold)", len(accepted)],
        ["holds; the ground's own go accepted", f"{r['holds']}; {r['own_accepted']} of {r['own']}"],
        ["procedure end; steps done", f"{r['end']}; {r['steps_done']} of {r['steps']}"],
    ]
    out.table(
        ["", "count"],
        rows,
        title=f"(c) crossing go: {len(races)} seeded races (seed {args.seed}), autonomy step, "
        f"link {args.race_delay:g} + {args.race_delay:g} s",
    )
    other = [x for x in races if not x["crossed"] and not x["early"]]
    for x in other:
        out.note(f"  race on hold {x['hold']}: {x['code']}: {x['message']}")
    ok = not accepted and not other and r["own_accepted"] == r["own"] and r["end"] == "done"
    out.note(f"  every stale go rejected and no hold released by one: {'yes' if ok else 'NO'}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--delay", type=float, default=2.5, help="link delay each way for (a) and (b), s")
    parser.add_argument("--speed", type=float, default=1.0, help="era-sim --speed (default 1: real time)")
    parser.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    parser.add_argument("--answers", nargs="+", choices=ANSWERS, default=list(ANSWERS), help="(b)'s answers")
    parser.add_argument("--races", type=int, default=32, help="steps (and holds) of (c)'s procedure, <= 32")
    parser.add_argument("--race-delay", type=float, default=2.5, help="link delay each way for (c), s")
    parser.add_argument("--race-window", type=float, default=0.3, help="(c)'s stale go: +- this around the next hold")
    parser.add_argument("--seed", type=int, default=25)
    parser.add_argument("--skip-flap", action="store_true")
    parser.add_argument("--skip-anomalies", action="store_true")
    parser.add_argument("--skip-races", action="store_true")
    parser.add_argument("--skip-capture", action="store_true")
    parser.add_argument("--no-back", action="store_true", help="(a), (d): no change back to the cutter at the end")
    parser.add_argument("--tool-misalign", default="8,1,25", help="(d)'s era-sim --tool-misalign MM,DEG,SEED")
    parser.add_argument(
        "--capture-answers", nargs="+", choices=["abort", "skip"], default=["abort", "skip"], help="(d)'s answers"
    )
    quick = {
        "delay": 0.2,
        "speed": 4.0,
        "variants": ["anomaly"],
        "answers": ["skip"],
        "races": 4,
        "race_delay": 0.2,
        "capture_answers": ["abort"],
    }
    args = harness.parse_args(parser, argv, quick=quick, timeout_s=1800.0)
    out = harness.Report("bench_procedure", args.json, seed=args.seed)
    scene = SceneModel()
    with harness.bounded(args.timeout, grace_s=2.0):
        if not args.skip_flap:
            runs = {}
            for variant in args.variants:
                runs[variant] = run_flap(args, scene, variant)
                print(f"  {variant}: {runs[variant]['wall_s']:.1f} s", flush=True)
            out.data["flap"] = runs
            report_flap(out, runs, args)
        if not (args.skip_anomalies and args.skip_races):  # one era-sim for both, reset between
            with sim_and_ground(args, "--blanket-feature", FEATURE) as (_sim, client):
                if not args.skip_anomalies:
                    out.data["anomalies"] = anomalies = run_anomalies(args, scene, client)
                    report_anomalies(out, anomalies, args)
                if not args.skip_races:
                    fresh(client, args.race_delay)
                    out.data["races"] = races = run_races(args, client)
                    report_races(out, races, args)
        if not args.skip_capture:
            out.data["capture"] = capture = run_capture(args, scene)
            report_capture(out, capture, args)
    out.finish()
    return 0


if __name__ == "__main__":
    with contextlib.suppress(KeyboardInterrupt):
        sys.exit(main())
    sys.exit(130)
