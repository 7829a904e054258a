"""Experts acting through ``get_action(obs)``: Meta-World's scripted policies
(``metaworld.policies``, which need the goal in the observation), expert episodes for
collection, an expert behind the learned policies' batched interface, and success rates."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from metaworld.policies import ENV_POLICY_MAP

from demoformer.envs.catalog import MAX_EPISODE_STEPS
from demoformer.envs.factory import reset_to_seed


def scripted_expert(task: str):
    """Meta-World's scripted policy for ``task`` (it needs the goal in the observation)."""
    warnings.filterwarnings("ignore", message="Constant\\(s\\) may be too high")
    return ENV_POLICY_MAP[task]()


def expert_action(expert, obs: np.ndarray) -> np.ndarray:
    """The expert's action for one observation, clipped to the action bounds [-1, 1]. The
    expert gets a copy: Meta-World's door-open and door-close policies shift the door's position
    inside the array they are given, which would otherwise corrupt the stored observation."""
    return np.clip(expert.get_action(np.array(obs, copy=True)), -1.0, 1.0).astype(np.float32)


@dataclass
class ExpertEpisode:
    """One expert episode; only successful ones become demonstrations."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    seed: int
    success: bool


NOISE_STREAM = 0xDA27
"""Second word of the seed of an episode's action-noise generator, ``[seed, NOISE_STREAM]``."""


def noisy_action(action: np.ndarray, rng: np.random.Generator, std: float) -> np.ndarray:
    """``action`` plus N(0, std^2) noise, clipped to the action bounds [-1, 1] (DART)."""
    noise = rng.normal(0.0, std, size=action.shape)
    return np.clip(action + noise, -1.0, 1.0).astype(np.float32)


def run_expert_episode(
    env, expert, seed: int, max_steps: int = MAX_EPISODE_STEPS, action_noise: float = 0.0
) -> ExpertEpisode:
    """Run the expert on the variation of ``seed`` until its first success step or ``max_steps``.
    With ``action_noise`` > 0 the executed action carries Gaussian noise of that std drawn from a
    generator seeded by ``seed`` (DART); the recorded action is always the expert's clean one."""
    obs = reset_to_seed(env, seed)
    rng = np.random.default_rng([seed, NOISE_STREAM]) if action_noise > 0 else None
    observations, actions, rewards = [], [], []
    success = False
    for _ in range(max_steps):
        action = expert_action(expert, obs)
        observations.append(obs)
        actions.append(action)
        executed = action if rng is None else noisy_action(action, rng, action_noise)
        obs, reward, _, truncated, info = env.step(executed)
        obs = np.asarray(obs, np.float32)
        rewards.append(reward)
        if info["success"]:
            success = True
            break
        if truncated:
            break
    return ExpertEpisode(
        np.stack(observations),
        np.stack(actions),
        np.asarray(rewards, np.float32),
        seed,
        success,
    )


class ExpertPolicy:
    """An expert behind the learned policies' run-time interface (a reference for evaluation:
    it ignores the demonstrations and acts from the observation alone)."""

    def __init__(self, task: str, expert=None):
        self.expert = expert if expert is not None else scripted_expert(task)
        self.batch = 0

    def reset(self, demonstrations: Sequence, batch: int | None = None) -> None:
        """Start ``batch`` (or one per demonstration) parallel episodes."""
        self.batch = batch if batch is not None else len(demonstrations)

    def act(self, observations: np.ndarray) -> np.ndarray:
        """One action per live episode."""
        return np.stack([expert_action(self.expert, o) for o in observations])

    def select(self, indices) -> None:
        """Keep only the episodes at ``indices``."""
        self.batch = len(indices)


def expert_success_rate(env, expert, seeds: Sequence[int], max_steps: int = MAX_EPISODE_STEPS):
    """Fraction of the variations ``seeds`` on which ``expert`` succeeds in ``env``, and the mean
    episode length (an episode ends at its first success)."""
    episodes = [run_expert_episode(env, expert, s, max_steps) for s in seeds]
    success = float(np.mean([e.success for e in episodes]))
    return success, float(np.mean([len(e.actions) for e in episodes]))
