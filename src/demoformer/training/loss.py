"""The behaviour-cloning loss of the paper, L_bc(theta, d_m, d_n), and the training forward
pass's speed options (bf16 autocast, torch.compile, length-bucketed micro-batches)."""

from __future__ import annotations

import warnings
from contextlib import nullcontext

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


def bucketed_loss(policy, batch: PairBatch, buckets: int, encode=None, decode=None) -> torch.Tensor:
    """``batch_loss`` with the demonstrations encoded together and the episodes decoded in
    ``buckets`` micro-batches of similar lengths, each padded only to its own longest: the same
    pairs and the same loss (up to rounding), less padded work."""
    encode, decode = encode or policy._encode, decode or policy.decode
    demo = encode(batch.demo_obs, batch.demo_actions, batch.demo_mask)
    lengths = batch.mask.sum(1)
    order = torch.argsort(lengths.cpu(), stable=True).to(lengths.device)
    total = batch.obs.new_zeros(())
    for rows in order.tensor_split(buckets):
        if len(rows) == 0:
            continue
        steps = int(lengths[rows].max())
        mask = batch.mask[rows, :steps]
        predicted = decode({k: v[rows] for k, v in demo.items()},
                           policy.normalize_obs(batch.obs[rows, :steps]))  # fmt: skip
        per_step = (predicted - batch.actions[rows, :steps]).pow(2).sum(-1)
        total = total + (per_step * mask.to(per_step.dtype)).sum()
    return total / lengths.sum().clamp_min(1).to(total.dtype)


class TrainingLoss:
    """The training loss of one policy with the speed options of the ``pretrain`` section:
    ``precision`` bf16 autocasts the forward pass, ``compile`` runs it through torch.compile
    (eager again, with a warning, if compilation fails), ``length_buckets`` > 1 decodes
    length-sorted micro-batches. With the defaults it is exactly ``batch_loss``."""

    def __init__(self, policy, precision: str = "fp32", compile: bool = False,
                 length_buckets: int = 1) -> None:  # fmt: skip
        self.policy, self.precision, self.buckets = policy, precision, length_buckets
        self.compiled = None
        if compile:
            self.compiled = dict(
                forward=torch.compile(policy, dynamic=True),
                encode=torch.compile(policy._encode, dynamic=True),
                decode=torch.compile(policy.decode, dynamic=True),
            )

    def autocast(self):
        """bf16 autocast on the policy's device, or nothing (fp32)."""
        if self.precision != "bf16":
            return nullcontext()
        return torch.autocast(self.policy.device.type, dtype=torch.bfloat16)

    def _loss(self, batch: PairBatch, fns: dict | None) -> torch.Tensor:
        if self.buckets > 1:
            fns = fns or {}
            return bucketed_loss(self.policy, batch, self.buckets, fns.get("encode"),
                                 fns.get("decode"))  # fmt: skip
        if fns is None:
            return batch_loss(self.policy, batch)
        predicted = fns["forward"](batch.demo_obs, batch.demo_actions, batch.demo_mask,
                                   batch.obs, batch.mask)  # fmt: skip
        return bc_loss(predicted, batch.actions, batch.mask)

    def __call__(self, batch: PairBatch) -> torch.Tensor:
        """L_bc of the policy on ``batch``, as a differentiable fp32 scalar."""
        with self.autocast():
            if self.compiled is not None:
                try:
                    return self._loss(batch, self.compiled).float()
                except Exception as err:  # noqa: BLE001 - any compiler failure falls back
                    warnings.warn(f"torch.compile failed ({type(err).__name__}: {err}); "
                                  "training eagerly", stacklevel=2)  # fmt: skip
                    self.compiled = None
            return self._loss(batch, None).float()
