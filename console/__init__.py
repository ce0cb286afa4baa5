"""Ground segment: the operator console and the teleoperation client."""
