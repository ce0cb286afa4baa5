"""The benchmarks' one harness: processes, their CPU and memory, statistics, a watchdog, the report.

Every ``benchmarks/bench_*.py`` takes what it measures with from here, and nothing from another
benchmark:

* ``harness.procs``: programs of ours as subprocesses (``Proc``, ``started``), who is ours
  (``remember``, ``kill_ours``), CPU and memory of a process, its threads and the processes below it
  (``cpu_s``, ``tree_cpu_s``, ``descendants``, ``rss_mb``, ``smaps_rollup_mb``, ...) through psutil, the machine's busy
  CPU (``system_busy_s``), and the watchdog (``bounded``, ``arm_watchdog``);
* ``harness.stats``: medians that skip NaN, percentiles, ``median (min..max)`` cells, ratios,
  ``seq`` gaps, interleaved repeat orders;
* ``harness.report``: the run's header line (machine, load, date) and ``Report``: markdown tables
  and notes printed as they come, everything also written as JSON with ``--json PATH``;
* ``harness.teleop``: what several benchmarks drive and record through a ``TeleopClient`` (the
  turning wrist, the frames and joint states received, the link flags, the page helpers);
* ``harness.poses``: the moving arm the renderer benchmarks render (``arm_path``; imported as a
  submodule);
* ``harness.flap``: the standard flap (three cuts, the gripper, a fold) from the ground: its steps, an
  ``era-sim`` with a ground holding authority, the move-and-wait operator, the sim's clock.

psutil is the ``bench`` extra of ``pyproject.toml`` (``pip install -e '.[bench]'``); nothing outside
``benchmarks/`` imports it.

Scripts run as ``python benchmarks/bench_x.py`` have only ``benchmarks/`` on ``sys.path``: importing
this package puts the repository root before it, so ``tests.*`` helpers and this checkout's packages
import (``tests/browser.py``'s Chromium flags, ``tests/lines.py``'s random cut lines, ...).
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from harness.procs import (  # noqa: E402  (after the path above)
    CLK_TCK,
    Proc,
    age_s,
    arm_watchdog,
    bounded,
    busy_loops,
    cpu_s,
    descendants,
    ensure_mujoco_gl,
    free_endpoint,
    free_port,
    is_renderer,
    kill_ours,
    peak_rss_mb,
    remember,
    rss_mb,
    smaps_mappings_mb,
    smaps_rollup_mb,
    sockets,
    started,
    system_busy_s,
    thread_cpu_s,
    threads_cpu_s,
    tree_cpu_s,
)
from harness.report import Report, add_output_args, machine_line, parse_args  # noqa: E402
from harness.stats import med, percentile, ratio, rotations, seq_gaps, spread  # noqa: E402

__all__ = [
    "CLK_TCK",
    "ROOT",
    "Proc",
    "Report",
    "add_output_args",
    "age_s",
    "arm_watchdog",
    "bounded",
    "busy_loops",
    "cpu_s",
    "descendants",
    "ensure_mujoco_gl",
    "free_endpoint",
    "free_port",
    "is_renderer",
    "kill_ours",
    "machine_line",
    "med",
    "parse_args",
    "peak_rss_mb",
    "percentile",
    "ratio",
    "remember",
    "rotations",
    "rss_mb",
    "seq_gaps",
    "smaps_mappings_mb",
    "smaps_rollup_mb",
    "sockets",
    "spread",
    "started",
    "system_busy_s",
    "thread_cpu_s",
    "threads_cpu_s",
    "tree_cpu_s",
]
