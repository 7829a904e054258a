"""Evaluation on Meta-World: batched episodes (one simulator per episode, one batched
``policy.act`` per step), parallel workers, Wilson intervals and ``eval.json``. Episode ``i`` with
seed ``s`` runs on the variation of ``eval_seed(s, i)``, a range disjoint from the demonstrations'
(a guard refuses any overlap); results depend on the seed only, never on the number of workers.
"""

from __future__ import annotations

import copy
import math
import multiprocessing
import os
import queue
import sys
import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from demoformer.dataset import Demo, read_task_file
from demoformer.errors import UserError
from demoformer.files import write_json
from demoformer.tasks import ACTION_DIM, MAX_EPISODE_STEPS, eval_seed, make_env, reset_to_seed

DEMO_SELECTS = ("seed", "all")
DEMOS_FILE = "demonstrations.hdf5"
RESULT_FILE = "eval.json"
VIDEO_PATTERN = "episode_{:03d}.mp4"


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % for ``z`` = 1.96); (0, 1) if n = 0."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def choose_demo(seed: int, num_demos: int, rng_seed: int = 0) -> int:
    """Index of the demonstration that conditions the episode of variation ``seed``."""
    return int(np.random.default_rng([rng_seed % 2**63, seed % 2**63]).integers(num_demos))


_PRISTINE_MODELS: dict[tuple, Any] = {}


@contextmanager
def _compiled_model_cache():
    """While active, MuJoCo environments copy a cached compiled model instead of recompiling the
    XML (about 0.1-0.2 s per environment; a copy takes a few ms and gives an identical model)."""
    import mujoco
    from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

    original = MujocoEnv._initialize_simulation

    def initialize_from_cache(env):
        key = (env.fullpath, env.width, env.height)
        if key not in _PRISTINE_MODELS:
            model, data = original(env)
            _PRISTINE_MODELS[key] = copy.copy(model)
            return model, data
        model = copy.copy(_PRISTINE_MODELS[key])
        return model, mujoco.MjData(model)

    MujocoEnv._initialize_simulation = initialize_from_cache
    try:
        yield
    finally:
        MujocoEnv._initialize_simulation = original


def make_envs(task: str, n: int) -> list:
    """``n`` goal-observable environments of ``task`` (``make_env``), compiling the model once."""
    with _compiled_model_cache():
        return [make_env(task) for _ in range(n)]


def rollout(
    policy,
    task: str,
    demos: Sequence[Demo],
    seeds: Sequence[int],
    demo_select: str = "seed",
    max_steps: int = MAX_EPISODE_STEPS,
    stop_at_success: bool = True,
    rng_seed: int = 0,
    envs: Sequence | None = None,
    on_step: Callable[[int, Any], None] | None = None,
    on_done: Callable[[int], None] | None = None,
    stats: dict[str, float] | None = None,
) -> list[dict]:
    """Run one episode per seed as one batch; per-episode return, length, success and seeds.

    ``envs`` (one per seed) replaces the default fresh environments; ``on_step(i, env)`` is called
    after the reset and after every step of episode ``i``; ``on_done(n)`` when ``n`` episodes end;
    ``stats`` accumulates ``policy_s``, ``env_s``, ``policy_calls`` and ``env_steps``.
    """
    _check_rollout_args(demos, seeds, demo_select, max_steps)
    k = len(demos)
    chosen = [choose_demo(s, k, rng_seed) for s in seeds]
    rows = k if demo_select == "all" else 1
    row_demos = [demos[j] for c in chosen for j in (range(k) if rows > 1 else [c])]
    envs = list(envs) if envs is not None else make_envs(task, len(seeds))
    obs = np.stack([reset_to_seed(env, s) for env, s in zip(envs, seeds, strict=True)])
    for i, env in enumerate(envs if on_step else ()):
        on_step(i, env)
    n = len(seeds)
    returns, lengths, success = np.zeros(n), np.zeros(n, dtype=int), np.zeros(n, dtype=bool)
    timing = dict.fromkeys(("policy_s", "env_s", "policy_calls", "env_steps"), 0.0)
    policy.reset(row_demos, len(row_demos))
    live = list(range(n))
    while live:
        start = time.perf_counter()
        x = np.repeat(obs[live], rows, axis=0) if rows > 1 else obs[live]
        actions = np.asarray(policy.act(x), dtype=np.float32)
        actions = np.clip(actions.reshape(len(live), rows, ACTION_DIM).mean(axis=1), -1.0, 1.0)
        stepped = time.perf_counter()
        keep = []
        for j, i in enumerate(live):
            o, reward, terminated, truncated, info = envs[i].step(actions[j])
            obs[i] = o
            returns[i] += float(reward)
            lengths[i] += 1
            success[i] |= bool(info["success"])
            if on_step:
                on_step(i, envs[i])
            ended = terminated or truncated or lengths[i] >= max_steps
            if not (ended or (stop_at_success and success[i])):
                keep.append(j)
        timing["policy_s"] += stepped - start
        timing["env_s"] += time.perf_counter() - stepped
        timing["policy_calls"] += 1
        timing["env_steps"] += len(live)
        if len(keep) < len(live):
            if on_done:
                on_done(len(live) - len(keep))
            live = [live[j] for j in keep]
            if live:
                policy.select([j * rows + r for j in keep for r in range(rows)])
    if stats is not None:
        _add_stats(stats, timing)
    return [
        {"seed": int(s), "demo_seed": int(demos[c].seed) if rows == 1 else None,
         "success": bool(success[i]), "return": float(returns[i]), "length": int(lengths[i])}
        for i, (s, c) in enumerate(zip(seeds, chosen, strict=True))
    ]  # fmt: skip


