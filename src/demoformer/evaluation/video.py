"""Videos of evaluation episodes, each beside the demonstration that conditioned it (rendering
set up by ``demoformer.envs.rendering``): H.264 MP4, or a small looping GIF for a README."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import imageio.v2 as imageio
import numpy as np

from demoformer.data.store import Demo
from demoformer.envs.factory import make_envs, reset_to_seed
from demoformer.envs.rendering import DEFAULT_CAMERA, render_frame, setup_rendering
from demoformer.evaluation.rollout import RolloutSpec, choose_demo, rollout
from demoformer.io.atomic import atomic_path

VIDEO_PATTERN = "episode_{:03d}.mp4"
DEFAULT_FPS = 40
"""Frames per second of the videos: half real time (a Meta-World step lasts 12.5 ms)."""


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
    """Encode RGB ``frames`` as an H.264 MP4 at ``path``, atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, keep_suffix=True) as tmp:
        with imageio.get_writer(tmp, fps=fps, codec="libx264", macro_block_size=2) as writer:
            for frame in frames:
                writer.append_data(frame)


def write_gif(path: Path, frames: Sequence[np.ndarray], fps: int = DEFAULT_FPS, stride: int = 1):
    """Write every ``stride``-th of RGB ``frames`` (and the last) as a looping GIF, atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    kept = list(frames[::stride]) + ([frames[-1]] if (len(frames) - 1) % stride else [])
    with atomic_path(path, keep_suffix=True) as tmp:
        imageio.mimsave(tmp, kept, duration=1000 * stride / fps, loop=0)


def write_video(path: Path, frames: Sequence[np.ndarray], fps: int = DEFAULT_FPS, stride: int = 1):
    """A GIF (``write_gif``) if ``path`` ends in ``.gif``, else an MP4 of every frame."""
    if Path(path).suffix == ".gif":
        write_gif(path, frames, fps, stride)
    else:
        write_mp4(path, frames, fps)


DEFAULT_SPEC = RolloutSpec()
"""Evaluation's default rollout: one demonstration by seed, to the first success."""


def render_episodes(
    policy,
    task: str,
    demos: Sequence[Demo],
    seeds: Sequence[int],
    path_pattern: Path | str,
    size: int = 128,
    fps: int = DEFAULT_FPS,
    camera: str = DEFAULT_CAMERA,
    stride: int = 1,
    spec: RolloutSpec = DEFAULT_SPEC,
) -> list[Path]:
    """Run the episodes of ``seeds`` as one batch and write video ``i`` to
    ``str(path_pattern).format(i)`` (``write_video``: MP4, or GIF keeping every ``stride``-th
    frame): the episode (left) beside its demonstration (right), replayed in the first
    episode's environment once the batch has ended (a software renderer costs a third of a
    second to set up)."""
    envs = [setup_rendering(env, size, camera) for env in make_envs(task, len(seeds))]
    frames: list[list[np.ndarray]] = [[] for _ in seeds]
    try:
        rollout(
            policy,
            task,
            demos,
            seeds,
            spec,
            envs=envs,
            on_step=lambda i, env: frames[i].append(render_frame(env)),
        )
        paths = []
        for i, seed in enumerate(seeds):
            demo = demos[choose_demo(seed, len(demos), spec.rng_seed)]
            path = Path(str(path_pattern).format(i))
            write_video(path, side_by_side(frames[i], replay_frames(envs[0], demo)), fps, stride)
            paths.append(path)
    finally:
        for env in envs:
            env.close()
    return paths
