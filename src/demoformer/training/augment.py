"""Augmentation of training batches, drawn from one seeded generator that the training loop owns
(``pretrain.*`` and ``adapt.*``, each 0 = off): a common random translation of every position
of a pair (``translate``), Gaussian observation noise (``obs_noise``) and temporal dropout of the
conditioning demonstration (``demo_dropout``). Only training steps see them: held-out losses,
validation and evaluation run the policy in eval mode, where every augmentation is off, and the
validation fine-tuning of early stopping uses none."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial

import torch

from demoformer.data.pairs import PairBatch
from demoformer.policies.base import subsample_demo
from demoformer.policies.features import POSITION_SLOTS
from demoformer.training.loss import batch_loss


@dataclasses.dataclass(frozen=True)
class Augmentation:
    """The augmentation of a training loop: its section's ``translate``, ``obs_noise`` and
    ``demo_dropout`` (applied in that order; each draws nothing at 0)."""

    translate: float = 0.0
    obs_noise: float = 0.0
    demo_dropout: float = 0.0

    @classmethod
    def of(cls, section) -> Augmentation:
        """The augmentation a ``pretrain`` section or a fine-tuning spec asks for."""
        return cls(**{f.name: getattr(section, f.name) for f in dataclasses.fields(cls)})

    def __bool__(self) -> bool:
        return any(dataclasses.astuple(self))


AUGMENTATIONS = tuple(f.name for f in dataclasses.fields(Augmentation))
"""The fields of a training section that augment its batches (all off in validation)."""


def noise_generator(device: torch.device | str, seed: int) -> torch.Generator:
    """The augmentation's own torch generator on ``device``, seeded with ``seed``: it draws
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


def translate(
    policy: torch.nn.Module, batch: PairBatch, half_width: float, generator: torch.Generator
) -> PairBatch:
    """``batch`` with every present position slot (hand, objects and goal, both frames) of the
    real steps of each pair moved by one shift drawn uniformly from [-half_width, half_width]^3
    metres per pair, the same for its conditioning demonstration and its imitated episode: the
    differences of positions and the actions (hand displacements) stay as they were. A slot whose
    three coordinates are all 0 is absent (the second object of a one-object task) and stays 0,
    as the relative inputs read it. The very batch, nothing drawn, at 0 or in eval mode."""
    if half_width == 0 or not policy.training:
        return batch
    obs = batch.obs
    shift = torch.rand((len(batch), 1, 3), generator=generator, device=obs.device, dtype=obs.dtype)
    shift = (2 * shift - 1) * half_width

    def moved(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        x, real = x.clone(), mask.unsqueeze(-1).to(x.dtype)
        for s in POSITION_SLOTS:
            present = (x[..., s] != 0).any(-1, keepdim=True).to(x.dtype)
            x[..., s] += shift * present * real
        return x

    return dataclasses.replace(
        batch, obs=moved(batch.obs, batch.mask), demo_obs=moved(batch.demo_obs, batch.demo_mask)
    )


def drop_demo_steps(
    policy: torch.nn.Module, batch: PairBatch, p: float, generator: torch.Generator
) -> PairBatch:
    """``batch`` with its demonstrations sub-sampled to the policy's token budget (as the policy
    itself would) and each kept step then dropped from the key padding mask with probability
    ``p``, at least one step of each kept: the encoder's attention, and the decoder's, skip the
    dropped steps (an LSTM encoder still reads them in its recurrence). The very batch, nothing
    drawn, at 0 or in eval mode."""
    if p == 0 or not policy.training:
        return batch
    obs, actions, mask = subsample_demo(batch.demo_obs, batch.demo_actions, batch.demo_mask,
                                        policy.config.max_demo_tokens)  # fmt: skip
    u = torch.rand(mask.shape, generator=generator, device=mask.device)
    keep = mask & (u >= p)
    lone = torch.where(mask, u, -1.0).argmax(1)
    keep[torch.arange(len(keep), device=keep.device), lone] |= ~keep.any(1)
    return dataclasses.replace(batch, demo_obs=obs, demo_actions=actions, demo_mask=keep)


def augment(
    policy: torch.nn.Module, batch: PairBatch, augmentation: Augmentation,
    generator: torch.Generator,
) -> PairBatch:  # fmt: skip
    """``batch`` translated, made noisy and with demonstration steps dropped, as
    ``augmentation`` asks (the very batch when it asks for nothing or in eval mode)."""
    batch = translate(policy, batch, augmentation.translate, generator)
    batch = add_obs_noise(policy, batch, augmentation.obs_noise, generator)
    return drop_demo_steps(policy, batch, augmentation.demo_dropout, generator)


def augmented_loss(
    policy: torch.nn.Module,
    augmentation: Augmentation,
    generator: torch.Generator,
    loss_fn: Callable[[PairBatch], torch.Tensor] | None = None,
) -> Callable[[PairBatch], torch.Tensor]:
    """``loss_fn`` (default ``batch_loss`` of ``policy``) computed on ``augment``-ed batches:
    the loss function a training loop with augmentation steps on."""
    loss_fn = loss_fn or partial(batch_loss, policy)
    return lambda batch: loss_fn(augment(policy, batch, augmentation, generator))
