"""Test-wide set-up: offscreen GL for MuJoCo before anything imports it (GLFW would abort without a
display), so the suite behaves the same from `make test` and from a bare `pytest`."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