def _check_rollout_args(demos, seeds, demo_select: str, max_steps: int) -> None:
    if not demos or not seeds:
        raise UserError("an evaluation needs at least one demonstration and one episode")
    if demo_select not in DEMO_SELECTS:
        raise UserError(f"unknown demo selection {demo_select!r} (choose from {DEMO_SELECTS})")
    if not 1 <= max_steps <= MAX_EPISODE_STEPS:
        raise UserError(f"max_steps must be in [1, {MAX_EPISODE_STEPS}], got {max_steps}")
    leaked = sorted({int(s) for s in seeds} & {int(d.seed) for d in demos})
    if leaked:
        raise UserError(f"evaluation seeds {leaked[:5]} are demonstration seeds (leakage)")


def load_run(run_dir: Path | str, device: str | None = None) -> tuple[Any, dict, list[Demo]]:
    """The fine-tuned policy of a run folder, its metadata and its K demonstrations."""
    from demoformer.policies.checkpoint import load_policy
    from demoformer.training.run import resolve_device

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"{run_dir}: no such run folder")
    policy, metadata = load_policy(run_dir, resolve_device(device or "auto"))
    if metadata.get("kind") != "finetune":
        raise UserError(f"{run_dir}: not a fine-tuned run (policy kind {metadata.get('kind')!r});"
                        " evaluate the output folder of `demoformer finetune`")  # fmt: skip
    demos, _ = read_task_file(run_dir / DEMOS_FILE)
    return policy, metadata, demos


@contextmanager
def _torch_threads(n: int):
    """Use ``n`` torch threads meanwhile (a step's tensors are tiny: more threads only wait)."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _drain(policy, batches: list[list[int]], counter, task: str, on_done=None, **kwargs):
    """Run the batches whose indices the shared ``counter`` hands out until none is left; one
    set of environments serves them all. Returns (batch index, records, stats) triples."""
    done, envs = [], None
    while True:
        with counter.get_lock():
            index = counter.value
            counter.value += 1
        if index >= len(batches):
            return done
        seeds = batches[index]
        if envs is None or len(envs) < len(seeds):
            envs = make_envs(task, len(seeds))
        stats: dict[str, float] = {}
        records = rollout(policy, task, seeds=seeds, envs=envs[: len(seeds)], on_done=on_done,
                          stats=stats, **kwargs)  # fmt: skip
        done.append((index, records, stats))


_COUNTER = None


def _init_worker(counter) -> None:
    """Pool initializer: keep the shared batch counter, use one torch thread."""
    import torch

    global _COUNTER
    _COUNTER = counter
    torch.set_num_threads(1)


def _worker(source, device: str, batches: list[list[int]], kwargs: dict):
    """Worker entry point: load the run's policy (or take the pickled one) and drain batches."""
    policy = load_run(source, device)[0] if isinstance(source, str) else source
    return _drain(policy, batches, _COUNTER, **kwargs)


