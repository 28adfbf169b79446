"""codrift: compositional drifting policies for offline and offline-to-online RL."""

import os as _os
import platform as _platform

# MuJoCo picks its OpenGL backend once, when `mujoco` is first imported. Its Linux default (GLFW)
# needs a display; EGL renders headless (Mesa's software EGL included, so CPU-only machines can
# run the pixel tasks). A backend the user set (e.g. MUJOCO_GL=osmesa) is kept.
if _platform.system() == "Linux":
    _os.environ.setdefault("MUJOCO_GL", "egl")
