"""Pairs (d_m, d_n) of demonstrations of one task, the unit the L_bc loss is computed on:
padding, batches, all pairs of K demonstrations, and a seeded sampler for pre-training."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from demoformer.data.store import Demo, read_task_into, read_task_lengths
from demoformer.envs.catalog import ACTION_DIM, OBS_DIM
from demoformer.errors import UserError
from demoformer.io.memory import release_freed_memory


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


def concatenated(demos: Sequence[Demo]) -> Demo:
    """One conditioning demonstration: the steps of ``demos`` end to end, in their order (the
    policy sub-samples it to its token budget as any other); its seed is the first's."""
    if len(demos) == 1:
        return demos[0]
    obs, actions, rewards = (np.concatenate([getattr(d, name) for d in demos])
                             for name in ("obs", "actions", "rewards"))  # fmt: skip
    return Demo(obs, actions, rewards, demos[0].seed, demos[0].task)


def conditioning_pairs(demos: Sequence[Demo], condition: str = "one") -> list[tuple[Demo, Demo]]:
    """The fine-tuning pairs of ``demos``: ``one``, every ordered pair (``all_pairs``);
    ``others``, each demonstration imitated while conditioned on all the others concatenated (a
    lone demonstration pairs with itself)."""
    if condition == "one" or len(demos) == 1:
        return all_pairs(demos)
    return [(m, concatenated([n for j, n in enumerate(demos) if j != i]))
            for i, m in enumerate(demos)]  # fmt: skip


class PackedDemos:
    """Every demonstration of several tasks in two flat tensors on the training device (one row
    a step, all demonstrations end to end, one zero row last for padding), so that a padded batch
    is one gather: no per-batch Python collation, and memory close to the raw arrays' bytes."""

    def __init__(self, obs: np.ndarray, actions: np.ndarray, lengths: dict[str, list[int]],
                 device: torch.device | str = "cpu"):  # fmt: skip
        self.lengths = np.array([n for ns in lengths.values() for n in ns], np.int64)
        self.obs = torch.from_numpy(obs).to(device)
        self.actions = torch.from_numpy(actions).to(device)
        self.starts = torch.from_numpy(np.cumsum(self.lengths) - self.lengths).to(device)
        counts = [len(ns) for ns in lengths.values()]
        first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int)
        self.first = dict(zip(lengths, first.tolist(), strict=True))
        self.count = dict(zip(lengths, counts, strict=True))

    @staticmethod
    def empty(lengths: dict[str, list[int]], obs_dim: int, action_dim: int):
        """Zeroed flat obs and action arrays with room for demonstrations of ``lengths``."""
        steps = sum(map(sum, lengths.values())) + 1
        return np.zeros((steps, obs_dim), np.float32), np.zeros((steps, action_dim), np.float32)

    @classmethod
    def from_demos(cls, demos_by_task: dict[str, list[Demo]], device="cpu") -> PackedDemos:
        """Pack demonstrations held in memory (in the tasks' order, then each task's)."""
        lengths = {t: [len(d.obs) for d in ds] for t, ds in demos_by_task.items()}
        first = next(d for ds in demos_by_task.values() for d in ds)
        obs, actions = cls.empty(lengths, first.obs.shape[1], first.actions.shape[1])
        start = 0
        for demo in (d for ds in demos_by_task.values() for d in ds):
            obs[start : start + len(demo.obs)] = demo.obs
            actions[start : start + len(demo.obs)] = demo.actions
            start += len(demo.obs)
        return cls(obs, actions, lengths, device)

    @classmethod
    def from_files(cls, files: dict[str, Path], limit: int | None, device="cpu") -> PackedDemos:
        """Read the first ``limit`` demonstrations of each task file straight into the packed
        arrays (the paper profile's 5,000 a task fit in about their raw bytes)."""
        lengths = {t: read_task_lengths(path)[0][:limit] for t, path in files.items()}
        obs, actions = cls.empty(lengths, OBS_DIM, ACTION_DIM)
        start = 0
        for task, path in files.items():
            steps = sum(lengths[task])
            read_task_into(path, limit, obs[start : start + steps], actions[start : start + steps])
            start += steps
        release_freed_memory()
        return cls(obs, actions, lengths, device)

    def to(self, device: torch.device | str) -> PackedDemos:
        """The same demonstrations packed on ``device``."""
        moved = copy.copy(self)
        moved.obs, moved.actions = self.obs.to(device), self.actions.to(device)
        moved.starts = self.starts.to(device)
        return moved

    def flat_obs(self) -> torch.Tensor:
        """Every observation of every demonstration, [steps, obs_dim], in the tasks' order."""
        return self.obs[:-1]

    def gather(self, ids: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Zero-padded obs [B, T, obs_dim], actions [B, T, action_dim] and mask [B, T] of the
        demonstrations ``ids``, T their longest length (the padding of ``pad``)."""
        lengths = self.lengths[ids]
        device = self.obs.device
        steps = torch.arange(int(lengths.max()), device=device)
        mask = steps < torch.from_numpy(lengths).to(device)[:, None]
        rows = self.starts[torch.from_numpy(ids).to(device)][:, None] + steps
        rows = torch.where(mask, rows, len(self.obs) - 1)
        return self.obs[rows], self.actions[rows], mask


class PairSampler:
    """Samples batches of pairs of one task's demonstrations, from a seeded generator; batches
    are gathered from the tasks' demonstrations packed on ``device`` (or as packed already)."""

    def __init__(
        self,
        demos: dict[str, list[Demo]] | PackedDemos,
        rng: np.random.Generator,
        device: torch.device | str = "cpu",
    ):
        if not isinstance(demos, PackedDemos) and not demos:
            raise UserError("no tasks to sample demonstration pairs from")
        packed = isinstance(demos, PackedDemos)
        self.packed = demos if packed else PackedDemos.from_demos(demos, device)
        self.tasks = sorted(self.packed.count)
        self.rng = rng

    def pair(self, task: str) -> tuple[int, int]:
        """Indices (d_m, d_n) of two distinct demonstrations of ``task`` (the same one if it is
        alone), into the packed demonstrations."""
        first, count = self.packed.first[task], self.packed.count[task]
        if count == 1:
            return first, first
        m, n = self.rng.choice(count, size=2, replace=False)
        return first + int(m), first + int(n)

    def batch(self, batch_size: int, task: str | None = None) -> PairBatch:
        """A batch of pairs of ``task``, or of tasks drawn uniformly per pair (multi-task)."""
        tasks = [task] * batch_size if task else self.rng.choice(self.tasks, size=batch_size)
        ids = np.array([self.pair(str(t)) for t in tasks], np.int64)
        obs, actions, mask = self.packed.gather(ids[:, 0])
        demo_obs, demo_actions, demo_mask = self.packed.gather(ids[:, 1])
        return PairBatch(demo_obs, demo_actions, demo_mask, obs, actions, mask)
