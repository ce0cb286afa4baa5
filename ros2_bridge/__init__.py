"""The arm on ROS 2: ``era-ros2`` mirrors the telemetry as ROS 2 topics and takes joint commands from ROS.

No ROS install is needed: ROS 2's Zenoh middleware (rmw_zenoh, Jazzy and later) speaks Zenoh, so the
bridge is a Zenoh program that writes what an rmw_zenoh node writes (``rmw_zenoh``: keys, liveliness
tokens, attachments; ``ros_messages``: CDR through ``rosbags`` and the pinned type hashes; ``node``: a
node with publishers and subscriptions). A ROS 2 user on the same Zenoh router (``rmw_zenohd``) sees
the node with ``ros2 node list``, echoes ``/joint_states`` and opens RViz2 on ``/robot_description``
(``urdf``, from the MJCF model) and ``/tf`` (``frames``). ``bridge`` wires it to a ``TeleopClient``.
"""
