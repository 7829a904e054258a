"""Pre-training a demonstration-conditioned policy: multi-task behaviour cloning (all training
tasks mixed in each batch), Reptile, or plain training on given tasks; early stopping on the
validation tasks; resumable from the last checkpoint with the same result.

``train`` reads the ``pretrain`` section (with its ``reptile`` and ``validation`` parts), the
``policy`` section, and the test-time specs validation shares (``adapt``; ``eval``'s rollout
fields when validating by success) of the configuration tree, and runs the steps of
``Pretraining`` in order: load the tasks' demonstrations, build the policy and its optimiser,
restore a saved state, then alternate training steps with validation and checkpoints, and save
the best weights. Early stopping on closed-loop success (``validation.criterion`` success) needs
a ``SuccessFn`` from the caller (``demoformer.evaluation.validation.success_validator``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from demoformer.config import Config, FinetuneSpec, PolicyConfig, PretrainConfig
from demoformer.config.args import as_dict
from demoformer.data.pairs import PairSampler
from demoformer.data.store import observation_stats
from demoformer.errors import UserError
from demoformer.io.lock import folder_lock
from demoformer.io.platform import resolve_device
from demoformer.io.runs import RunLogger, refuse_other_options, trained_options, write_config
from demoformer.io.state import STATE_DIR, TrainingState, load_state, save_state
from demoformer.policies import build_policy
from demoformer.policies.checkpoint import MODEL_FILE, save_policy
from demoformer.training.adapt import make_optimizer, optimizer_step
from demoformer.training.augment import (
    AUGMENTATIONS,
    Augmentation,
    augmented_loss,
    noise_generator,
)
from demoformer.training.early_stopping import (
    EarlyStopping,
    SuccessFn,
    validation_measures,
)
from demoformer.training.loss import TrainingLoss
from demoformer.training.methods import finetune_method
from demoformer.training.reptile import Reptile
from demoformer.training.tasks import Tasks, load_tasks


def validation_spec(config: Config) -> FinetuneSpec:
    """How pre-training's validation fine-tunes each validation task: test time's spec (the
    ``adapt`` section) for the validation's own number of steps, without augmentation (a fixed
    yardstick that measures the weights alone)."""
    adapt = {f.name: getattr(config.adapt, f.name) for f in dataclasses.fields(FinetuneSpec)}
    off = dict.fromkeys(AUGMENTATIONS, 0.0)
    return FinetuneSpec(**adapt | off | dict(steps=config.pretrain.validation.steps))


def validation_adapt(spec: FinetuneSpec) -> dict[str, Any]:
    """The ``adapt`` fields a pre-training's validation fine-tunes by, as its run records them
    (its steps are the validation's own; augmentation is off)."""
    return {k: v for k, v in as_dict(spec).items() if k not in ("steps", *AUGMENTATIONS)}


def validation_rollout(config: Config) -> dict[str, Any] | None:
    """The ``eval`` fields a pre-training's validation rolls out by (criterion success), as its
    run records them; None when validation runs no episodes."""
    by_success = config.pretrain.validation.criterion == "success"
    return config.eval.rollout_options() if by_success else None


def meta_lr(config: PretrainConfig, step: int) -> float:
    """Reptile's beta at ``step``: annealed linearly from ``meta_lr`` to ``meta_lr_final``."""
    frac = min(step / config.steps, 1.0)
    reptile = config.reptile
    return reptile.meta_lr + frac * (reptile.meta_lr_final - reptile.meta_lr)


class Pretraining:
    """One pre-training run: the policy, its optimiser, the sampler, early stopping, the log."""

    def __init__(
        self,
        config: PretrainConfig,
        policy_config: PolicyConfig,
        tasks: Tasks,
        spec: FinetuneSpec,
        validation_success: SuccessFn | None = None,
        device: str = "cpu",
        rollout: dict[str, Any] | None = None,
    ):
        self.config, self.policy_config, self.tasks = config, policy_config, tasks
        self.spec, self.rollout = spec, rollout
        self.device_name = device
        by_success = config.validation.criterion == "success"
        self.validation_success = validation_success if by_success else None
        self.out = Path(config.out)
        self.device = resolve_device(device)
        torch.manual_seed(config.seed)
        self.policy = build_policy(policy_config)
        self.policy.set_normalization(*observation_stats(tasks.train_data.flat_obs().numpy()))
        self.policy.to(self.device)
        self.scratch = build_policy(policy_config).to(self.device)
        self.rng = np.random.default_rng(config.seed)
        reptile = config.reptile
        lr = reptile.inner_lr if config.method == "reptile" else config.lr
        kind = reptile.inner_optimizer if config.method == "reptile" else "adam"
        self.optimizer = make_optimizer(self.policy, lr, kind)
        self.loss = TrainingLoss(self.policy, config.precision, config.compile,
                                 config.length_buckets)  # fmt: skip
        self.noise = None
        augmentation = Augmentation.of(config)
        if augmentation:
            self.noise = noise_generator(self.device, config.seed)
            self.loss = augmented_loss(self.policy, augmentation, self.noise, self.loss)
        self.reptile = None
        if config.method == "reptile":
            self.reptile = Reptile(self.policy, self.optimizer, reptile.inner_steps,
                                   reptile.inner_batch_size, reptile.meta_batch,
                                   reptile.keep_inner_optimizer, config.grad_clip,
                                   self.loss)  # fmt: skip
        self.stopper = EarlyStopping(config.patience, config.validation.criterion)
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
        pretrain = as_dict(self.config)
        del pretrain["resume"]
        tasks = dict(train_tasks=self.tasks.train, validation_tasks=self.tasks.validation)
        sections = dict(pretrain=pretrain, policy=self.policy_config.to_dict(),
                        adapt=validation_adapt(self.spec),
                        runtime={"device": self.device_name})  # fmt: skip
        if self.rollout is not None:
            sections["eval"] = self.rollout
        return sections | dict(kind="pretrain") | tasks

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
        """Fine-tune a copy on each validation task, keep the best weights by held-out L_bc
        (or by the copies' mean success in simulation, ties broken by the L_bc).
        The fine-tuning is ``self.spec`` (``validation_spec``)."""
        if not self.tasks.validation:
            return
        per_task, successes = validation_measures(
            self.policy.state_dict(), self.scratch, self.tasks.validation_data,
            self.config.seed + len(self.stopper.history), self.spec, self.validation_success,
        )  # fmt: skip
        total = sum(per_task.values())
        success = sum(successes.values()) / len(successes) if successes else None
        improved = self.stopper.update(self.step, total, self.policy.state_dict(), success)
        record = {"step": self.step, "val_loss": total, "val_per_task": per_task}
        if successes:
            record |= {"val_success": success, "val_success_per_task": successes}
        self.logger.log(record | {"best": improved})

    def best_success_record(self) -> dict:
        """``best_val_success`` for the done record of a run early-stopped on success."""
        if self.validation_success is None:
            return {}
        return {"best_val_success": self.stopper.best_success if self.tasks.validation else None}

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
                         **self.best_success_record(),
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


def train(
    config: Config, progress_bar: bool = True, validation_success: SuccessFn | None = None
) -> Path:
    """Run (or resume) pre-training with the ``pretrain`` and ``policy`` sections of
    ``config``; writes the run folder and returns its path. The folder is locked meanwhile: a
    second ``train`` into it waits for this one. ``validation_success`` rolls out the validation
    tasks' fine-tuned copies (``evaluation.validation.success_validator``); only the success
    criterion calls it, and it requires one."""
    if config.pretrain.validation.criterion == "success" and validation_success is None:
        raise UserError(
            "--val-criterion success needs a success validator: pass train(..., "
            "validation_success=evaluation.validation.success_validator(config))"
        )
    finetune_method(config.adapt.method)  # an unknown method fails now, not at validation
    with folder_lock(config.pretrain.out, "train"):
        saved = saved_state(config.pretrain)
        if saved and saved.info.get("finished"):
            refuse_other_options(config.pretrain.out, trained_options(config))
            return Path(config.pretrain.out)
        tasks = load_tasks(config.pretrain)
        run = Pretraining(config.pretrain, config.policy, tasks, validation_spec(config),
                          validation_success, config.runtime.device,
                          validation_rollout(config))  # fmt: skip
        if saved:
            run.restore(saved)
        run.open_run()
        run.loop(progress_bar)
        run.finish()
    return run.out
