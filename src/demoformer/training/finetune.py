"""Fine-tuning on K demonstrations of a new task, from a pre-trained run or from Xavier-uniform
initialisation (the random baseline). The fine-tuned run carries its K demonstrations, so it is
all that evaluation needs.

``finetune`` reads the ``adapt`` section of the configuration tree, and the ``policy`` section
when no pre-trained run gives the architecture.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from demoformer.config import Config
from demoformer.data.store import DemoDataset, normalization_stats, write_task_file
from demoformer.envs.catalog import resolve_tasks
from demoformer.errors import UserError
from demoformer.io.platform import resolve_device
from demoformer.io.runs import RunLogger, write_config
from demoformer.policies import build_policy
from demoformer.policies.checkpoint import MODEL_FILE, load_policy, save_policy
from demoformer.training.adapt import adapt

DEMOS_FILE = "demonstrations.hdf5"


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
    device = resolve_device(cfg.device)
    torch.manual_seed(cfg.seed)
    source: dict = {}
    if cfg.run:
        policy, source = load_policy(Path(cfg.run), device)
        if cfg.init == "random":
            policy = build_policy(policy.config)
    else:
        policy = build_policy(config.policy)
    if cfg.init == "random":
        policy.set_normalization(*normalization_stats(demos))
    policy.to(device)
    losses = adapt(policy, demos, np.random.default_rng(cfg.seed), steps=cfg.steps, lr=cfg.lr,
                   batch_size=cfg.batch_size, grad_clip=cfg.grad_clip)  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    logger = RunLogger(out)
    for i in range(0, len(losses), 10):
        logger.log({"step": i + 1, "loss": float(np.mean(losses[i : i + 10]))})
    logger.close()
    seeds = [d.seed for d in demos]
    write_task_file(out / DEMOS_FILE, cfg.task, demos, {"source_data": str(cfg.data)})
    resolved = dict(adapt=dataclasses.asdict(cfg), policy=policy.config.to_dict())
    write_config(out, resolved | {"kind": "finetune", "demo_seeds": seeds})
    save_policy(out, policy, {
        "kind": "finetune", "task": cfg.task, "num_demos": len(demos), "demo_seeds": seeds,
        "init": cfg.init, "steps": cfg.steps, "pretrained_run": cfg.run or None,
        "pretrained_method": source.get("method"),
        "final_loss": losses[-1] if losses else None,
    })  # fmt: skip
    return out
