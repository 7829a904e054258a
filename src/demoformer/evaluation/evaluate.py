"""Evaluation on Meta-World (``demoformer evaluate``, the ``eval`` section of the configuration
tree): batched episodes over parallel workers, Wilson intervals and ``eval.json``. Episode ``i``
with seed ``s`` runs on the variation of ``eval_seed(s, i)``, a range disjoint from the
demonstrations' (a guard refuses any overlap); results depend on the seed only, never on the
number of workers.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from demoformer.config import EvalConfig
from demoformer.data.store import Demo
from demoformer.envs.seeds import eval_seed
from demoformer.errors import UserError
from demoformer.evaluation.finetuned import load_run
from demoformer.evaluation.phases import phase_counts
from demoformer.evaluation.rollout import check_rollout_args
from demoformer.evaluation.video import VIDEO_PATTERN, render_episodes
from demoformer.evaluation.workers import run_batches, torch_threads
from demoformer.io.atomic import write_json
from demoformer.io.platform import resolve_device

RESULT_FILE = "eval.json"


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % for ``z`` = 1.96); (0, 1) if n = 0."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def _resolve(source, task: str, demos, allow_task_mismatch: bool, device: str):
    """(policy, run folder or None, demonstrations) of a run folder or of a policy object."""
    run_dir = None
    if isinstance(source, str | os.PathLike):
        run_dir = Path(source)
        source, metadata, run_demos = load_run(run_dir, device)
        demos = run_demos if demos is None else demos
        if metadata.get("task") != task and not allow_task_mismatch:
            raise UserError(f"{run_dir} was fine-tuned on {metadata.get('task')}, not {task} "
                            "(allow it with --allow-task-mismatch)")  # fmt: skip
    elif demos is None:
        raise UserError("a policy object needs the demonstrations to condition it on")
    other = sorted({d.task for d in demos} - {task})
    if other and not allow_task_mismatch:
        raise UserError(f"the demonstrations are of {', '.join(other)}, not {task}")
    return source, run_dir, list(demos)


def evaluate(
    policy_or_run_dir,
    task: str,
    config: EvalConfig | None = None,
    out: Path | str | None = None,
    demos: Sequence[Demo] | None = None,
    **options: Any,
) -> dict:
    """Success rate (Wilson 95 % interval), mean return and length of ``config.episodes``
    episodes (the ``eval`` section, with ``options`` replacing its fields): the function behind
    ``demoformer evaluate``. Writes ``out/eval.json`` (and videos) if ``out``.

    Episodes run in batches of ``batch_size`` consecutive episodes, fixed by episode index, so
    every number of workers runs the same batches and gets identical results (``run_batches``).
    A progress bar shows on a terminal.
    """
    try:
        config = dataclasses.replace(config or EvalConfig(), **options)
    except TypeError as err:
        raise UserError(f"evaluate: {err}") from None
    episodes, seed, workers, video = config.episodes, config.seed, config.workers, config.video
    demo_select, max_steps, batch_size = config.demo_select, config.max_steps, config.batch_size
    stop_at_success, allow_task_mismatch = not config.full_return, config.allow_task_mismatch
    if video and out is None:
        raise UserError("videos need an output folder (--out)")
    device = str(resolve_device(config.device))
    policy, run_dir, demos = _resolve(policy_or_run_dir, task, demos, allow_task_mismatch, device)
    seeds = [eval_seed(seed, i) for i in range(episodes)]
    check_rollout_args(demos, seeds, demo_select, max_steps)
    options = dict(demo_select=demo_select, max_steps=max_steps, stop_at_success=stop_at_success,
                   rng_seed=seed)  # fmt: skip
    start = time.perf_counter()
    batches = [seeds[i : i + batch_size] for i in range(0, episodes, batch_size)]
    with tqdm(total=episodes, unit="episode", disable=not sys.stderr.isatty(), leave=False) as bar:
        records, stats = run_batches(policy, batches, workers, str(run_dir) if run_dir else None,
                                     device, on_done=bar.update, task=task, demos=demos,
                                     **options)  # fmt: skip
    result = summarize(
        records, task=task, seed=seed, demo_select=demo_select, max_steps=max_steps,
        run=str(run_dir) if run_dir else None, stop_at_success=stop_at_success, workers=workers,
        batch_size=batch_size, wall_time_s=time.perf_counter() - start, num_demos=len(demos),
        demo_seeds=[int(d.seed) for d in demos], timing=stats,
    )  # fmt: skip
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        if video:
            pattern = Path(VIDEO_PATTERN).with_suffix(f".{config.video_format}").name
            with torch_threads(1):
                render_episodes(policy, task, demos, seeds[:video], out / "videos" / pattern,
                                size=config.video_size, stride=config.video_stride,
                                **options)  # fmt: skip
            result["videos"] = [f"videos/{pattern.format(i)}" for i in range(video)]
        write_json(out / RESULT_FILE, result)
    return result


def summarize(records: Sequence[dict], task: str, **fields: Any) -> dict:
    """The result dict of per-episode ``records`` (ordered by episode), with ``fields`` added."""
    n = len(records)
    successes = sum(r["success"] for r in records)
    low, high = wilson_interval(successes, n)
    return {
        "task": task,
        "episodes": n,
        "success_rate": successes / n if n else 0.0,
        "success_ci95": [low, high],
        "mean_return": float(np.mean([r["return"] for r in records])) if n else 0.0,
        "mean_length": float(np.mean([r["length"] for r in records])) if n else 0.0,
        "phases": phase_counts(r["phase"] for r in records),
        **fields,
        "per_episode": [{"episode": i, **r} for i, r in enumerate(records)],
    }


def format_table(result: dict) -> str:
    """A short human-readable summary of an evaluation result."""
    low, high = result["success_ci95"]
    rows = [
        ("task", result["task"]),
        ("episodes", str(result["episodes"])),
        ("success rate", f"{result['success_rate']:.1%}  (95% CI {low:.1%} - {high:.1%})"),
        ("mean return", f"{result['mean_return']:.1f}"),
        ("mean length", f"{result['mean_length']:.1f} / {result['max_steps']} steps"),
        ("outcomes", ", ".join(f"{p} {n}" for p, n in result["phases"].items())),
        ("demo select", result["demo_select"]),
        ("seed", str(result["seed"])),
    ]
    if result.get("run"):
        rows.append(("run", result["run"]))
    width = max(len(name) for name, _ in rows)
    return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)
