"""Observation-noise augmentation of training batches (``pretrain.obs_noise``,
``adapt.obs_noise``): Gaussian noise of std sigma in normalised-observation units on the real
steps of the imitated episode and of the conditioning demonstration, drawn from a seeded
generator that the training loop owns. Only training steps see it: held-out losses, validation
and evaluation run the policy in eval mode, where the noise is off."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial

import torch

from demoformer.data.pairs import PairBatch
from demoformer.training.loss import batch_loss


def noise_generator(device: torch.device | str, seed: int) -> torch.Generator:
    """The noise's own torch generator on ``device``, seeded with ``seed``: the noise draws
    nothing from the generators of initialisation, dropout or pair sampling."""
    return torch.Generator(device=device).manual_seed(seed)


def add_obs_noise(
    policy: torch.nn.Module, batch: PairBatch, sigma: float, generator: torch.Generator
) -> PairBatch:
    """``batch`` with raw observations moved by sigma * obs_std * N(0, 1) on real steps, i.e. by
    noise of std sigma after ``normalize_obs`` (the hand-relative features follow the noisy raw
    observations); the very batch, nothing drawn, when sigma is 0 or ``policy`` is in eval mode."""
    if sigma == 0 or not policy.training:
        return batch
    scale = sigma * policy.obs_std

    def noisy(obs: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        eps = torch.randn(obs.shape, generator=generator, device=obs.device, dtype=obs.dtype)
        return obs + eps * scale * mask.unsqueeze(-1).to(obs.dtype)

    return dataclasses.replace(
        batch, obs=noisy(batch.obs, batch.mask), demo_obs=noisy(batch.demo_obs, batch.demo_mask)
    )


def noisy_loss(
    policy: torch.nn.Module,
    sigma: float,
    generator: torch.Generator,
    loss_fn: Callable[[PairBatch], torch.Tensor] | None = None,
) -> Callable[[PairBatch], torch.Tensor]:
    """``loss_fn`` (default ``batch_loss`` of ``policy``) computed on ``add_obs_noise`` batches:
    the loss function a training loop with observation noise steps on."""
    loss_fn = loss_fn or partial(batch_loss, policy)
    return lambda batch: loss_fn(add_obs_noise(policy, batch, sigma, generator))
