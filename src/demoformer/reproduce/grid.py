"""The paper's grid as units: one pre-training per (setting, method, architecture, seed), then one
fine-tune-and-evaluate cell per (arm, K, seed, test task). Each unit's configuration is the
reproduction's tree with only the unit's own coordinates set (method, architecture, seed, task,
K, folders), so a unit builds exactly what the stage commands build with the same options.

Every unit writes its own run folder and is skipped when that folder is finished, so a killed
reproduction resumes where it stopped.
"""

from __future__ import annotations

from pathlib import Path

import torch

from demoformer.backends import Unit
from demoformer.config import Config
from demoformer.config.args import override
from demoformer.envs.catalog import Setting
from demoformer.evaluation.evaluate import RESULT_FILE, evaluate
from demoformer.evaluation.validation import success_validator
from demoformer.io.atomic import read_json
from demoformer.policies.checkpoint import MODEL_FILE
from demoformer.reproduce.profiles import plan
from demoformer.reproduce.results import cell_dir, pretrain_dir
from demoformer.training.finetune import finetune
from demoformer.training.pretrain import train

ARM_METHODS: dict[str, str | None] = {
    "random": None,
    "multitask": "multitask",
    "multitask-noft": "multitask",
    "reptile": "reptile",
}
"""The pre-training each arm's initialisation comes from (random init has none)."""


def dart_data(config: Config, out: str) -> str:
    """The folder of the pre-training train tasks' noise-injected demonstrations (DART) under the
    reproduction's ``out``; empty when ``collect.action_noise`` is 0 (clean demonstrations)."""
    noise = config.collect.action_noise
    return str(Path(out) / f"data-dart-{noise:g}") if noise > 0 else ""


def pretrain_config(
    config: Config, data: str, out: str, p: Setting, method: str, arch: str, seed: int
) -> Config:
    """The configuration of one pre-training unit on the (trimmed) setting ``p`` (its train
    tasks read from ``pretrain.train_data`` when set, else from the noise-injected
    demonstrations under ``out`` when ``collect.action_noise`` > 0)."""
    run = pretrain_dir(Path(out), p.name, method, arch, seed)
    train_data = config.pretrain.train_data or dart_data(config, out)
    return override(config, {
        "pretrain.method": method, "policy.arch": arch, "pretrain.data": data,
        "pretrain.setting": p.name, "pretrain.out": str(run), "pretrain.seed": seed,
        "pretrain.tasks": ",".join(p.train) if config.grid.train_tasks else "",
        "pretrain.resume": True, **({"pretrain.train_data": train_data} if train_data else {}),
    })  # fmt: skip


def cell_config(
    config: Config, data: str, out: str, setting: str, init: str, arch: str, k: int, seed: int,
    task: str, finetune_seed: int | None = None,
) -> Config:  # fmt: skip
    """The configuration of one cell: fine-tuning (from its arm's pre-training) and evaluation.
    The seed is the cell's pre-training, fine-tuning and episodes seed; a ``finetune_seed``
    (studies of where the variance is) replaces it for fine-tuning only, in a folder of its own."""
    method = ARM_METHODS[init]
    source = pretrain_dir(Path(out), setting, method, arch, seed) if method else ""
    steps = {"adapt.steps": 0} if init == "multitask-noft" else {}
    run = cell_dir(Path(out), setting, init, arch, k, seed, task)
    if finetune_seed is not None:
        run = run / f"finetune-seed{finetune_seed}"
    return override(config, {
        "adapt.task": task, "adapt.num_demos": k, "adapt.data": data,
        "adapt.seed": seed if finetune_seed is None else finetune_seed, "adapt.out": str(run),
        "adapt.run": str(source), "adapt.init": "pretrained" if method else "random",
        "policy.arch": arch, "eval.seed": seed, **steps,
    })  # fmt: skip


def run_pretrain(config: Config, *unit) -> str:
    """One pre-training unit (resumed if it was interrupted, skipped if finished)."""
    torch.set_num_threads(1)
    unit_config = pretrain_config(config, *unit)
    success = success_validator(unit_config)
    return str(train(unit_config, progress_bar=False, validation_success=success))


def run_cell(config: Config, *unit) -> dict:
    """One cell: fine-tune on K demonstrations of a test task, evaluate, return its result row
    (with its ``finetune_seed`` when the unit gives one)."""
    torch.set_num_threads(1)
    cell = cell_config(config, *unit)
    setting, init, arch, k, seed, task = unit[2:8]
    run = Path(cell.adapt.out)
    if not (run / RESULT_FILE).exists():
        if not (run / MODEL_FILE).exists():
            finetune(cell)
        evaluate(run, task, cell.eval, out=run)
    result = read_json(run / RESULT_FILE)
    low, high = result["success_ci95"]
    return dict(setting=setting, init=init, arch=arch, k=k, seed=seed, task=task,
                success_rate=result["success_rate"], ci_low=low, ci_high=high,
                mean_return=result["mean_return"], episodes=result["episodes"],
                **({"finetune_seed": unit[8]} if len(unit) > 8 else {}))  # fmt: skip


def grid(config: Config, data: str, out: str) -> list[Unit]:
    """Every pre-training unit and every cell of the reproduction, cells after their
    pre-training."""
    units: dict[str, Unit] = {}
    for p in plan(config):
        for seed in map(int, config.grid.values("seeds")):
            for init, arch in config.grid.arm_list():
                method, after = ARM_METHODS[init], None
                if method:
                    after = str(pretrain_dir(Path(""), p.name, method, arch, seed))
                    args = (config, data, out, p, method, arch, seed)
                    units.setdefault(after, Unit(after, run_pretrain, args))
                for k in map(int, config.grid.values("ks")):
                    for task in p.test:
                        key = str(cell_dir(Path(""), p.name, init, arch, k, seed, task))
                        args = (config, data, out, p.name, init, arch, k, seed, task)
                        units[key] = Unit(key, run_cell, args, after)
    return list(units.values())
