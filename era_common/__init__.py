"""What both segments use: the wire contract, Zenoh sessions, program helpers and the pure pieces.

The space segment (``sim_server``) and the ground segment (``console``) both import this package;
it imports neither, and nothing here runs the onboard loop:

* ``protocol``: the keys and the telecommand validation of docs/protocol.md;
* ``link_settings``: the latency link's fields, defaults and ranges;
* ``zenoh_session``: every program's Zenoh flags and session;
* ``cli``: logging, signals, exit;
* ``kinematics``: the seed's D-H chain, joint limits and rates, FK, Jacobian, IK;
* ``model`` and ``assets``: the MJCF scene and the facts read from it;
* ``collision``: clearance checks of joint paths against the spacecraft;
* ``trajectory``: timing of the arm's setpoint motions;
* ``cut``: planning the autonomous cut (the console previews with the very planner the arm runs).
"""
