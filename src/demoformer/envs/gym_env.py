"""A goal-observable Meta-World task as a plain Gymnasium environment whose ``reset(seed=s)``
builds the variation of seed ``s`` (``reset_to_seed``), so that an episode's recorded seed
rebuilds its variation. Datasets exported to Minari name it in their environment spec, and
``MinariDataset.recover_environment()`` makes it again with ``gym.make``."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec

from demoformer.envs.catalog import ACTION_DIM, MAX_EPISODE_STEPS, OBS_DIM
from demoformer.envs.factory import make_env, reset_to_seed

ENV_ID = "demoformer/MetaWorld-v0"
ENTRY_POINT = "demoformer.envs.gym_env:SeededMetaWorldEnv"
OBSERVATION_SPACE = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
"""The goal-observable observation (Meta-World's own space bounds the goal at 0)."""
ACTION_SPACE = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)


class SeededMetaWorldEnv(gym.Wrapper):
    """``make_env(task)`` behind Gymnasium's API: ``reset(seed=s)`` is the variation of seed
    ``s``; without a seed, the next variation of Meta-World's own generator."""

    def __init__(self, task: str, render_mode: str | None = None) -> None:
        env = make_env(task)
        env.render_mode = render_mode
        super().__init__(env)
        self.task = task
        self.observation_space = OBSERVATION_SPACE

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        """Start an episode on the variation of ``seed`` (float32 observation [39])."""
        if seed is None:
            obs, info = self.env.reset()
            return np.asarray(obs, dtype=np.float32), info
        return reset_to_seed(self.env, seed), {"seed": int(seed)}


def env_spec(task: str) -> EnvSpec:
    """The Gymnasium spec that rebuilds ``task`` (500-step limit) with ``gym.make(spec)``."""
    return EnvSpec(
        ENV_ID,
        entry_point=ENTRY_POINT,
        max_episode_steps=MAX_EPISODE_STEPS,
        disable_env_checker=True,
        kwargs={"task": task},
    )
