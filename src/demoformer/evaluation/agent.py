"""A demoformer policy behind Meta-World's own evaluation protocol (``metaworld.evaluation``).

``metaworld_agent`` returns an object with the ``metaworld.evaluation.Agent`` protocol
(``eval_action(observations)``, ``reset(env_mask)``) for ``metaworld.evaluation.evaluation``.
Meta-World's MT1 environments (``gym.make_vec("Meta-World/MT1", ...)``) are goal-observable
(``partially_observable=False``: the goal is ``obs[36:39]``), as the policies need. Their
variations are the 50 goals that ``MT1(task, seed)`` draws, so they are not the evaluation seeds
of ``demoformer.evaluation.evaluate``. ``make_vec`` gives every sub-environment the same seed,
hence the same sequence of variations; ``mt1_envs`` seeds each sub-environment differently.

A learned policy advances all rows of its batch in lockstep (one decoding step counter), so a
row cannot restart alone. The agent keeps groups of environments that started their episodes at
the same step, one policy copy per group; a reset moves the masked environments out of their
groups into a new one. Groups shrink with ``select`` and their copies are reused once empty.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import metaworld
import numpy as np

from demoformer.config import EvalConfig
from demoformer.data.store import Demo
from demoformer.envs.catalog import ACTION_DIM
from demoformer.errors import UserError
from demoformer.evaluation.finetuned import load_finetuned
from demoformer.training.fewshot import FewShotPolicy


@dataclass
class _Group:
    """Environments whose episodes started together, driven by one policy copy."""

    policy: Any
    envs: list[int] = field(default_factory=list)


class MetaWorldAgent:
    """Meta-World's ``Agent`` protocol over a demoformer policy (``reset`` / ``act`` / ``select``).

    Each new episode is conditioned on ``demos[demo_index]``, or on a demonstration drawn from a
    generator seeded with ``seed`` when ``demo_index`` is None.
    """

    def __init__(
        self, policy, demos: Sequence[Demo], demo_index: int | None = None, seed: int = 0
    ) -> None:
        if not demos:
            raise UserError("the agent needs at least one demonstration")
        if demo_index is not None and not 0 <= demo_index < len(demos):
            raise UserError(f"demo_index {demo_index} out of range for {len(demos)} demos")
        self.demos = list(demos)
        self.demo_index = demo_index
        self.rng = np.random.default_rng(seed)
        self._template = copy.deepcopy(policy)
        self._spare = [policy]
        self._groups: list[_Group] = []
        self.copies = 1

    def _demo(self) -> Demo:
        index = self.demo_index
        if index is None:
            index = int(self.rng.integers(len(self.demos)))
        return self.demos[index]

    def reset(self, env_mask: np.ndarray) -> None:
        """Start new episodes in the environments where ``env_mask`` is True."""
        restart = [int(i) for i in np.flatnonzero(np.asarray(env_mask, dtype=bool))]
        if not restart:
            return
        leaving = set(restart)
        for group in list(self._groups):
            keep = [j for j, env in enumerate(group.envs) if env not in leaving]
            if len(keep) == len(group.envs):
                continue
            if keep:
                group.policy.select(keep)
                group.envs = [group.envs[j] for j in keep]
            else:
                self._groups.remove(group)
                self._spare.append(group.policy)
        if not self._spare:
            self._spare.append(copy.deepcopy(self._template))
            self.copies += 1
        policy = self._spare.pop()
        policy.reset([self._demo() for _ in restart], len(restart))
        self._groups.append(_Group(policy, restart))

    def eval_action(self, observations: np.ndarray) -> np.ndarray:
        """One action in [-1, 1] per environment for observations [num_envs, 39]."""
        obs = np.asarray(observations, dtype=np.float32)
        actions = np.zeros((len(obs), ACTION_DIM))
        for group in self._groups:
            actions[group.envs] = group.policy.act(obs[group.envs])
        return np.clip(actions, -1.0, 1.0)


def metaworld_agent(
    policy_or_run_dir,
    demos: Sequence[Demo] | None = None,
    demo_index: int | None = None,
    seed: int = 0,
    device: str | None = None,
) -> MetaWorldAgent:
    """An agent for ``metaworld.evaluation.evaluation`` from a fine-tuned run folder or a
    ``FewShotPolicy`` (its policy and demonstrations; a folder is loaded on ``device``, the
    ``eval`` section's by default), or from a policy module with ``demos``."""
    policy = policy_or_run_dir
    if isinstance(policy_or_run_dir, str | os.PathLike):
        policy = load_finetuned(policy_or_run_dir, device or EvalConfig().device)
    if isinstance(policy, FewShotPolicy):
        policy, demos = policy.module, policy.demos if demos is None else demos
    if demos is None:
        raise UserError("a policy object needs the demonstrations to condition it on")
    return MetaWorldAgent(policy, demos, demo_index, seed)


def mt1_envs(task: str, num_envs: int = 1, seed: int = 0, max_episode_steps: int | None = None):
    """A synchronous vector of Meta-World MT1 environments of ``task`` (same-step autoreset),
    sub-environment ``i`` seeded with ``seed + i`` so that they run different variations;
    episodes end at ``max_episode_steps`` (Meta-World's 500 by default)."""

    def make(i: int):
        return lambda: metaworld.make_mt_envs(
            task, seed=seed + i, max_episode_steps=max_episode_steps
        )

    return gym.vector.SyncVectorEnv(
        [make(i) for i in range(num_envs)], autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
    )
