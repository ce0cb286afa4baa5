"""Space segment: the simulated ERA arm, its latency link, cameras and onboard autonomy."""

from era_common.gl import choose_mujoco_gl

# Headless rendering by default. MuJoCo picks its GL backend when it is first imported, so this
# must run before any ``import mujoco`` (era_common.gl imports none). Set MUJOCO_GL yourself to
# choose another. Without an EGL library rendering is disabled, and the sim server runs with its
# cameras off. The cameras' renderer process (``era_common.render_process``) inherits the choice
# through the environment.
choose_mujoco_gl()
