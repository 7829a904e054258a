"""Fine-tuning on K demonstrations of a new task, from a pre-trained run or from Xavier-uniform
initialisation (the random baseline). The fine-tuned run carries its K demonstrations, so it is
all that evaluation needs."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from demoformer.dataset import DemoDataset, normalization_stats, write_task_file
from demoformer.errors import UserError
from demoformer.files import write_json
from demoformer.policies import build_policy
from demoformer.policies.checkpoint import MODEL_FILE, load_policy, save_policy
from demoformer.tasks import resolve_tasks
from demoformer.training.adapt import AdaptConfig, adapt
from demoformer.training.run import (
    CONFIG_FILE,
    RunLogger,
    resolve_device,
    sized_policy_config,
)

DEMOS_FILE = "demonstrations.hdf5"
INITS = ("pretrained", "random")


@dataclass
class FinetuneConfig:
    """Everything that defines a fine-tuning run (saved, resolved, as config.json)."""

    task: str = ""
    """The task to adapt to."""
    num_demos: int = 5
    """K: fine-tune on the first K demonstrations of the task."""
    data: str = "data"
    """Dataset folder holding the task's demonstrations."""
    out: str = "runs/finetune"
    """Run folder to write."""
    run: str = ""
    """Pre-trained run folder (for --init random: only its architecture is used, and optional)."""
    init: str = "pretrained"
    """pretrained: start from the run's weights; random: Xavier-uniform (the random baseline)."""
    arch: str = "transformer"
    """For --init random without --run: the architecture."""
    preset: str = "cpu"
    """For --init random without --run: the size preset."""
    d_model: int = 0
    """For --init random without --run: the width (0: the preset's)."""
    max_demo_tokens: int = -1
    """For --init random without --run: demonstration sub-sampling (-1: the preset's)."""
    steps: int = 200
    """Adam steps (0: no fine-tuning, the "without fine-tuning" baseline)."""
    lr: float = 3e-4
    """Adam learning rate."""
    batch_size: int = 16
    """Pairs per step (all pairs of K demonstrations: K (K - 1), or 1 when K = 1)."""
    grad_clip: float = 1.0
    """Maximum global gradient norm."""
    seed: int = 0
    """Seed of the random initialisation and of the batch order."""
    device: str = "auto"
    """cpu, cuda or auto."""

    def __post_init__(self) -> None:
        if self.init not in INITS:
            raise UserError(f"unknown --init {self.init!r}; choose from {', '.join(INITS)}")
        if self.init == "pretrained" and not self.run:
            raise UserError("--init pretrained needs --run (a pre-trained run folder)")
        if self.num_demos < 1:
            raise UserError(f"--num-demos must be at least 1, got {self.num_demos}")
        if self.steps < 0:
            raise UserError(f"--steps must be at least 0, got {self.steps}")
        self.task = resolve_tasks(self.task)[0] if self.task else ""
        if not self.task:
            raise UserError("--task is required")


def finetune(config: FinetuneConfig) -> Path:
    """Fine-tune on K demonstrations and write a self-contained run folder; returns its path."""
    out = Path(config.out)
    if (out / MODEL_FILE).exists():
        raise UserError(f"{out}: already holds a fine-tuned model; choose another --out")
    demos = DemoDataset(config.data).demos(config.task, config.num_demos)
    device = resolve_device(config.device)
    torch.manual_seed(config.seed)
    source: dict = {}
    if config.run:
        policy, source = load_policy(Path(config.run), device)
        if config.init == "random":
            policy = build_policy(policy.config)
    else:
        policy = build_policy(
            sized_policy_config(config.preset, config.arch, config.d_model, config.max_demo_tokens)
        )
    if config.init == "random":
        policy.set_normalization(*normalization_stats(demos))
    policy.to(device)
    adapt_config = AdaptConfig(config.steps, config.lr, config.batch_size, config.grad_clip)
    losses = adapt(policy, demos, adapt_config, np.random.default_rng(config.seed))
    out.mkdir(parents=True, exist_ok=True)
    logger = RunLogger(out)
    for i in range(0, len(losses), 10):
        logger.log({"step": i + 1, "loss": float(np.mean(losses[i : i + 10]))})
    logger.close()
    seeds = [d.seed for d in demos]
    write_task_file(out / DEMOS_FILE, config.task, demos, {"source_data": str(config.data)})
    write_json(
        out / CONFIG_FILE,
        asdict(config)
        | {"kind": "finetune", "demo_seeds": seeds, "policy": policy.config.to_dict()},
    )
    save_policy(
        out,
        policy,
        {
            "kind": "finetune",
            "task": config.task,
            "num_demos": len(demos),
            "demo_seeds": seeds,
            "init": config.init,
            "steps": config.steps,
            "pretrained_run": config.run or None,
            "pretrained_method": source.get("method"),
            "final_loss": losses[-1] if losses else None,
        },
    )
    return out
