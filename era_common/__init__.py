"""What both segments use: the wire contract, Zenoh sessions, program helpers and the pure pieces.

The space segment (``sim_server``) and the ground segment (``console``) both import this package;
it imports neither, and nothing here runs the onboard loop:

* ``protocol``: the keys, the telecommands (a registry of typed messages) and their validation;
* ``messages``: the telemetry and control-plane payloads of docs/protocol.md as typed messages;
* ``codec``: frozen dataclasses to and from JSON, and their JSON Schemas (``schemas`` writes them);
* ``link_settings``: the latency link's fields, defaults, ranges and their CLI flags;
* ``cameras``: the camera registry (wire name, MJCF name, label, pose, default size);
* ``zenoh_session``: every program's Zenoh flags and session;
* ``cli``: logging, signals, exit;
* ``kinematics``: the seed's D-H chain, joint limits and rates, FK, Jacobian, IK;
* ``model`` and ``assets``: the MJCF scene and the facts read from it;
* ``collision``: clearance checks of joint paths against the spacecraft;
* ``trajectory``: timing of the arm's setpoint motions;
* ``cut``: planning the autonomous cut (the console previews with the very planner the arm runs);
* ``gl`` and ``render_process``: MuJoCo's offscreen rendering in a process of its own (the sim's
  cameras, the console's predicted view).
"""
