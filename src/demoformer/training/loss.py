"""The behaviour-cloning loss of the paper, L_bc(theta, d_m, d_n)."""

from __future__ import annotations

import torch

from demoformer.data.pairs import PairBatch


def bc_loss(predicted: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Squared L2 action error summed over action dimensions, averaged over the real (unpadded)
    steps of the batch: the paper's sum over t of ||a_t - pi(o_<=t, d_n)||^2, per step."""
    per_step = (predicted - target).pow(2).sum(-1)
    mask = mask.to(per_step.dtype)
    return (per_step * mask).sum() / mask.sum().clamp_min(1.0)


def batch_loss(policy: torch.nn.Module, batch: PairBatch) -> torch.Tensor:
    """L_bc of ``policy`` on a batch: conditioned on d_n, imitating the actions of d_m."""
    predicted = policy(batch.demo_obs, batch.demo_actions, batch.demo_mask, batch.obs, batch.mask)
    return bc_loss(predicted, batch.actions, batch.mask)
