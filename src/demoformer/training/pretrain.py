"""Pre-training a demonstration-conditioned policy: multi-task behaviour cloning (all training
tasks mixed in each batch), Reptile, or plain training on given tasks; early stopping on the
validation tasks; resumable from the last checkpoint with the same result."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from demoformer.dataset import DemoDataset, PairSampler, normalization_stats
from demoformer.errors import UserError
from demoformer.files import read_json, write_json
from demoformer.policies import build_policy
from demoformer.policies.checkpoint import MODEL_FILE, save_policy
from demoformer.tasks import get_setting, resolve_tasks
from demoformer.training.adapt import AdaptConfig, make_adam, optimizer_step
from demoformer.training.early_stopping import EarlyStopping, ValidationData, validation_loss
from demoformer.training.reptile import Reptile
from demoformer.training.run import (
    CONFIG_FILE,
    RunLogger,
    resolve_device,
    sized_policy_config,
)
from demoformer.training.state import (
    load_state,
    optimizer_from_tensors,
    optimizer_to_tensors,
    restore_rng,
    rng_state,
    save_state,
)

METHODS = ("reptile", "multitask", "single")


@dataclass
class TrainConfig:
    """Everything that defines a pre-training run (saved, resolved, as config.json)."""

    method: str = "reptile"
    """reptile | multitask (all tasks mixed in each batch) | single (only the --tasks given)."""
    arch: str = "transformer"
    """Policy architecture: transformer or lstm (the one-shot-imitation baseline)."""
    data: str = "data"
    """Dataset folder (made by `demoformer collect`)."""
    setting: str = "within-push"
    """Transfer setting: its train tasks are trained on, its validation tasks early-stop."""
    out: str = "runs/pretrain"
    """Run folder to write."""
    tasks: str = ""
    """Task spec replacing the setting's train list (required for --method single)."""
    steps: int = 2000
    """Optimizer steps in all (Reptile: inner Adam steps summed over tasks)."""
    batch_size: int = 16
    """Pairs per batch (multitask, single)."""
    lr: float = 3e-4
    """Adam learning rate (multitask, single)."""
    grad_clip: float = 1.0
    """Maximum global gradient norm."""
    seed: int = 0
    """Seed of initialisation and of pair sampling."""
    device: str = "auto"
    """cpu, cuda or auto."""
    preset: str = "cpu"
    """Policy size preset: cpu, gpu or paper."""
    d_model: int = 0
    """Override the preset's width (0: keep it); LSTM hidden size follows it."""
    max_demo_tokens: int = -1
    """Override the preset's demonstration sub-sampling (-1: keep it; 0: whole demonstration)."""
    demos_per_task: int = 0
    """Use the first N demonstrations of each training task (0: all)."""
    inner_steps: int = 5
    """Reptile: inner Adam steps per task, k."""
    inner_lr: float = 1e-3
    """Reptile: inner Adam learning rate."""
    inner_batch_size: int = 16
    """Reptile: pairs per inner batch."""
    meta_lr: float = 1.0
    """Reptile: meta learning rate beta at the start."""
    meta_lr_final: float = 0.1
    """Reptile: beta at the end, annealed linearly (set equal to --meta-lr for a constant)."""
    meta_batch: int = 1
    """Reptile: tasks whose W - theta are averaged per meta-update (1: the paper's serial form)."""
    keep_inner_optimizer: bool = False
    """Reptile: carry Adam's moments from one task to the next (default: fresh per task)."""
    eval_every: int = 500
    """Validate (and checkpoint) every N optimizer steps (Reptile: at the next meta-epoch end)."""
    patience: int = 4
    """Stop after N validations without improvement (0: never stop early)."""
    val_demos: int = 5
    """Validation: demonstrations each validation task is fine-tuned on."""
    val_heldout: int = 5
    """Validation: held-out demonstrations each validation task is measured on."""
    val_steps: int = 50
    """Validation: fine-tuning Adam steps per validation task."""
    val_lr: float = 3e-4
    """Validation: fine-tuning learning rate."""
    resume: bool = False
    """Continue a run killed midway (same result as an uninterrupted run on the CPU)."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise UserError(f"unknown method {self.method!r}; choose from {', '.join(METHODS)}")
        for name in (
            "steps",
            "batch_size",
            "inner_steps",
            "inner_batch_size",
            "meta_batch",
            "eval_every",
            "val_demos",
            "val_heldout",
        ):
            if getattr(self, name) < 1:
                raise UserError(f"--{name.replace('_', '-')} must be at least 1")
        if self.method == "single" and not self.tasks:
            raise UserError("--method single needs --tasks")

    def policy_config(self):
        """The policy configuration: the preset with this run's overrides."""
        return sized_policy_config(self.preset, self.arch, self.d_model, self.max_demo_tokens)

    def adapt_config(self) -> AdaptConfig:
        """How validation tasks are fine-tuned (the test-time procedure)."""
        return AdaptConfig(
            steps=self.val_steps,
            lr=self.val_lr,
            batch_size=self.batch_size,
            grad_clip=self.grad_clip,
        )


def _meta_lr(config: TrainConfig, step: int) -> float:
    frac = min(step / config.steps, 1.0)
    return config.meta_lr + frac * (config.meta_lr_final - config.meta_lr)


