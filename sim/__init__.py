"""MuJoCo worlds, EGL rendering, SimBase and the dm_env environment."""

import os

# Offscreen rendering through EGL unless the user chose a backend; must precede `import mujoco`.
os.environ.setdefault("MUJOCO_GL", "egl")
