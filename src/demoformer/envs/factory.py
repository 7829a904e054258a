"""The environment factory: goal-observable Meta-World environments whose variations follow
integer seeds, and a cache of compiled MuJoCo models that makes many environments cheap."""

from __future__ import annotations

import copy
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import mujoco
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE as GOAL_OBSERVABLE

from demoformer.envs.catalog import CATEGORY_OF, MAX_EPISODE_STEPS, TASKS, suggest
from demoformer.errors import UserError

_PRISTINE_MODELS: dict[tuple, Any] = {}


def make_env(task: str):
    """A goal-observable Meta-World environment for ``task`` whose variations follow seeds
    (``reset_to_seed``); ``demoformer.envs.rendering`` sets up rendering on it."""
    if task not in CATEGORY_OF:
        raise UserError(f"unknown task {task!r}{suggest(task, TASKS)}")
    env = GOAL_OBSERVABLE[f"{task}-goal-observable"]()
    env._freeze_rand_vec = False
    env.seeded_rand_vec = True
    env.max_path_length = MAX_EPISODE_STEPS
    return env


def reset_to_seed(env, seed: int) -> np.ndarray:
    """Reset ``env`` to the variation of integer ``seed`` and return the first observation."""
    env.seed(int(seed) % 2**32)
    obs, _ = env.reset()
    return np.asarray(obs, dtype=np.float32)


@contextmanager
def compiled_model_cache() -> Iterator[None]:
    """While active, MuJoCo environments copy a cached compiled model instead of recompiling the
    XML (about 0.1-0.2 s per environment; a copy takes a few ms and gives an identical model)."""
    original = MujocoEnv._initialize_simulation

    def initialize_from_cache(env):
        key = (env.fullpath, env.width, env.height)
        if key not in _PRISTINE_MODELS:
            model, data = original(env)
            _PRISTINE_MODELS[key] = copy.copy(model)
            return model, data
        model = copy.copy(_PRISTINE_MODELS[key])
        return model, mujoco.MjData(model)

    MujocoEnv._initialize_simulation = initialize_from_cache
    try:
        yield
    finally:
        MujocoEnv._initialize_simulation = original


def make_envs(task: str, n: int) -> list:
    """``n`` goal-observable environments of ``task`` (``make_env``), compiling the model once."""
    with compiled_model_cache():
        return [make_env(task) for _ in range(n)]
