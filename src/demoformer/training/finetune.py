"""Fine-tuning on K demonstrations of a new task, from a pre-trained run or from Xavier-uniform
initialisation (the random baseline), through ``FewShotPolicy``. The fine-tuned run carries its
K demonstrations, so it is all that evaluation needs.

``finetune`` reads the ``adapt`` section of the configuration tree, and the ``policy`` section
when no pre-trained run gives the architecture.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from demoformer.config import AdaptConfig, Config
from demoformer.config.base import without_defaults
from demoformer.data.store import DemoDataset
from demoformer.envs.catalog import resolve_tasks
from demoformer.errors import UserError
from demoformer.policies.checkpoint import MODEL_FILE
from demoformer.training.fewshot import DEMOS_FILE, FewShotPolicy

__all__ = ["DEMOS_FILE", "finetune"]

LATER_ADAPT_OPTIONS = ("obs_noise", "early_stop", "eval_every")
"""Fine-tuning fields added after runs existed: at their defaults they are left out of the
``config.json`` files, so reproductions started before them still resume."""


def without_default_adapt_options(adapt: dict) -> dict:
    """The resolved ``adapt`` section less the ``LATER_ADAPT_OPTIONS`` at their defaults."""
    return without_defaults(adapt, AdaptConfig(), LATER_ADAPT_OPTIONS)


def finetune(config: Config) -> Path:
    """Fine-tune on K demonstrations and write a self-contained run folder; returns its path."""
    cfg = config.adapt
    if cfg.init == "pretrained" and not cfg.run:
        raise UserError("--init pretrained needs --run (a pre-trained run folder)")
    if not cfg.task:
        raise UserError("--task is required")
    cfg = dataclasses.replace(cfg, task=resolve_tasks(cfg.task)[0])
    out = Path(cfg.out)
    if (out / MODEL_FILE).exists():
        raise UserError(f"{out}: already holds a fine-tuned model; choose another --out")
    demos = DemoDataset(cfg.data).demos(cfg.task, cfg.num_demos)
    torch.manual_seed(cfg.seed)
    if cfg.run:
        policy = FewShotPolicy.from_pretrained(cfg.run, cfg.device)
        if cfg.init == "random":
            method = policy.metadata.get("method")
            policy = FewShotPolicy.from_config(policy.module.config)
            policy.metadata["method"] = method
    else:
        policy = FewShotPolicy.from_config(config.policy)
    policy.to(cfg.device)
    policy.adapt(demos, cfg.steps, task=cfg.task, lr=cfg.lr, batch_size=cfg.batch_size,
                 grad_clip=cfg.grad_clip, seed=cfg.seed, obs_noise=cfg.obs_noise,
                 early_stop=cfg.early_stop, eval_every=cfg.eval_every)  # fmt: skip
    policy.metadata |= {"init": cfg.init, "pretrained_run": cfg.run or None}
    adapt = without_default_adapt_options(dataclasses.asdict(cfg))
    return policy.save(out, {"adapt": adapt}, source_data=str(cfg.data))
