"""The expected work of each unit of a reproduction, in seconds of one CPU core: the progress
bar's prior, before any unit of a kind has finished. The constants are this project's measured
costs of the quick profile's sizes on a CPU core; the bar then scales each kind's expectation by
what its finished units took (``backends.WorkMeter``), so only the first minutes rest on them."""

from __future__ import annotations

from demoformer.config import Config

PRETRAIN_STEP_S = 0.105
"""One pre-training step of the quick transformer (d_model 64, 16 pairs a batch)."""
FINETUNE_STEP_S = 0.025
"""One fine-tuning step (16 pairs of one task's short demonstrations)."""
EPISODE_STEP_S = 0.0015
"""One step of one batched evaluation episode: the simulator and the policy's share."""
EARLY_END = 0.7
"""The mean fraction of the step limit an episode runs when it ends at its first success."""
ARCH_SCALE = {"transformer": 1.0, "lstm": 0.5, "mlp": 0.2}
"""Cost of a training step of each architecture relative to the transformer's."""


def episodes_work(episodes: int, max_steps: int, full: bool = False) -> float:
    """Seconds of ``episodes`` episodes of at most ``max_steps`` steps."""
    return episodes * max_steps * EPISODE_STEP_S * (1.0 if full else EARLY_END)


def pretrain_work(config: Config, arch: str, validation_tasks: int) -> float:
    """Seconds of one pre-training unit: its steps, and its validations (fine-tuning, and the
    episodes of the success criterion, rolled out as evaluation's are)."""
    pretrain, val = config.pretrain, config.pretrain.validation
    scale = ARCH_SCALE.get(arch, 1.0) * pretrain.batch_size / 16
    if arch == "transformer":
        scale *= config.policy.d_model / 64
    validations = pretrain.steps / pretrain.eval_every
    per_task = val.steps * FINETUNE_STEP_S
    if val.criterion == "success":
        per_task += episodes_work(val.episodes, config.eval.max_steps)
    return pretrain.steps * PRETRAIN_STEP_S * scale + validations * validation_tasks * per_task


def cell_work(config: Config, fine_tuned: bool = True) -> float:
    """Seconds of one cell: its fine-tuning (none without) and its evaluation episodes."""
    finetune = config.adapt.steps * FINETUNE_STEP_S if fine_tuned else 0.0
    run = config.eval
    return finetune + episodes_work(run.episodes, run.max_steps, run.full_return)
