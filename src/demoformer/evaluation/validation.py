"""Closed-loop success on the validation tasks, for early stopping of pre-training on success
(``pretrain.validation.criterion`` success): training cannot import evaluation, so its callers
(``demoformer train``, the reproduction's pre-training units) build this validator and hand it
to ``training.pretrain.train``.

Each fine-tuned copy runs ``validation.episodes`` episodes of the goal-observable environment
of its task, as one batch of the evaluation's rollout (``run_batches``, one process), on the
fixed variations ``envs.seeds.validation_seeds`` (the same at every validation; disjoint from
the demonstrations', the evaluations' and the experts'), each conditioned on one of the task's
validation demonstrations, rolled out as evaluation rolls out (``rollout_spec`` of the ``eval``
section: its step limit, its choice of conditioning demonstration, to the first success unless
``eval.full_return``).
"""

from __future__ import annotations

from functools import cache

import torch

from demoformer.config import Config
from demoformer.data.coverage import TOLERANCE, positions
from demoformer.data.store import Demo
from demoformer.envs.factory import make_env, reset_to_seed
from demoformer.envs.seeds import validation_seeds
from demoformer.errors import UserError
from demoformer.evaluation.rollout import RolloutSpec, rollout_spec
from demoformer.evaluation.workers import run_batches
from demoformer.training.early_stopping import SuccessFn

SCAN = 20
"""Validation variations scanned per episode wanted, for variations above the demonstrations."""


@cache
def seeds_above(task: str, episodes: int, axis: int, top: float) -> tuple[int, ...]:
    """The first ``episodes`` validation variations of ``task`` whose coordinate ``axis``
    (``data.coverage.positions``) lies above ``top``, among the first ``SCAN`` x episodes;
    cached, since every validation of a run asks the same (its split is fixed)."""
    env, chosen = make_env(task), []
    for seed in validation_seeds(SCAN * episodes):
        if positions(reset_to_seed(env, seed))[axis] > top + TOLERANCE:
            chosen.append(seed)
            if len(chosen) == episodes:
                break
    if not chosen:
        raise UserError(f"{task}: no validation variation lies above its demonstrations")
    return tuple(chosen)


def validation_success(
    policy: torch.nn.Module, task: str, demos: list[Demo], episodes: int, spec: RolloutSpec,
    above: tuple[int, float] | None = None,
) -> float:  # fmt: skip
    """Success rate of ``policy`` over the ``episodes`` validation variations of ``task`` (with
    ``above``, those above the demonstrations along one coordinate), conditioned on ``demos``,
    run as ``spec`` says. It draws nothing from torch's generator (the policy acts in eval
    mode), so training's random stream, and a resumed run, are as without it."""
    seeds = (
        validation_seeds(episodes) if above is None else list(seeds_above(task, episodes, *above))
    )
    records, _ = run_batches(policy, [seeds], task, demos, spec)
    return sum(r["success"] for r in records) / len(records)


def success_validator(config: Config) -> SuccessFn:
    """The ``SuccessFn`` of ``config.pretrain.validation`` (its episodes, rolled out as the
    ``eval`` section says), to pass to ``train`` as ``validation_success``."""
    val, spec = config.pretrain.validation, rollout_spec(config.eval)

    def success(policy: torch.nn.Module, task: str, demos: list[Demo], above=None) -> float:
        return validation_success(policy, task, demos, val.episodes, spec, above)

    return success
