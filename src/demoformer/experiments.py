"""The paper's grid in one command: settings x initialisations x architectures x K x seeds x
test tasks. Collects the demonstrations, pre-trains once per (setting, method, architecture,
seed), fine-tunes and evaluates every cell, and writes ``results.csv`` and the report.

Every unit writes its own run folder and is skipped when that folder is finished, so a killed
reproduction resumes where it stopped. Units run in parallel on the local cores or on Ray.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
import shlex
import sys
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from demoformer.backends import Unit, run_units
from demoformer.errors import UserError
from demoformer.files import package_versions, read_json, write_bytes_atomic, write_json
from demoformer.policies.checkpoint import MODEL_FILE
from demoformer.report import COLUMNS, write_report
from demoformer.tasks import get_setting

INITS = ("random", "multitask", "multitask-noft", "reptile")
RESULT_COLUMNS = COLUMNS


@dataclass
class Profile:
    """The sizes of a reproduction. Lists are comma-separated; any field can be overridden with
    ``--set FIELD=VALUE``."""

    settings: str = "within-push,push-to-pick-place,reach-to-pick-place"
    """Transfer settings (also ml10, ml45)."""
    arms: str = (
        "random:transformer,multitask:transformer,multitask-noft:transformer,"
        "reptile:transformer,reptile:lstm"
    )
    """INIT:ARCH pairs; INIT is random, multitask, multitask-noft (no fine-tuning) or reptile."""
    ks: str = "1,5,10"
    """Numbers of demonstrations K to fine-tune on."""
    seeds: str = "0,1"
    """Seeds: each gives its own pre-training, fine-tuning and evaluation episodes."""
    test_tasks: int = 2
    """Evaluate the first N test tasks of each setting (0: all)."""
    train_tasks: int = 0
    """Pre-train on the first N train tasks of each setting (0: all)."""
    demos_per_task: int = 30
    """Demonstrations collected per training and validation task."""
    episodes: int = 20
    """Evaluation episodes per cell."""
    max_steps: int = 250
    """Step limit of an evaluation episode (Meta-World's own is 500)."""
    preset: str = "cpu"
    """Policy size preset."""
    d_model: int = 64
    """Policy width (0: the preset's)."""
    max_demo_tokens: int = 50
    """Demonstration steps the policy reads (evenly sub-sampled; 0: all)."""
    pretrain_steps: int = 2000
    """Pre-training optimizer steps (Reptile: inner steps)."""
    batch_size: int = 16
    """Pairs per batch in pre-training and fine-tuning."""
    lr: float = 1e-3
    """Multi-task Adam learning rate."""
    inner_steps: int = 5
    """Reptile inner steps k."""
    inner_lr: float = 1e-3
    """Reptile inner Adam learning rate."""
    meta_lr: float = 1.0
    """Reptile meta learning rate beta (annealed linearly to --meta-lr-final)."""
    meta_lr_final: float = 0.5
    """Reptile final meta learning rate (0.5 beat 0.1 on the within-push validation tasks)."""
    eval_every: int = 500
    """Validation (early stopping) period in optimizer steps."""
    patience: int = 3
    """Early-stopping patience in validations."""
    val_steps: int = 30
    """Fine-tuning steps on each validation task."""
    val_demos: int = 5
    """Demonstrations a validation task is fine-tuned on."""
    val_heldout: int = 5
    """Held-out demonstrations a validation task is measured on."""
    finetune_steps: int = 100
    """Fine-tuning Adam steps on the K demonstrations of a test task."""
    finetune_lr: float = 1e-3
    """Fine-tuning learning rate."""
    workers: int = 0
    """Parallel units (0: the CPU count)."""
    device: str = "cpu"
    """Device of every unit: cpu, cuda or auto."""

    def values(self, name: str) -> list[str]:
        """A comma-separated field as a list."""
        return [v.strip() for v in str(getattr(self, name)).split(",") if v.strip()]

    def arm_list(self) -> list[tuple[str, str]]:
        """(init, arch) pairs, validated."""
        arms = []
        for arm in self.values("arms"):
            init, _, arch = arm.partition(":")
            if init not in INITS or arch not in ("transformer", "lstm"):
                raise UserError(f"bad arm {arm!r}: expected INIT:ARCH with INIT in {INITS}")
            arms.append((init, arch))
        return arms


PROFILES: dict[str, Profile] = {
    "smoke": Profile(
        settings="reach-to-pick-place",
        ks="1,2",
        seeds="0",
        test_tasks=1,
        train_tasks=2,
        demos_per_task=4,
        episodes=2,
        max_steps=30,
        d_model=32,
        max_demo_tokens=16,
        pretrain_steps=8,
        eval_every=8,
        val_steps=2,
        val_demos=2,
        val_heldout=2,
        inner_steps=2,
        finetune_steps=3,
        batch_size=4,
        workers=2,
    ),
    "quick": Profile(),
    "paper": Profile(
        ks="1,5,10,15,20",
        seeds="0,1,2,3",
        test_tasks=0,
        demos_per_task=5000,
        episodes=100,
        max_steps=500,
        preset="gpu",
        d_model=0,
        max_demo_tokens=0,
        pretrain_steps=200_000,
        batch_size=64,
        eval_every=5000,
        patience=5,
        val_steps=200,
        finetune_steps=500,
        finetune_lr=3e-4,
        lr=3e-4,
        inner_lr=3e-4,
        inner_steps=10,
        val_heldout=20,
        device="auto",
    ),
}


def resolve_profile(name: str, overrides: list[str], settings: str | None = None) -> Profile:
    """The named profile with ``FIELD=VALUE`` overrides applied (types follow the fields)."""
    if name not in PROFILES:
        raise UserError(f"unknown profile {name!r}; choose from {', '.join(PROFILES)}")
    fields = {f.name: f for f in dataclasses.fields(Profile)}
    changes: dict[str, Any] = {}
    for item in overrides:
        key, sep, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in fields:
            raise UserError(
                f"bad --set {item!r}: expected FIELD=VALUE, FIELD in {', '.join(fields)}"
            )
        kind = {"int": int, "float": float, "str": str}[str(fields[key].type)]
        try:
            changes[key] = kind(value)
        except ValueError:
            raise UserError(f"bad --set {item!r}: {key} must be of type {kind.__name__}") from None
    if settings:
        changes["settings"] = settings
    profile = dataclasses.replace(PROFILES[name], **changes)
    for setting in profile.values("settings"):
        get_setting(setting)
    profile.arm_list()
    return profile


@dataclass(frozen=True)
class Plan:
    """Task lists of one setting as the profile trims them."""

    setting: str
    train: tuple[str, ...]
    validation: tuple[str, ...]
    test: tuple[str, ...]


def plan(profile: Profile) -> list[Plan]:
    """Per setting: the train, validation and test tasks this reproduction uses."""
    plans = []
    for name in profile.values("settings"):
        s = get_setting(name)
        plans.append(
            Plan(
                name,
                s.train[: profile.train_tasks or None],
                s.validation,
                s.test[: profile.test_tasks or None],
            )
        )
    return plans


def pretrain_dir(out: Path, setting: str, method: str, arch: str, seed: int) -> Path:
    """Run folder of one pre-training."""
    return out / "pretrain" / setting / f"{method}-{arch}" / f"seed{seed}"


def cell_dir(out: Path, setting: str, init: str, arch: str, k: int, seed: int, task: str) -> Path:
    """Run folder of one fine-tune-and-evaluate cell."""
    return out / "cells" / setting / f"{init}-{arch}" / f"k{k}" / f"seed{seed}" / task


def run_pretrain(
    profile: Profile, data: str, out: str, p: Plan, method: str, arch: str, seed: int
) -> str:
    """One pre-training unit (resumed if it was interrupted, skipped if finished)."""
    import torch

    from demoformer.training.pretrain import TrainConfig, train

    torch.set_num_threads(1)
    run = pretrain_dir(Path(out), p.setting, method, arch, seed)
    config = TrainConfig(
        method=method,
        arch=arch,
        data=data,
        setting=p.setting,
        out=str(run),
        tasks=",".join(p.train),
        steps=profile.pretrain_steps,
        batch_size=profile.batch_size,
        lr=profile.lr,
        seed=seed,
        device=profile.device,
        preset=profile.preset,
        d_model=profile.d_model,
        max_demo_tokens=profile.max_demo_tokens,
        demos_per_task=profile.demos_per_task,
        inner_steps=profile.inner_steps,
        inner_lr=profile.inner_lr,
        inner_batch_size=profile.batch_size,
        meta_lr=profile.meta_lr,
        meta_lr_final=profile.meta_lr_final,
        eval_every=profile.eval_every,
        patience=profile.patience,
        val_demos=profile.val_demos,
        val_heldout=profile.val_heldout,
        val_steps=profile.val_steps,
        val_lr=profile.finetune_lr,
        resume=True,
    )
    train(config, progress_bar=False)
    return str(run)


def run_cell(
    profile: Profile,
    data: str,
    out: str,
    setting: str,
    init: str,
    arch: str,
    k: int,
    seed: int,
    task: str,
) -> dict:
    """One cell: fine-tune on K demonstrations of a test task, evaluate, return its result row."""
    import torch

    from demoformer.evaluate import evaluate
    from demoformer.training.finetune import FinetuneConfig, finetune

    torch.set_num_threads(1)
    run = cell_dir(Path(out), setting, init, arch, k, seed, task)
    result_file = run / "eval.json"
    if not result_file.exists():
        if not (run / MODEL_FILE).exists():
            method = "multitask" if init == "multitask-noft" else init
            source = (
                "" if init == "random" else pretrain_dir(Path(out), setting, method, arch, seed)
            )
            finetune(
                FinetuneConfig(
                    task=task,
                    num_demos=k,
                    data=data,
                    out=str(run),
                    run=str(source),
                    init="random" if init == "random" else "pretrained",
                    arch=arch,
                    preset=profile.preset,
                    d_model=profile.d_model,
                    max_demo_tokens=profile.max_demo_tokens,
                    steps=0 if init == "multitask-noft" else profile.finetune_steps,
                    lr=profile.finetune_lr,
                    batch_size=profile.batch_size,
                    seed=seed,
                    device=profile.device,
                )
            )
        evaluate(
            run,
            task,
            profile.episodes,
            seed=seed,
            max_steps=profile.max_steps,
            out=run,
            device=None if profile.device == "auto" else profile.device,
        )
    result = read_json(result_file)
    low, high = result["success_ci95"]
    return dict(
        setting=setting,
        init=init,
        arch=arch,
        k=k,
        seed=seed,
        task=task,
        success_rate=result["success_rate"],
        ci_low=low,
        ci_high=high,
        mean_return=result["mean_return"],
        episodes=result["episodes"],
    )


def grid(profile: Profile, data: str, out: str) -> list[Unit]:
    """Every pre-training unit and every cell of the reproduction, cells after their
    pre-training."""
    units: dict[str, Unit] = {}
    for p in plan(profile):
        for seed in map(int, profile.values("seeds")):
            for init, arch in profile.arm_list():
                method = {"random": None, "multitask-noft": "multitask"}.get(init, init)
                after = None
                if method:
                    after = str(pretrain_dir(Path(""), p.setting, method, arch, seed))
                    units.setdefault(
                        after,
                        Unit(after, run_pretrain, (profile, data, out, p, method, arch, seed)),
                    )
                for k in map(int, profile.values("ks")):
                    for task in p.test:
                        key = str(cell_dir(Path(""), p.setting, init, arch, k, seed, task))
                        units[key] = Unit(
                            key,
                            run_cell,
                            (profile, data, out, p.setting, init, arch, k, seed, task),
                            after,
                        )
    return list(units.values())


def write_results(path: Path, rows: list[dict]) -> None:
    """Write ``results.csv`` (one row per cell, in grid order) atomically."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=RESULT_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in sorted(rows, key=lambda r: tuple(str(r[c]) for c in RESULT_COLUMNS[:6])):
        writer.writerow({c: row[c] for c in RESULT_COLUMNS})
    write_bytes_atomic(path, buffer.getvalue().encode())


def reproduce(
    profile_name: str,
    out: Path | str,
    backend: str = "local",
    address: str | None = None,
    settings: str | None = None,
    overrides: list[str] | None = None,
    data: str | None = None,
) -> Path:
    """Run (or resume) the whole reproduction into ``out`` and write its report."""
    from demoformer.collect import collect

    start = time.monotonic()
    profile = resolve_profile(profile_name, overrides or [], settings)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    info_path = out / "reproduce.json"
    info = read_json(info_path) if info_path.exists() else {}
    if info and info.get("profile") != dataclasses.asdict(profile):
        raise UserError(f"{out}: holds a reproduction with other sizes; use another --out")
    info.update(
        command=" ".join(["demoformer", *map(shlex.quote, sys.argv[1:])])
        if info.get("command") is None
        else info["command"],
        profile_name=profile_name,
        profile=dataclasses.asdict(profile),
        backend=backend,
        versions=package_versions(),
        started=info.get("started") or _now(),
        finished=None,
        wall_time_s=info.get("wall_time_s", 0.0),
    )
    write_json(info_path, info)
    workers = profile.workers or os.cpu_count() or 1
    data = str(Path(data) if data else out / "data")
    plans = plan(profile)
    tasks = sorted({t for p in plans for t in (*p.train, *p.validation, *p.test)})
    collect(
        tasks,
        max(profile.demos_per_task, *map(int, profile.values("ks"))),
        Path(data),
        workers=workers,
    )
    rows: dict[str, dict] = {}

    def record(unit: Unit, result: Any) -> None:
        if unit.fn is run_cell:
            rows[unit.key] = result
            write_results(out / "results.csv", list(rows.values()))

    try:
        run_units(grid(profile, data, str(out)), backend, workers, address, on_result=record)
    finally:
        info["wall_time_s"] += time.monotonic() - start
        write_json(info_path, info)
    info["finished"] = _now()
    write_json(info_path, info)
    write_report(out)
    return out


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")
