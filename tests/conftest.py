import os

# Test modules may import mujoco before codrift (which sets the same default): pixel tests need a
# headless OpenGL backend chosen before that first import.
os.environ.setdefault("MUJOCO_GL", "egl")
