"""Pre-training a demonstration-conditioned policy: multi-task behaviour cloning (all training
tasks mixed in each batch), Reptile, or plain training on given tasks; early stopping on the
validation tasks; resumable from the last checkpoint with the same result.

``train`` reads the ``pretrain`` section (with its ``reptile`` and ``validation`` parts) and the
``policy`` section of the configuration tree, and runs the steps of ``Pretraining`` in order:
load the tasks' demonstrations, build the policy and its optimiser, restore a saved state, then
alternate training steps with validation and checkpoints, and save the best weights.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from demoformer.config import Config, PolicyConfig, PretrainConfig
from demoformer.config.base import without_defaults
from demoformer.data.pairs import PackedDemos, PairSampler
from demoformer.data.store import DemoDataset, observation_stats
from demoformer.envs.catalog import get_setting, resolve_tasks
from demoformer.errors import UserError
from demoformer.io.lock import folder_lock
from demoformer.io.platform import resolve_device
from demoformer.io.runs import RunLogger, write_config
from demoformer.io.state import STATE_DIR, TrainingState, load_state, save_state
from demoformer.policies import build_policy
from demoformer.policies.checkpoint import MODEL_FILE, save_policy
from demoformer.training.adapt import make_adam, optimizer_step
from demoformer.training.augment import noise_generator, noisy_loss
from demoformer.training.early_stopping import EarlyStopping, ValidationData, validation_loss
from demoformer.training.loss import TrainingLoss
from demoformer.training.reptile import Reptile


@dataclass
class Tasks:
    """What a pre-training reads: its setting, the train tasks' demonstrations and the
    validation tasks' adaptation and held-out demonstrations."""

    setting: str
    train: list[str]
    validation: list[str]
    train_data: PackedDemos
    validation_data: ValidationData


def load_tasks(config: PretrainConfig) -> Tasks:
    """The demonstrations of the setting's train tasks (or ``config.tasks``; from
    ``config.train_data`` when set, e.g. noise-injected ones) and of its validation tasks (from
    ``config.data``); test tasks are never read."""
    setting = get_setting(config.setting)
    train_tasks = resolve_tasks(config.tasks) if config.tasks else list(setting.train)
    dataset = DemoDataset(config.data)
    train_dataset = DemoDataset(config.train_data) if config.train_data else dataset
    limit = config.demos_per_task or None
    train_data = PackedDemos.from_files({t: train_dataset.path(t) for t in train_tasks}, limit)
    val_tasks = (
        [] if config.method == "single" else [t for t in setting.validation if t not in train_tasks]
    )
    val = config.validation
    need = val.demos + val.heldout
    for task, demos in dataset.by_task(val_tasks).items():
        if len(demos) < need:
            raise UserError(f"{task}: validation needs {need} demonstrations, {len(demos)} found")
    validation = ValidationData.split({t: dataset.demos(t)[:need] for t in val_tasks}, val.demos)
    return Tasks(setting.name, train_tasks, val_tasks, train_data, validation)


SPEED_OPTIONS = ("precision", "compile", "length_buckets")
"""Fields that say how fast pre-training runs."""
LATER_OPTIONS = (*SPEED_OPTIONS, "train_data", "obs_noise")
"""Fields added after the first runs (the speed options, the train tasks' own dataset folder,
the observation noise); at their defaults they are left out of the ``config.json`` files, so
runs and reproductions started before they existed still resume."""


def without_default_later_options(pretrain: dict) -> dict:
    """The resolved ``pretrain`` section less the ``LATER_OPTIONS`` that are at their defaults."""
    return without_defaults(pretrain, PretrainConfig(), LATER_OPTIONS)


def meta_lr(config: PretrainConfig, step: int) -> float:
    """Reptile's beta at ``step``: annealed linearly from ``meta_lr`` to ``meta_lr_final``."""
    frac = min(step / config.steps, 1.0)
    reptile = config.reptile
    return reptile.meta_lr + frac * (reptile.meta_lr_final - reptile.meta_lr)


