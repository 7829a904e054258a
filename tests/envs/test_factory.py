"""Environments: seeded variations, and the compiled-model cache's environments."""

from __future__ import annotations

import numpy as np
import pytest

from demoformer.envs.factory import make_env, make_envs, reset_to_seed

pytestmark = pytest.mark.sim
TASK = "reach-v3"


def test_seed_gives_variation():
    env = make_env("push-v3")
    a, b, c = reset_to_seed(env, 3), reset_to_seed(env, 3), reset_to_seed(env, 4)
    assert a.shape == (39,) and np.array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3
    assert np.array_equal(reset_to_seed(make_env("push-v3"), 3), a)  # a fresh env agrees


def test_cached_model_envs_match_make_env() -> None:
    action = np.array([0.5, -0.3, 0.2, 1.0], dtype=np.float32)

    def final_obs(env) -> np.ndarray:
        reset_to_seed(env, 123)
        return [env.step(action)[0] for _ in range(5)][-1]

    np.testing.assert_array_equal(final_obs(make_env(TASK)), final_obs(make_envs(TASK, 2)[1]))
