"""The paper's grid as units: one pre-training per (setting, method, architecture, seed), then one
fine-tune-and-evaluate cell per (arm, K, seed, test task). Each unit's configuration is the
reproduction's tree with only the unit's own coordinates set (method, architecture, seed, task,
K, folders), so a unit builds exactly what the stage commands build with the same options.

Every unit writes its own run folder and is skipped when that folder is finished, so a killed
reproduction resumes where it stopped.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import torch

from demoformer.backends import Unit
from demoformer.config import Config
from demoformer.config.args import override
from demoformer.config.grid import INITS
from demoformer.envs.catalog import Setting
from demoformer.evaluation.evaluate import RESULT_FILE, evaluate
from demoformer.evaluation.validation import success_validator
from demoformer.io.atomic import read_json
from demoformer.io.runs import refuse_other_options, trained_options
from demoformer.io.state import saved_info
from demoformer.policies.checkpoint import MODEL_FILE
from demoformer.reproduce.cells import Cell
from demoformer.reproduce.profiles import plan
from demoformer.reproduce.results import pretrain_dir
from demoformer.reproduce.work import cell_work, pretrain_work
from demoformer.training.finetune import finetune
from demoformer.training.pretrain import train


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


def cell_config(config: Config, data: str, out: str, cell: Cell) -> Config:
    """The configuration of one cell: fine-tuning (from its arm's pre-training) and evaluation.
    The seed is the cell's pre-training, fine-tuning and episodes seed, unless the cell has a
    fine-tuning seed of its own."""
    source = cell.pretrain_folder(out)
    steps = {"adapt.steps": 0} if cell.init == "multitask-noft" else {}
    seed = cell.seed if cell.finetune_seed is None else cell.finetune_seed
    return override(config, {
        "adapt.task": cell.task, "adapt.num_demos": cell.k, "adapt.data": data,
        "adapt.seed": seed, "adapt.out": str(cell.folder(out)), "adapt.run": str(source or ""),
        "adapt.init": "pretrained" if source else "random", "policy.arch": cell.arch,
        "eval.seed": cell.seed, **steps,
    })  # fmt: skip


def run_pretrain(config: Config, *unit) -> str:
    """One pre-training unit (resumed if it was interrupted, skipped if finished)."""
    torch.set_num_threads(1)
    unit_config = pretrain_config(config, *unit)
    success = success_validator(unit_config)
    return str(train(unit_config, progress_bar=False, validation_success=success))


def run_cell(config: Config, data: str, out: str, cell: Cell) -> dict:
    """One cell: fine-tune on K demonstrations of a test task, evaluate, return its result
    row."""
    torch.set_num_threads(1)
    unit = cell_config(config, data, out, cell)
    run = Path(unit.adapt.out)
    if not (run / RESULT_FILE).exists():
        if not (run / MODEL_FILE).exists():
            finetune(unit)
        evaluate(run, cell.task, unit.eval, out=run, device=unit.runtime.device)
    return cell_row(run, cell)


def cell_row(run: Path, cell: Cell) -> dict:
    """The result row of ``cell``, evaluated in its run folder ``run``."""
    return cell.row(read_json(run / RESULT_FILE))


def pretrain_unit(key: str, config: Config, data: str, out: str, p: Setting, method: str,
                  arch: str, seed: int) -> Unit:  # fmt: skip
    """The unit of one pre-training, weighted by its expected work (none once its model is
    saved); once it has finished (what ``train`` skips), done: its result is its folder, and no
    worker runs it."""
    run = pretrain_dir(Path(out), p.name, method, arch, seed)
    work = 0.0 if (run / MODEL_FILE).exists() else pretrain_work(config, arch, len(p.validation))
    info = saved_info(run)
    done = partial(str, run) if info and info.get("finished") else None
    if done:  # a finished run (perhaps linked from another study) must be this unit's
        refuse_other_options(run, trained_options(pretrain_config(config, data, out, p, method,
                                                                  arch, seed)))  # fmt: skip
    return Unit(key, run_pretrain, (config, data, out, p, method, arch, seed), work=work,
                done=done, kind=f"pretrain:{arch}")  # fmt: skip


def cell_unit(key: str, config: Config, data: str, out: str, cell: Cell, after: str | None) -> Unit:
    """The unit of one cell, after its pre-training, weighted by its expected work; once it
    has its result, done: its row is read here, and no worker runs it."""
    run = cell.folder(out)
    if (run / RESULT_FILE).exists():
        work, done = 0.0, partial(cell_row, run, cell)
    else:
        work, done = cell_work(config, fine_tuned=cell.init != "multitask-noft"), None
    return Unit(key, run_cell, (config, data, out, cell), after, work=work, done=done, kind="cell")


def grid(config: Config, data: str, out: str) -> list[Unit]:
    """Every pre-training unit and every cell of the reproduction, cells after their
    pre-training."""
    units: dict[str, Unit] = {}
    for p in plan(config):
        for seed in config.grid.seeds:
            for init, arch in config.grid.arm_list():
                method, after = INITS[init], None
                if method:
                    after = str(pretrain_dir(Path(""), p.name, method, arch, seed))
                    if after not in units:
                        units[after] = pretrain_unit(
                            after, config, data, out, p, method, arch, seed
                        )
                for k in config.grid.ks:
                    for task in p.test:
                        cell = Cell(p.name, init, arch, k, seed, task)
                        units[cell.key] = cell_unit(cell.key, config, data, out, cell, after)
    return list(units.values())
