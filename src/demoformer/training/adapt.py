"""Adaptation to one task: steps of a fine-tuning method (``training.methods``; the first is
Adam) on all pairs of its K demonstrations. The same procedure serves test-time fine-tuning and
the validation fine-tuning of early stopping."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from demoformer.config import FinetuneSpec
from demoformer.data.pairs import PairBatch, collate_pairs, concatenated, conditioning_pairs
from demoformer.data.store import Demo
from demoformer.training.augment import Augmentation, augmented_loss, noise_generator
from demoformer.training.loss import batch_loss
from demoformer.training.methods import finetune_method, register_method


def make_optimizer(policy: torch.nn.Module, lr: float, kind: str = "adam") -> torch.optim.Optimizer:
    """The optimiser every training loop of the project uses (multi-tensor implementations:
    fewer small kernels, the same bits as the per-tensor ones on the CPU): ``kind`` adam, or
    adam-beta1-0 (no first moment: Reptile's inner loop after Nichol et al.), or sgd."""
    params = policy.parameters()
    if kind == "sgd":
        return torch.optim.SGD(params, lr=lr, foreach=True)
    betas = (0.0, 0.999) if kind == "adam-beta1-0" else (0.9, 0.999)
    return torch.optim.Adam(params, lr=lr, betas=betas, foreach=True)


def optimizer_step(
    policy: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    batch: PairBatch,
    grad_clip: float,
    loss_fn: Callable[[PairBatch], torch.Tensor] | None = None,
) -> float:
    """One Adam step on the L_bc loss of ``batch`` (``loss_fn``, default ``batch_loss``);
    returns the loss before the step."""
    loss = loss_fn(batch) if loss_fn else batch_loss(policy, batch)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(policy.parameters(), grad_clip, foreach=True)
    optimizer.step()
    return float(loss.detach())


def adapt(
    policy: torch.nn.Module,
    demos: Sequence[Demo],
    rng: np.random.Generator,
    spec: FinetuneSpec,
    on_step: Callable[[int], None] | None = None,
) -> list[float]:
    """Fine-tune ``policy`` in place on the pairs of ``demos`` with the method ``spec.method``
    names (``training.methods``); returns the losses; ``on_step(n)`` runs after step n."""
    if spec.steps == 0:
        return []
    return finetune_method(spec.method)(policy, demos, rng, spec, on_step)


@register_method("adam")
def adam(
    policy: torch.nn.Module,
    demos: Sequence[Demo],
    rng: np.random.Generator,
    spec: FinetuneSpec,
    on_step: Callable[[int], None] | None = None,
) -> list[float]:
    """``spec.steps`` Adam steps on batches of the pairs of ``demos`` that ``spec.condition``
    names (``conditioning_pairs``), each pair once per pass in ``rng``'s order; the spec's
    augmentation (``translate``, ``obs_noise``, ``demo_dropout``) draws from a generator seeded by
    ``rng``."""
    device = next(policy.parameters()).device
    pairs = collate_pairs(conditioning_pairs(list(demos), spec.condition)).to(device)
    policy.train()
    optimizer = make_optimizer(policy, spec.lr)
    loss_fn = None
    augmentation = Augmentation.of(spec)
    if augmentation:
        generator = noise_generator(device, int(rng.integers(2**62)))
        loss_fn = augmented_loss(policy, augmentation, generator)
    losses = []
    order = np.empty(0, dtype=np.int64)
    batch_size = spec.batch_size
    for step in range(1, spec.steps + 1):
        if len(order) < min(batch_size, len(pairs)):
            order = np.concatenate([order, rng.permutation(len(pairs))])
        take, order = order[:batch_size], order[batch_size:]
        batch = pairs.rows(torch.from_numpy(take).to(device))
        losses.append(optimizer_step(policy, optimizer, batch, spec.grad_clip, loss_fn))
        if on_step:
            on_step(step)
    policy.eval()
    return losses


@torch.no_grad()
def pairs_loss(policy: torch.nn.Module, pairs: list[tuple[Demo, Demo]], chunk: int = 64) -> float:
    """L_bc of ``policy`` over ``pairs`` (per real step, as in ``bc_loss``), without gradients."""
    device = next(policy.parameters()).device
    was_training = policy.training
    policy.eval()
    total, steps = 0.0, 0
    for start in range(0, len(pairs), chunk):
        batch = collate_pairs(pairs[start : start + chunk]).to(device)
        n = int(batch.mask.sum())
        total += float(batch_loss(policy, batch)) * n
        steps += n
    policy.train(was_training)
    return total / max(steps, 1)


def heldout_pairs(
    adapt_demos: Sequence[Demo], heldout: Sequence[Demo], condition: str = "one"
) -> list[tuple[Demo, Demo]]:
    """Pairs that measure an adapted policy as it is used: imitate a held-out demonstration
    while conditioned on one of the demonstrations it was adapted on (``condition`` others: on
    all of them concatenated)."""
    if condition == "others":
        return [(m, concatenated(adapt_demos)) for m in heldout]
    return [(m, n) for m in heldout for n in adapt_demos]
