"""Space segment: the simulated ERA arm, its latency link, cameras and onboard autonomy."""

import ctypes.util
import os

# Headless rendering by default. MuJoCo picks its GL backend when it is first imported, so this
# must run before any ``import mujoco``. Set MUJOCO_GL yourself to choose another. Without an EGL
# library rendering is disabled, and the sim server runs with its cameras off. The cameras' renderer
# process (``sim_server.renderer_process``) inherits the choice through the environment.
if "MUJOCO_GL" not in os.environ:
    os.environ["MUJOCO_GL"] = "egl" if ctypes.util.find_library("EGL") else "disable"
