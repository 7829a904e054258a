"""MP4 videos of evaluation episodes, each beside the demonstration that conditioned it.

Rendering is off-screen through MuJoCo's OpenGL back-ends. Unless ``MUJOCO_GL`` is already set,
importing this module sets it to ``egl`` on a machine with an NVIDIA device (or when
``PYOPENGL_PLATFORM=egl``) and to ``osmesa`` (software rendering, package ``libosmesa6``)
otherwise; gymnasium reads it when an environment first renders.

Meta-World's ``corner*`` cameras are rolled by 180 degrees (their up axis points down), so their
raw frames are upside down; ``render_frame`` turns such frames the right way up (a 180-degree
rotation, not a vertical flip, which would mirror the scene).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def _default_gl() -> str:
    platform = os.environ.get("PYOPENGL_PLATFORM", "").lower()
    if platform in ("egl", "osmesa"):
        return platform
    return "egl" if os.path.exists("/dev/nvidia0") else "osmesa"


os.environ.setdefault("MUJOCO_GL", _default_gl())

from demoformer.dataset import Demo  # noqa: E402
from demoformer.errors import UserError  # noqa: E402
from demoformer.evaluate import choose_demo, make_envs, rollout  # noqa: E402
from demoformer.tasks import MAX_EPISODE_STEPS, reset_to_seed  # noqa: E402

DEFAULT_CAMERA = "corner4"
"""Meta-World's front-corner view of the table and the arm (the usual ``corner2`` view moved
closer, as in many Meta-World video setups)."""

DEFAULT_FPS = 40
"""Frames per second of the videos: half real time (a Meta-World step lasts 12.5 ms)."""


def setup_rendering(env, size: int = 128, camera: str = DEFAULT_CAMERA):
    """Make ``env`` (from ``make_env``) render ``size`` x ``size`` RGB frames from ``camera``,
    with a shadow map sized to the frames (the 4096-pixel default halves software speed)."""
    import mujoco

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


def replay_frames(env, demo: Demo) -> list[np.ndarray]:
    """Frames of ``demo`` replayed in ``env`` from its seed (Meta-World is deterministic)."""
    reset_to_seed(env, demo.seed)
    frames = [render_frame(env)]
    for action in demo.actions:
        env.step(np.asarray(action, dtype=np.float32))
        frames.append(render_frame(env))
    return frames


def side_by_side(left: Sequence[np.ndarray], right: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Frames of two clips next to each other; the shorter clip holds its last frame."""
    n = max(len(left), len(right))
    return [
        np.concatenate([left[min(t, len(left) - 1)], right[min(t, len(right) - 1)]], axis=1)
        for t in range(n)
    ]


def write_mp4(path: Path, frames: Sequence[np.ndarray], fps: int = DEFAULT_FPS) -> None:
    """Encode RGB ``frames`` as an H.264 MP4 at ``path`` (written to a temporary name first)."""
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    with imageio.get_writer(tmp, fps=fps, codec="libx264", macro_block_size=2) as writer:
        for frame in frames:
            writer.append_data(frame)
    os.replace(tmp, path)


def render_episodes(
    policy,
    task: str,
    demos: Sequence[Demo],
    seeds: Sequence[int],
    path_pattern: Path | str,
    size: int = 128,
    fps: int = DEFAULT_FPS,
    camera: str = DEFAULT_CAMERA,
    demo_select: str = "seed",
    max_steps: int = MAX_EPISODE_STEPS,
    stop_at_success: bool = True,
    rng_seed: int = 0,
) -> list[Path]:
    """Run the episodes of ``seeds`` as one batch and write video ``i`` to
    ``str(path_pattern).format(i)``: the episode (left) beside its demonstration (right)."""
    envs = [setup_rendering(env, size, camera) for env in make_envs(task, len(seeds) + 1)]
    demo_env, envs = envs[0], envs[1:]
    frames: list[list[np.ndarray]] = [[] for _ in seeds]
    try:
        rollout(policy, task, demos, seeds, demo_select=demo_select, max_steps=max_steps,
                stop_at_success=stop_at_success, rng_seed=rng_seed, envs=envs,
                on_step=lambda i, env: frames[i].append(render_frame(env)))  # fmt: skip
        paths = []
        for i, seed in enumerate(seeds):
            demo = demos[choose_demo(seed, len(demos), rng_seed)]
            path = Path(str(path_pattern).format(i))
            write_mp4(path, side_by_side(frames[i], replay_frames(demo_env, demo)), fps)
            paths.append(path)
    finally:
        for env in (demo_env, *envs):
            env.close()
    return paths
