"""Space segment: the simulated ERA arm, its latency link, cameras and onboard autonomy."""

import os

# Headless rendering by default. MuJoCo picks its GL backend when it is first imported, so this
# must run before any ``import mujoco`` (set MUJOCO_GL yourself to choose another, or "disable").
os.environ.setdefault("MUJOCO_GL", "egl")