def run_batches(policy, batches: list[list[int]], workers: int = 1, source=None, device="cpu",
                on_done=None, **kwargs) -> tuple[list[dict], dict]:  # fmt: skip
    """Records of every batch of seeds (in batch order) and summed timing stats. With workers > 1,
    this process and ``workers - 1`` spawned ones (given ``source``: a run folder, else the
    pickled policy) take the batches in turn; this one never waits for a worker still starting."""
    ctx = multiprocessing.get_context("spawn")
    counter, arrived = ctx.Value("q", 0), queue.Queue()
    helpers = min(workers, len(batches)) - 1
    pool = ctx.Pool(helpers, _init_worker, (counter,)) if helpers > 0 else None
    try:
        args = (source if source is not None else policy, device, batches, kwargs)
        for _ in range(helpers):
            pool.apply_async(_worker, args, callback=arrived.put, error_callback=arrived.put)
        with _torch_threads(1):
            done = _drain(policy, batches, counter, on_done=on_done, **kwargs)
        while len(done) < len(batches):
            part = arrived.get()
            if isinstance(part, BaseException):
                raise part
            done += part
            if on_done:
                on_done(sum(len(records) for _, records, _ in part))
    finally:
        if pool is not None:
            pool.terminate()
    records, stats = [], {}
    for _, part, part_stats in sorted(done, key=lambda item: item[0]):
        records += part
        _add_stats(stats, part_stats)
    return records, stats


def _add_stats(total: dict[str, float], part: dict[str, float]) -> None:
    for key, value in part.items():
        total[key] = total.get(key, 0.0) + value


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
    episodes: int,
    seed: int = 0,
    workers: int = 1,
    demo_select: str = "seed",
    max_steps: int = MAX_EPISODE_STEPS,
    stop_at_success: bool = True,
    video: int = 0,
    out: Path | str | None = None,
    demos: Sequence[Demo] | None = None,
    allow_task_mismatch: bool = False,
    device: str | None = None,
    batch_size: int = 20,
) -> dict:
    """Success rate (Wilson 95 % interval), mean return and length of ``episodes`` episodes: the
    function behind ``demoformer evaluate``. Writes ``out/eval.json`` (and videos) if ``out``.

    Episodes run in batches of ``batch_size`` consecutive episodes, fixed by episode index, so
    every number of workers runs the same batches and gets identical results (``run_batches``).
    A progress bar shows on a terminal.
    """
    for name, value, least in (("episodes", episodes, 1), ("workers", workers, 1),
                               ("batch_size", batch_size, 1), ("video", video, 0)):  # fmt: skip
        if value < least:
            raise UserError(f"{name} must be at least {least}, got {value}")
    if video and out is None:
        raise UserError("videos need an output folder (--out)")
    from demoformer.training.run import resolve_device

    device = str(resolve_device(device or "auto"))
    policy, run_dir, demos = _resolve(policy_or_run_dir, task, demos, allow_task_mismatch, device)
    seeds = [eval_seed(seed, i) for i in range(episodes)]
    _check_rollout_args(demos, seeds, demo_select, max_steps)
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
            from demoformer.video import render_episodes

            with _torch_threads(1):
                render_episodes(policy, task, demos, seeds[:video], out / "videos" / VIDEO_PATTERN,
                                **options)  # fmt: skip
            result["videos"] = [f"videos/{VIDEO_PATTERN.format(i)}" for i in range(video)]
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
        ("demo select", result["demo_select"]),
        ("seed", str(result["seed"])),
    ]
    if result.get("run"):
        rows.append(("run", result["run"]))
    width = max(len(name) for name, _ in rows)
    return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)
