"""The experts folder: one PPO expert per task, tasks trained in parallel processes or as Ray
tasks, each resumable, each summarised when done, the summaries gathered in ``experts.json``.

``EXPERTS/<task>/`` holds ``model.safetensors`` (the best checkpoint by success rate on the
*selection* variations), ``config.json``, ``metrics.jsonl`` and TensorBoard logs,
``training_state/`` (the latest state, to resume) and ``expert.json`` (its summary, written when
the task is done). The success rate reported in ``expert.json`` and ``EXPERTS/experts.json`` is
measured afterwards on other, fixed *report* variations, so that choosing the best checkpoint
does not inflate it.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from importlib import metadata
from pathlib import Path
from typing import Any

from demoformer.backends import Unit, run_units
from demoformer.config import ParallelConfig, PPOConfig
from demoformer.envs.factory import make_env
from demoformer.envs.seeds import EXPERT_REPORT_SEED_BASE, expert_report_seeds
from demoformer.errors import UserError
from demoformer.experts.ppo.expert_file import (
    EXPERT_FILE,
    EXPERTS_INDEX,
    PPOExpert,
    expert_identity,
    read_experts_index,
)
from demoformer.experts.ppo.trainer import Trainer
from demoformer.experts.scripted import expert_success_rate
from demoformer.io.atomic import check_output_dir, read_json, write_json
from demoformer.io.platform import package_versions
from demoformer.io.runs import CONFIG_FILE, METRICS_FILE

SUMMARY_FILE = "expert.json"


def check_config(run_dir: Path, task: str, config: PPOConfig) -> dict:
    """The resolved config of this run; refuse to resume a run started with other options."""
    resolved = {k: v for k, v in asdict(config).items() if k not in ("timesteps", "device")}
    resolved["task"] = task
    path = run_dir / CONFIG_FILE
    if path.exists() and read_json(path) != resolved:
        old = read_json(path)
        diff = sorted(k for k in resolved if old.get(k) != resolved[k])
        raise UserError(
            f"{run_dir}: was trained with other options ({', '.join(diff)}); use another --out"
        )
    return resolved


def train_expert(
    task: str, out: Path, config: PPOConfig, position: int = 0, progress_bar: bool = True
) -> dict[str, Any]:
    """Train (or resume, or extend) the PPO expert of ``task`` in ``out/<task>``, then measure
    the best checkpoint on the report variations; returns the task's summary."""
    run_dir = Path(out) / task
    summary_path = run_dir / SUMMARY_FILE
    resolved = check_config(run_dir, task, config)
    if summary_path.exists():
        summary = read_json(summary_path)
        if summary["stopped_by"] == "success" or summary["timesteps"] >= config.timesteps:
            return summary
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json(run_dir / CONFIG_FILE, resolved)
    trainer = Trainer(task, run_dir, config, position, progress_bar)
    stopped_by = trainer.learn()
    best = PPOExpert.load(run_dir / EXPERT_FILE)
    success, length = expert_success_rate(
        make_env(task), best, expert_report_seeds(config.report_episodes), config.max_episode_steps
    )
    progress = trainer.progress
    summary = dict(
        task=task,
        file=f"{task}/{EXPERT_FILE}",
        identity=expert_identity(run_dir / EXPERT_FILE),
        timesteps=int(trainer.model.num_timesteps),
        budget=config.timesteps,
        stopped_by=stopped_by,
        best_timesteps=progress["best_timesteps"],
        selection_success=progress["best_success"],
        success_rate=success,
        mean_length=length,
        report_episodes=config.report_episodes,
        report_seeds=f"{EXPERT_REPORT_SEED_BASE} + i, i < {config.report_episodes}",
        wall_time_s=progress["wall_s"],
        seed=config.seed,
        versions=package_versions() | {"stable-baselines3": _sb3_version()},
    )
    write_json(summary_path, summary)
    return summary


def _sb3_version() -> str:
    return metadata.version("stable-baselines3")


def _train_unit(task: str, out: str, config: dict, position: int) -> dict:
    """One task in a worker process or Ray task (plain arguments, so they travel)."""
    return train_expert(task, Path(out), PPOConfig(**config), position, progress_bar=True)


def write_experts_index(out: Path) -> dict[str, dict]:
    """Gather every finished task's ``expert.json`` into ``EXPERTS/experts.json``, atomically."""
    out = Path(out)
    tasks = {p.parent.name: read_json(p) for p in sorted(out.glob(f"*/{SUMMARY_FILE}"))}
    write_json(out / EXPERTS_INDEX, {"format": "demoformer-experts-v1", "tasks": tasks})
    return tasks


def train_experts(
    tasks: list[str], out: Path, config: PPOConfig, parallel: ParallelConfig | None = None
) -> dict[str, dict]:
    """Train one expert per task (in parallel: local processes or Ray tasks, ``parallel``);
    returns the summaries of ``EXPERTS/experts.json``."""
    parallel = parallel or ParallelConfig()
    backend, address = parallel.backend, parallel.address or None
    out = Path(out)
    check_output_dir(out)
    for task in tasks:
        check_config(out / task, task, config)
    try:
        if len(tasks) == 1 and backend == "local":
            train_expert(tasks[0], out, config)
        else:
            workers = min(parallel.workers or os.cpu_count() or 1, len(tasks))
            units = [
                Unit(task, _train_unit, (task, str(out), asdict(config), i))
                for i, task in enumerate(tasks)
            ]
            on_result = lambda *_: write_experts_index(out)  # noqa: E731 (current if killed)
            run_units(units, backend, workers, address, on_result, "experts", parallel.retries)
    finally:
        summaries = write_experts_index(out)
    return summaries


def experts_info(experts_dir: Path, curves: bool = False) -> list[dict]:
    """Per task: timesteps trained, success rates, wall time, why training stopped; with
    ``curves``, also each periodic evaluation (timesteps, selection success, wall time)."""
    summaries = read_experts_index(experts_dir)
    if not summaries:
        raise UserError(f"{experts_dir}: {EXPERTS_INDEX} lists no expert")
    rows = [dict(summaries[t]) for t in sorted(summaries)]
    for row in rows if curves else []:
        path = Path(experts_dir) / row["task"] / METRICS_FILE
        records = [json.loads(line) for line in path.open()] if path.exists() else []
        row["curve"] = [
            dict(timesteps=r["step"], success=r["eval_success_rate"], wall_s=r["wall_s"])
            for r in records
        ]
    return rows


def format_experts(rows: list[dict]) -> str:
    """The table of ``demoformer expert info``: one line per task."""
    lines = [f"{'task':<28} {'timesteps':>10} {'success':>8} {'select':>7} {'wall':>8}  stopped by"]
    for r in rows:
        lines.append(
            f"{r['task']:<28} {r['timesteps']:>10,} {r['success_rate']:>8.0%}"
            f" {r['selection_success']:>7.0%} {r['wall_time_s'] / 60:>6.1f} m  {r['stopped_by']}"
        )
    return "\n".join(lines)