class Pretraining:
    """One pre-training run: the policy, its optimiser, the sampler, early stopping, the log."""

    def __init__(self, config: PretrainConfig, policy_config: PolicyConfig, tasks: Tasks):
        self.config, self.policy_config, self.tasks = config, policy_config, tasks
        self.out = Path(config.out)
        self.device = resolve_device(config.device)
        torch.manual_seed(config.seed)
        self.policy = build_policy(policy_config)
        self.policy.set_normalization(*observation_stats(tasks.train_data.flat_obs().numpy()))
        self.policy.to(self.device)
        self.scratch = build_policy(policy_config).to(self.device)
        self.rng = np.random.default_rng(config.seed)
        reptile = config.reptile
        lr = reptile.inner_lr if config.method == "reptile" else config.lr
        self.optimizer = make_adam(self.policy, lr)
        self.loss = TrainingLoss(self.policy, config.precision, config.compile,
                                 config.length_buckets)  # fmt: skip
        self.noise = None
        if config.obs_noise > 0:
            self.noise = noise_generator(self.device, config.seed)
            self.loss = noisy_loss(self.policy, config.obs_noise, self.noise, self.loss)
        self.reptile = None
        if config.method == "reptile":
            self.reptile = Reptile(self.policy, self.optimizer, reptile.inner_steps,
                                   reptile.inner_batch_size, reptile.meta_batch,
                                   reptile.keep_inner_optimizer, config.grad_clip,
                                   self.loss)  # fmt: skip
        self.stopper = EarlyStopping(config.patience)
        self.step, self.log_offset, self.resumed = 0, 0, False
        self.sampler = PairSampler(tasks.train_data.to(self.device), self.rng)
        self.logger: RunLogger | None = None

    def restore(self, saved: TrainingState) -> None:
        """Continue from a saved state: weights, Adam's moments, best weights, RNGs, counters."""
        self.policy.load_state_dict(saved.group("model"))
        saved.restore(optimizer=self.optimizer, rng=self.rng)
        if self.noise is not None:
            self.noise.set_state(saved.group("noise")["state"])
        best = {k: v.to(self.device) for k, v in saved.group("best").items()}
        self.stopper.load_json(saved.info["early_stopping"], best or None)
        self.step, self.log_offset = saved.info["step"], saved.info["metrics_offset"]
        self.resumed = True
        if self.reptile:
            self.reptile.sync_theta()

    def resolved_config(self) -> dict:
        """The run's ``config.json``: its sections, fully resolved, and the tasks it reads."""
        pretrain = without_default_later_options(dataclasses.asdict(self.config))
        del pretrain["resume"]
        tasks = dict(train_tasks=self.tasks.train, validation_tasks=self.tasks.validation)
        return dict(pretrain=pretrain, policy=self.policy_config.to_dict(), kind="pretrain") | tasks

    def open_run(self) -> None:
        """Write ``config.json`` (refusing other options on resume) and open the metrics log."""
        self.out.mkdir(parents=True, exist_ok=True)
        write_config(self.out, self.resolved_config(), resume=self.resumed)
        purge = self.step if self.resumed else None
        self.logger = RunLogger(self.out, self.log_offset, purge_step=purge)

    def train_step(self) -> list[float]:
        """One meta-epoch (Reptile: every task once, in a random order) or one Adam step."""
        if self.reptile:
            tasks = self.tasks.train
            order = [tasks[i] for i in self.rng.permutation(len(tasks))]
            return self.reptile.meta_epoch(
                self.sampler, order, meta_lr(self.config, self.step), self.device
            )
        batch = self.sampler.batch(self.config.batch_size).to(self.device)
        return [
            optimizer_step(self.policy, self.optimizer, batch, self.config.grad_clip, self.loss)
        ]

    def validate(self) -> None:
        """Fine-tune a copy on each validation task, keep the best weights by held-out L_bc.
        The validation fine-tuning takes no observation noise: it is the fixed yardstick of
        early stopping (its own steps and lr, not the ``adapt`` section, which pre-training does
        not read), so every validation measures the weights alone."""
        if not self.tasks.validation:
            return
        val = self.config.validation
        per_task = validation_loss(
            self.policy.state_dict(), self.scratch, self.tasks.validation_data,
            seed=self.config.seed + len(self.stopper.history), steps=val.steps, lr=val.lr,
            batch_size=self.config.batch_size, grad_clip=self.config.grad_clip,
        )  # fmt: skip
        total = sum(per_task.values())
        improved = self.stopper.update(self.step, total, self.policy.state_dict())
        self.logger.log(
            {"step": self.step, "val_loss": total, "val_per_task": per_task, "best": improved}
        )

    def checkpoint(self, finished: bool) -> None:
        """Save everything a resumed run needs."""
        groups = {"model": self.policy.state_dict()}
        if self.stopper.best_weights is not None:
            groups["best"] = self.stopper.best_weights
        if self.noise is not None:
            groups["noise"] = {"state": self.noise.get_state()}
        info = dict(step=self.step, finished=finished, early_stopping=self.stopper.to_json(),
                    metrics_offset=self.logger.offset)  # fmt: skip
        save_state(self.out, groups, info, optimizer=self.optimizer, rng=self.rng)

    def loop(self, progress_bar: bool) -> None:
        """Train up to ``steps``; validate and checkpoint every ``eval_every`` steps; stop early
        after ``patience`` validations without improvement."""
        config = self.config
        bar = tqdm(total=config.steps, initial=self.step, unit="step",
                   desc=f"train {config.method}", disable=not progress_bar)  # fmt: skip
        next_eval = (self.step // config.eval_every + 1) * config.eval_every
        self.policy.train()
        while self.step < config.steps and not self.stopper.should_stop:
            losses = self.train_step()
            self.step += len(losses)
            bar.update(len(losses))
            if self.reptile or self.step % 50 == 0:
                self.logger.log({"step": self.step, "loss": float(np.mean(losses))})
                bar.set_postfix(loss=f"{np.mean(losses):.4f}")
            if self.step >= next_eval or self.step >= config.steps:
                self.validate()
                self.policy.train()
                self.checkpoint(finished=False)
                next_eval = (self.step // config.eval_every + 1) * config.eval_every
        bar.close()

    def finish(self) -> None:
        """Keep the best weights, save the policy and a finished state, close the log."""
        stopper, tasks = self.stopper, self.tasks
        if stopper.best_weights is not None:
            self.policy.load_state_dict(stopper.best_weights)
        self.logger.log({"step": self.step, "event": "done", "best_step": stopper.best_step,
                         "best_val_loss": stopper.best_loss if tasks.validation else None,
                         "stopped_early": stopper.should_stop})  # fmt: skip
        meta = {
            "kind": "pretrain", "method": self.config.method, "setting": tasks.setting,
            "train_tasks": tasks.train, "validation_tasks": tasks.validation,
            "best_step": stopper.best_step, "steps": self.step,
            "data": str(Path(self.config.data).resolve()), "seed": self.config.seed,
        }  # fmt: skip
        if self.config.train_data:
            meta["train_data"] = str(Path(self.config.train_data).resolve())
        save_policy(self.out, self.policy, meta)
        self.checkpoint(finished=True)
        self.logger.close()


def saved_state(config: PretrainConfig) -> TrainingState | None:
    """The state to resume from (``--resume``); refuses to overwrite a trained or unfinished
    run without it."""
    out = Path(config.out)
    if (out / MODEL_FILE).exists() and not config.resume:
        raise UserError(f"{out}: already holds a trained model (use another --out, or --resume)")
    if not config.resume and (out / STATE_DIR).exists():
        raise UserError(f"{out}: holds an unfinished run; pass --resume to continue it")
    return load_state(out) if config.resume else None


def train(config: Config, progress_bar: bool = True) -> Path:
    """Run (or resume) pre-training with the ``pretrain`` and ``policy`` sections of
    ``config``; writes the run folder and returns its path. The folder is locked meanwhile: a
    second ``train`` into it waits for this one."""
    with folder_lock(config.pretrain.out, "train"):
        saved = saved_state(config.pretrain)
        if saved and saved.info.get("finished"):
            return Path(config.pretrain.out)
        run = Pretraining(config.pretrain, config.policy, load_tasks(config.pretrain))
        if saved:
            run.restore(saved)
        run.open_run()
        run.loop(progress_bar)
        run.finish()
    return run.out
