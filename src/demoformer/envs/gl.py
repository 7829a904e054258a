"""MuJoCo's off-screen OpenGL back-end, ``MUJOCO_GL``: ``egl`` on a machine with an NVIDIA
device (or when ``PYOPENGL_PLATFORM=egl``), else ``osmesa`` (software rendering, package
``libosmesa6``). Nothing is set on import: the command line's entry point (and the Makefile)
choose it, and so does rendering set-up when it is still unset."""

from __future__ import annotations

import os


def choose_gl_backend() -> str:
    """Set ``MUJOCO_GL`` for off-screen rendering unless it is set already; returns it."""
    platform = os.environ.get("PYOPENGL_PLATFORM", "").lower()
    if platform not in ("egl", "osmesa"):
        platform = "egl" if os.path.exists("/dev/nvidia0") else "osmesa"
    return os.environ.setdefault("MUJOCO_GL", platform)