def train(config: TrainConfig, progress_bar: bool = True) -> Path:
    """Run (or resume) pre-training; writes the run folder and returns its path."""
    out = Path(config.out)
    if (out / MODEL_FILE).exists() and not config.resume:
        raise UserError(f"{out}: already holds a trained model (use another --out, or --resume)")
    saved = load_state(out) if config.resume else None
    if saved and saved[1].get("finished"):
        return out
    if not config.resume and (out / "training_state").exists():
        raise UserError(f"{out}: holds an unfinished run; pass --resume to continue it")

    setting = get_setting(config.setting)
    train_tasks = resolve_tasks(config.tasks) if config.tasks else list(setting.train)
    dataset = DemoDataset(config.data)
    train_demos = {
        t: d[: config.demos_per_task or None] for t, d in dataset.by_task(train_tasks).items()
    }
    val_tasks = (
        [] if config.method == "single" else [t for t in setting.validation if t not in train_tasks]
    )
    need = config.val_demos + config.val_heldout
    for task, demos in dataset.by_task(val_tasks).items():
        if len(demos) < need:
            raise UserError(f"{task}: validation needs {need} demonstrations, {len(demos)} found")
    validation = ValidationData.split(
        {t: dataset.demos(t)[:need] for t in val_tasks}, config.val_demos
    )

    device = resolve_device(config.device)
    torch.manual_seed(config.seed)
    policy_config = config.policy_config()
    policy = build_policy(policy_config)
    policy.set_normalization(*normalization_stats(d for ds in train_demos.values() for d in ds))
    policy.to(device)
    scratch = build_policy(policy_config).to(device)
    rng = np.random.default_rng(config.seed)
    optimizer = make_adam(policy, config.inner_lr if config.method == "reptile" else config.lr)
    reptile = (
        Reptile(
            policy,
            optimizer,
            config.inner_steps,
            config.inner_batch_size,
            config.meta_batch,
            config.keep_inner_optimizer,
            config.grad_clip,
        )
        if config.method == "reptile"
        else None
    )
    stopper = EarlyStopping(config.patience)
    step, offset = 0, 0
    if saved:
        tensors, info = saved
        policy.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
        optimizer_from_tensors(optimizer, tensors, info["optimizer"])
        best = {k[5:]: v.to(device) for k, v in tensors.items() if k.startswith("best.")}
        stopper.load_json(info["early_stopping"], best or None)
        restore_rng(rng, info["rng"])
        step, offset = info["step"], info["metrics_offset"]
        if reptile:
            reptile.sync_theta()
    out.mkdir(parents=True, exist_ok=True)
    resolved = {k: v for k, v in asdict(config).items() if k != "resume"} | {
        "train_tasks": train_tasks,
        "validation_tasks": val_tasks,
        "policy": policy_config.to_dict(),
        "kind": "pretrain",
    }
    if saved and read_json(out / CONFIG_FILE) != json.loads(json.dumps(resolved)):
        raise UserError(f"{out}: was started with other options; resume it with the same ones")
    write_json(out / CONFIG_FILE, resolved)
    logger = RunLogger(out, offset, purge_step=step if saved else None)
    sampler = PairSampler(train_demos, rng)

    def checkpoint(finished: bool) -> None:
        opt_tensors, opt_info = optimizer_to_tensors(optimizer)
        tensors = {f"model.{k}": v for k, v in policy.state_dict().items()} | opt_tensors
        if stopper.best_weights is not None:
            tensors |= {f"best.{k}": v for k, v in stopper.best_weights.items()}
        info = dict(
            step=step,
            finished=finished,
            optimizer=opt_info,
            rng=rng_state(rng),
            early_stopping=stopper.to_json(),
            metrics_offset=logger.offset,
        )
        save_state(out, tensors, info)

    def validate() -> None:
        if not val_tasks:
            return
        per_task = validation_loss(
            policy.state_dict(),
            scratch,
            validation,
            config.adapt_config(),
            seed=config.seed + len(stopper.history),
        )
        total = sum(per_task.values())
        improved = stopper.update(step, total, policy.state_dict())
        logger.log({"step": step, "val_loss": total, "val_per_task": per_task, "best": improved})

    bar = tqdm(
        total=config.steps,
        initial=step,
        unit="step",
        desc=f"train {config.method}",
        disable=not progress_bar,
    )
    next_eval = (step // config.eval_every + 1) * config.eval_every
    policy.train()
    while step < config.steps and not stopper.should_stop:
        if reptile:
            order = [train_tasks[i] for i in rng.permutation(len(train_tasks))]
            losses = reptile.meta_epoch(sampler, order, _meta_lr(config, step), device)
        else:
            losses = [
                optimizer_step(
                    policy, optimizer, sampler.batch(config.batch_size).to(device), config.grad_clip
                )
            ]
        step += len(losses)
        bar.update(len(losses))
        if reptile or step % 50 == 0:
            logger.log({"step": step, "loss": float(np.mean(losses))})
            bar.set_postfix(loss=f"{np.mean(losses):.4f}")
        if step >= next_eval or step >= config.steps:
            validate()
            policy.train()
            checkpoint(finished=False)
            next_eval = (step // config.eval_every + 1) * config.eval_every
    bar.close()
    if stopper.best_weights is not None:
        policy.load_state_dict(stopper.best_weights)
    logger.log(
        {
            "step": step,
            "event": "done",
            "best_step": stopper.best_step,
            "best_val_loss": stopper.best_loss if val_tasks else None,
            "stopped_early": stopper.should_stop,
        }
    )
    save_policy(
        out,
        policy,
        {
            "kind": "pretrain",
            "method": config.method,
            "setting": setting.name,
            "train_tasks": train_tasks,
            "validation_tasks": val_tasks,
            "best_step": stopper.best_step,
            "steps": step,
            "data": str(Path(config.data).resolve()),
            "seed": config.seed,
        },
    )
    checkpoint(finished=True)
    logger.close()
    return out
