"""Reptile (Algorithm 1 of the paper): for each training task, take k inner Adam steps from
theta to W on batches of pairs of that task, then move theta <- theta + beta (W - theta)."""

from __future__ import annotations

from collections.abc import Callable

import torch

from demoformer.data.pairs import PairBatch, PairSampler
from demoformer.training.adapt import optimizer_step


def reptile_step(
    theta: list[torch.Tensor], weights: list[torch.Tensor], meta_lr: float
) -> list[torch.Tensor]:
    """theta <- theta + meta_lr * (W - theta), in place on ``theta``; returns ``theta``."""
    torch._foreach_lerp_(theta, weights, meta_lr)
    return theta


def reset_adam_state(optimizer: torch.optim.Optimizer) -> None:
    """Zero Adam's moments and step counts in place, so no state leaks between tasks and
    nothing is re-allocated."""
    for state in optimizer.state.values():
        for value in state.values():
            if torch.is_tensor(value):
                value.zero_()


class Reptile:
    """The meta-learner: one parameter snapshot theta, an inner Adam optimiser reused across
    tasks, and an accumulator for meta-batches of several tasks."""

    def __init__(
        self,
        policy: torch.nn.Module,
        optimizer: torch.optim.Optimizer,
        inner_steps: int,
        inner_batch_size: int,
        meta_batch: int = 1,
        keep_inner_optimizer: bool = False,
        grad_clip: float = 1.0,
        loss_fn: Callable[[PairBatch], torch.Tensor] | None = None,
    ):
        self.policy, self.optimizer = policy, optimizer
        self.params = [p for p in policy.parameters()]
        self.theta = [p.detach().clone() for p in self.params]
        self.delta = [torch.zeros_like(p) for p in self.params]
        self.inner_steps, self.inner_batch_size = inner_steps, inner_batch_size
        self.meta_batch, self.keep_inner_optimizer = meta_batch, keep_inner_optimizer
        self.grad_clip, self.loss_fn = grad_clip, loss_fn

    def sync_theta(self) -> None:
        """Take theta from the policy's current parameters (after loading or resuming)."""
        torch._foreach_copy_(self.theta, [p.detach() for p in self.params])

    def inner_loop(self, sampler: PairSampler, task: str, device: torch.device) -> list[float]:
        """k Adam steps on batches of pairs of ``task`` starting from theta; leaves W in place."""
        with torch.no_grad():
            torch._foreach_copy_(self.params, self.theta)
        if not self.keep_inner_optimizer:
            reset_adam_state(self.optimizer)
        return [
            optimizer_step(
                self.policy,
                self.optimizer,
                sampler.batch(self.inner_batch_size, task).to(device),
                self.grad_clip,
                self.loss_fn,
            )
            for _ in range(self.inner_steps)
        ]

    def meta_epoch(
        self, sampler: PairSampler, tasks: list[str], meta_lr: float, device: torch.device
    ) -> list[float]:
        """Visit every task once (in the order given); meta-update after each group of
        ``meta_batch`` tasks with the average of their W - theta. Returns the inner losses."""
        losses = []
        for start in range(0, len(tasks), self.meta_batch):
            group = tasks[start : start + self.meta_batch]
            for task in group:
                losses += self.inner_loop(sampler, task, device)
                with torch.no_grad():
                    if len(group) == 1:
                        reptile_step(self.theta, self.params, meta_lr)
                    else:
                        torch._foreach_add_(self.delta, torch._foreach_sub(self.params, self.theta))
            if len(group) > 1:
                with torch.no_grad():
                    torch._foreach_add_(self.theta, self.delta, alpha=meta_lr / len(group))
                    torch._foreach_zero_(self.delta)
        with torch.no_grad():
            torch._foreach_copy_(self.params, self.theta)
        return losses
