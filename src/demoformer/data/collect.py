"""Parallel, resumable collection of expert demonstrations into the dataset format.

Demonstration ``i`` of a task is the expert episode on the variation of seed
``demo_seed(collection_seed, i)`` (with ``action_noise``, DART: its executed actions noised from a
generator of that seed, its recorded ones the expert's clean actions); failed episodes are
counted and discarded. A task file always holds the successful episodes of a contiguous prefix
of indices ``[0, next_index)``, so the result depends on the collection seed only, never on the
number of workers or on interruptions.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from demoformer.config import CollectConfig
from demoformer.data.index import write_index
from demoformer.data.sources import ExpertSource, check_same_origin, expert_source
from demoformer.data.store import TASK_SUFFIX, Demo, read_task_file, task_file, write_task_file
from demoformer.envs.factory import make_env
from demoformer.envs.seeds import SEED_STRIDE, demo_seed
from demoformer.errors import UserError
from demoformer.experts import make_expert
from demoformer.experts.scripted import run_expert_episode
from demoformer.io.atomic import remove_stale_temporaries
from demoformer.io.lock import folder_lock
from demoformer.io.process import die_with_parent

CHUNK = 4
FLUSH_SECONDS = 15.0
ATTEMPTS_PER_DEMO = 10


@dataclass
class TaskProgress:
    """What is known of one task: stored demos, attempted prefix, and results not yet in order."""

    task: str
    target: int
    max_attempts: int
    demos: list[Demo] = field(default_factory=list)
    next_index: int = 0
    failures: int = 0
    pending: dict[int, Demo | None] = field(default_factory=dict)
    scheduled: int = 0
    dirty: bool = False

    @property
    def done(self) -> bool:
        return len(self.demos) >= self.target or self.next_index >= self.max_attempts

    def absorb(self, results: dict[int, Demo | None]) -> None:
        """Add finished episodes and move the contiguous prefix forward."""
        self.pending.update(results)
        while self.next_index in self.pending and not self.done:
            demo = self.pending.pop(self.next_index)
            self.next_index += 1
            self.dirty = True
            if demo is None:
                self.failures += 1
            else:
                self.demos.append(demo)

    @property
    def attempts(self) -> int:
        return len(self.demos) + self.failures


_WORKER_CACHE: dict[tuple, tuple] = {}


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the main process, which saves what is complete and stops, and
    end with it if it is killed."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent()


def _collect_chunk(
    task: str,
    collection_seed: int,
    start: int,
    stop: int,
    kind: str,
    experts_dir: str | None,
    action_noise: float,
) -> dict:
    """Run the expert on demonstration indices ``[start, stop)`` of ``task`` (in a worker), its
    executed actions with ``action_noise`` (DART)."""
    key = (task, kind, experts_dir)
    if key not in _WORKER_CACHE:
        _WORKER_CACHE[key] = (make_env(task), make_expert(task, kind, experts_dir))
    env, expert = _WORKER_CACHE[key]
    out = {}
    for index in range(start, stop):
        seed = demo_seed(collection_seed, index)
        ep = run_expert_episode(env, expert, seed, action_noise=action_noise)
        out[index] = Demo(ep.obs, ep.actions, ep.rewards, ep.seed, task) if ep.success else None
    return out


def _load_progress(
    out: Path, task: str, target: int, collection_seed: int, source: ExpertSource
) -> TaskProgress:
    progress = TaskProgress(task, target, ATTEMPTS_PER_DEMO * target)
    path = task_file(out, task)
    if path.exists():
        demos, attrs = read_task_file(path)
        check_same_origin(path, attrs, source.attrs(task))
        if attrs.get("collection_seed") != collection_seed:
            found = attrs.get("collection_seed")
            raise UserError(f"{path}: collected with --seed {found}, not {collection_seed}")
        progress.demos = demos
        progress.next_index = int(attrs["next_index"])
        progress.failures = int(attrs["failures"])
    progress.scheduled = progress.next_index
    return progress


def _flush(out: Path, progress: TaskProgress, collection_seed: int, source: ExpertSource) -> None:
    attrs = dict(
        collection_seed=collection_seed,
        next_index=progress.next_index,
        failures=progress.failures,
        attempts=progress.attempts,
        seed_rule=f"demo i has seed collection_seed * {SEED_STRIDE} + i",
        **source.attrs(progress.task),
    )
    write_task_file(task_file(out, progress.task), progress.task, progress.demos, attrs)
    progress.dirty = False


def collect(
    tasks: list[str],
    out: Path,
    config: CollectConfig | None = None,
    progress_bar: bool = True,
    **options,
) -> dict[str, int]:
    """Top each task in ``out`` up to ``config.num_demos`` successful demonstrations of
    ``config.expert`` (the ``collect`` section, with ``options`` replacing its fields; a PPO
    expert whose reported success rate is below ``min_expert_success`` is reported and its task
    skipped). Returns the number of demonstrations added per collected task. ``out`` is
    locked meanwhile: a second collection into it waits, then tops up what this one left."""
    config = dataclasses.replace(config or CollectConfig(), **options)
    num_demos, seed = config.num_demos, config.seed
    workers = config.workers or os.cpu_count() or 1
    source, tasks = expert_source(tasks, config)
    out = Path(out)
    with folder_lock(out, "collect"):
        remove_stale_temporaries(out, f"*{TASK_SUFFIX}")
        progress = {t: _load_progress(out, t, num_demos, seed, source) for t in tasks}
        before = {t: len(p.demos) for t, p in progress.items()}
        todo = [p for p in progress.values() if not p.done]
        total = sum(num_demos - len(p.demos) for p in todo)
        bar = tqdm(total=total, unit="demo", desc="collect", disable=not progress_bar or not total)
        try:
            if todo:
                _run(todo, seed, workers, out, bar, source)
        finally:
            bar.close()
            for p in progress.values():
                if p.dirty:
                    _flush(out, p, seed, source)
            write_index(out)
    for p in progress.values():
        if len(p.demos) < num_demos:
            print(
                f"demoformer: {p.task}: only {len(p.demos)} of {num_demos} demonstrations: the"
                f" expert failed {p.failures} of {p.attempts} attempts (the limit is"
                f" {ATTEMPTS_PER_DEMO} attempts a demonstration)",
                file=sys.stderr,
            )
    return {t: len(p.demos) - before[t] for t, p in progress.items()}


def _run(
    todo: list[TaskProgress], seed: int, workers: int, out: Path, bar: tqdm, source: ExpertSource
) -> None:
    """Keep ``workers`` processes busy with chunks of indices until every task is full."""
    inflight: dict[Future, TaskProgress] = {}
    last_flush = time.monotonic()
    expert = (source.kind, source.experts_dir, source.action_noise)
    with ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint) as pool:
        while True:
            for p in todo:
                # schedule enough indices to fill the task if about 1 in 8 episodes fails
                while not p.done and len(inflight) < 2 * workers and p.scheduled < p.max_attempts:
                    deficit = (
                        p.target - len(p.demos) - sum(v is not None for v in p.pending.values())
                    )
                    in_progress = p.scheduled - p.next_index - len(p.pending)
                    if in_progress >= deficit * 1.15 + 1:
                        break
                    stop = min(p.scheduled + CHUNK, p.max_attempts)
                    chunk = (p.task, seed, p.scheduled, stop, *expert)
                    inflight[pool.submit(_collect_chunk, *chunk)] = p
                    p.scheduled = stop
            if not inflight:
                break
            finished, _ = wait(inflight, return_when=FIRST_COMPLETED)
            for future in finished:
                p = inflight.pop(future)
                stored = len(p.demos)
                p.absorb(future.result())
                bar.update(len(p.demos) - stored)
            now = time.monotonic()
            for p in todo:
                if p.dirty and (p.done or now - last_flush > FLUSH_SECONDS):
                    _flush(out, p, seed, source)
            if now - last_flush > FLUSH_SECONDS:
                last_flush = now
            if all(p.done for p in todo):
                for future in inflight:
                    future.cancel()
                break
