"""Pairs (d_m, d_n) of demonstrations of one task, the unit the L_bc loss is computed on:
padding, batches, all pairs of K demonstrations, and a seeded sampler for pre-training."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from demoformer.data.store import Demo
from demoformer.errors import UserError


@dataclass
class PairBatch:
    """A padded batch of pairs: the policy is conditioned on ``demo_*`` (d_n) and imitates the
    actions of the episode ``obs``/``actions`` (d_m); masks are True on real steps."""

    demo_obs: torch.Tensor
    demo_actions: torch.Tensor
    demo_mask: torch.Tensor
    obs: torch.Tensor
    actions: torch.Tensor
    mask: torch.Tensor

    def to(self, device: torch.device | str) -> PairBatch:
        """The same batch on ``device``."""
        return PairBatch(*(t.to(device, non_blocking=True) for t in vars(self).values()))

    def __len__(self) -> int:
        return self.obs.shape[0]

    def rows(self, index: torch.Tensor) -> PairBatch:
        """The pairs at ``index``, with padding beyond their longest sequences trimmed."""
        t = int(self.mask[index].sum(1).max())
        td = int(self.demo_mask[index].sum(1).max())
        return PairBatch(
            self.demo_obs[index, :td],
            self.demo_actions[index, :td],
            self.demo_mask[index, :td],
            self.obs[index, :t],
            self.actions[index, :t],
            self.mask[index, :t],
        )


def pad(arrays: Sequence[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    """Stack variable-length [T, D] arrays into a zero-padded [B, T_max, D] tensor and a mask."""
    t_max = max(len(a) for a in arrays)
    out = np.zeros((len(arrays), t_max, arrays[0].shape[1]), np.float32)
    mask = np.zeros((len(arrays), t_max), bool)
    for i, a in enumerate(arrays):
        out[i, : len(a)] = a
        mask[i, : len(a)] = True
    return torch.from_numpy(out), torch.from_numpy(mask)


def collate_pairs(pairs: Sequence[tuple[Demo, Demo]]) -> PairBatch:
    """Pad pairs (target d_m, conditioning d_n) into one batch."""
    obs, mask = pad([m.obs for m, _ in pairs])
    actions, _ = pad([m.actions for m, _ in pairs])
    demo_obs, demo_mask = pad([n.obs for _, n in pairs])
    demo_actions, _ = pad([n.actions for _, n in pairs])
    return PairBatch(demo_obs, demo_actions, demo_mask, obs, actions, mask)


def all_pairs(demos: Sequence[Demo]) -> list[tuple[Demo, Demo]]:
    """Every ordered pair of distinct demonstrations; a lone demonstration pairs with itself."""
    if len(demos) == 1:
        return [(demos[0], demos[0])]
    return [(m, n) for i, m in enumerate(demos) for j, n in enumerate(demos) if i != j]


class PairSampler:
    """Samples batches of pairs of one task's demonstrations, from a seeded generator."""

    def __init__(self, demos_by_task: dict[str, list[Demo]], rng: np.random.Generator):
        if not demos_by_task:
            raise UserError("no tasks to sample demonstration pairs from")
        self.demos_by_task = demos_by_task
        self.tasks = sorted(demos_by_task)
        self.rng = rng

    def pair(self, task: str) -> tuple[Demo, Demo]:
        """Two distinct demonstrations (d_m, d_n) of ``task`` (the same one if it is alone)."""
        demos = self.demos_by_task[task]
        if len(demos) == 1:
            return demos[0], demos[0]
        m, n = self.rng.choice(len(demos), size=2, replace=False)
        return demos[m], demos[n]

    def batch(self, batch_size: int, task: str | None = None) -> PairBatch:
        """A batch of pairs of ``task``, or of tasks drawn uniformly per pair (multi-task)."""
        tasks = [task] * batch_size if task else self.rng.choice(self.tasks, size=batch_size)
        return collate_pairs([self.pair(str(t)) for t in tasks])
