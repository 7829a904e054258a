"""Off-screen rendering of an environment: the OpenGL back-end, the camera and frame size, and
upright frames.

The OpenGL back-end is chosen by ``demoformer.envs.gl`` (the command line does it first; so
does ``setup_rendering`` when ``MUJOCO_GL`` is still unset); nothing is set on import.

Meta-World's ``corner*`` cameras are rolled by 180 degrees (their up axis points down), so their
raw frames are upside down; ``render_frame`` turns such frames the right way up (a 180-degree
rotation, not a vertical flip, which would mirror the scene).
"""

from __future__ import annotations

import mujoco
import numpy as np

from demoformer.envs.gl import choose_gl_backend
from demoformer.errors import UserError

DEFAULT_CAMERA = "corner4"
"""Meta-World's front-corner view of the table and the arm (the usual ``corner2`` view moved
closer, as in many Meta-World video setups)."""


def setup_rendering(env, size: int = 128, camera: str = DEFAULT_CAMERA):
    """Make ``env`` (from ``make_env``) render ``size`` x ``size`` RGB frames from ``camera``,
    with a shadow map sized to the frames (the 4096-pixel default halves software speed)."""
    choose_gl_backend()
    camera_id = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if camera_id < 0:
        names = [env.model.camera(i).name for i in range(env.model.ncam)]
        raise UserError(f"unknown camera {camera!r} (choose from {', '.join(names)})")
    if size < 16:
        raise UserError(f"video frames must be at least 16 pixels wide, got {size}")
    env.render_mode = "rgb_array"
    env.model.vis.global_.offwidth = max(env.model.vis.global_.offwidth, size)
    env.model.vis.global_.offheight = max(env.model.vis.global_.offheight, size)
    quality = env.model.vis.quality
    quality.shadowsize = min(quality.shadowsize, max(512, 4 * size))
    renderer = env.mujoco_renderer
    renderer.width = renderer.height = size
    renderer.camera_id = camera_id
    return env


def render_frame(env) -> np.ndarray:
    """The current RGB frame [H, W, 3] of an environment set up by ``setup_rendering``, upright."""
    viewer = env.mujoco_renderer.viewer
    if viewer is not None:
        viewer.make_context_current()
    frame = env.render()
    camera_id = env.mujoco_renderer.camera_id
    if camera_id >= 0 and env.data.cam_xmat[camera_id].reshape(3, 3)[2, 1] < 0:
        frame = frame[::-1, ::-1]
    return np.ascontiguousarray(frame)
