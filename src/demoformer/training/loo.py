"""Early stopping of fine-tuning on the K demonstrations themselves (``adapt.early_stop=loo``):
each of the first ``MAX_FOLDS`` demonstrations in turn is held out, a copy of the policy is
fine-tuned on the others (with the same options as the final fine-tuning) and its L_bc on the
held-out one, conditioned on each of the others, is measured every ``eval_every`` steps; the
step count of lowest mean held-out loss over the folds is the one to fine-tune all K for. A
policy without pre-trained statistics (``--init random``) takes its observation normalisation
from the K demonstrations; each fold then takes it from its own training demonstrations, so
that the held-out one leaks into nothing."""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence

import numpy as np
import torch

from demoformer.config import AdaptConfig, FinetuneSpec
from demoformer.data.store import Demo, normalization_stats
from demoformer.errors import UserError
from demoformer.training.adapt import adapt, heldout_pairs, pairs_loss

MAX_FOLDS = 5
"""Held-out demonstrations tried at most (the first ones): each fold costs one fine-tuning, so
large K costs at most five times the fine-tuning."""


def eval_points(steps: int, eval_every: int) -> list[int]:
    """The step counts measured: 0, eval_every, 2 eval_every, ... and ``steps`` itself."""
    return sorted({*range(0, steps + 1, eval_every), steps})


def fold_curve(
    scratch: torch.nn.Module, policy: torch.nn.Module, demos: Sequence[Demo], j: int, seed: int,
    points: list[int], spec: FinetuneSpec, renormalize: bool = False,
) -> list[float]:  # fmt: skip
    """Held-out L_bc at each of ``points`` of a copy of ``policy`` (in ``scratch``) fine-tuned
    as ``spec`` says on ``demos`` less the j-th, measured on the j-th imitated, conditioned on
    each of the others (``renormalize``: the copy's normalisation statistics are the others')."""
    scratch.load_state_dict(policy.state_dict())
    others = [d for i, d in enumerate(demos) if i != j]
    if renormalize:
        scratch.set_normalization(*normalization_stats(others))
    pairs = heldout_pairs(others, [demos[j]], spec.condition)
    losses = {0: pairs_loss(scratch, pairs)}

    def measure(step: int) -> None:
        if step in points:
            losses[step] = pairs_loss(scratch, pairs)

    spec = dataclasses.replace(spec, steps=points[-1])
    adapt(scratch, others, np.random.default_rng([seed, j]), spec, on_step=measure)
    return [losses[p] for p in points]


def loo_steps(
    policy: torch.nn.Module, demos: Sequence[Demo], config: AdaptConfig, renormalize: bool = False
) -> tuple[int, list[dict]]:
    """The fine-tuning step count (of ``eval_points`` up to ``config.steps``) of lowest held-out
    L_bc averaged over the leave-one-out folds, and that curve as ``[{"step", "loss"}]``. Needs
    K >= 2; ``policy`` and torch's global generator are left as they were, so fine-tuning after
    it is unchanged. ``renormalize``: ``policy``'s statistics came from ``demos``, so each fold
    recomputes them."""
    if len(demos) < 2:
        raise UserError("leave-one-out early stopping needs at least 2 demonstrations")
    points, seed = eval_points(config.steps, config.eval_every), config.seed
    scratch = copy.deepcopy(policy)
    device = next(policy.parameters()).device
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        curves = [
            fold_curve(scratch, policy, demos, j, seed, points, config, renormalize)
            for j in range(min(len(demos), MAX_FOLDS))
        ]
    mean = np.mean(curves, axis=0)
    curve = [{"step": p, "loss": float(m)} for p, m in zip(points, mean, strict=True)]
    return points[int(np.argmin(mean))], curve


def choose_steps(
    policy: torch.nn.Module, demos: Sequence[Demo], config: AdaptConfig, renormalize: bool = False
) -> tuple[int, dict | None]:
    """The step count to fine-tune on all of ``demos`` for under ``config.early_stop`` (none:
    ``config.steps``; loo: ``loo_steps``, or ``config.steps`` when K = 1), and what to record of
    the choice (None for none)."""
    steps, early_stop = config.steps, config.early_stop
    if early_stop == "none":
        return steps, None
    record = dict(method=early_stop, max_steps=steps, eval_every=config.eval_every)
    if len(demos) < 2:
        note = "K = 1: no demonstration to hold out; fine-tuned for the fixed steps"
        return steps, record | {"steps": steps, "note": note}
    best, curve = loo_steps(policy, demos, config, renormalize)
    folds = min(len(demos), MAX_FOLDS)
    return best, record | {"steps": best, "folds": folds, "curve": curve}
