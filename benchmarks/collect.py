"""Collection speed: raw single-process expert stepping versus `demoformer collect` with 1 and 2
workers, in stored steps per second. Prints one JSON object on its last line."""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from demoformer.data.collect import collect
from demoformer.data.store import read_task_file, task_file
from demoformer.envs.factory import make_env
from demoformer.envs.seeds import demo_seed
from demoformer.experts.scripted import run_expert_episode, scripted_expert

TASKS = ["push-v3", "pick-place-v3", "drawer-open-v3"]
DEMOS = 60


def raw_steps_per_s() -> float:
    """The scripted experts stepping their environments in this process, nothing stored."""
    steps, start = 0, time.perf_counter()
    for task in TASKS:
        env, expert = make_env(task), scripted_expert(task)
        for i in range(DEMOS):
            steps += len(run_expert_episode(env, expert, demo_seed(0, i)).actions)
    return steps / (time.perf_counter() - start)


def collect_steps_per_s(workers: int) -> float:
    """End-to-end `collect` into a fresh folder: stored steps over wall time."""
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        collect(TASKS, Path(tmp), num_demos=DEMOS, workers=workers, progress_bar=False)
        elapsed = time.perf_counter() - start
        steps = sum(d.length for t in TASKS for d in read_task_file(task_file(tmp, t))[0])
    return steps / elapsed


def main() -> None:
    raw = raw_steps_per_s()
    one, two = collect_steps_per_s(1), collect_steps_per_s(2)
    print(
        json.dumps(
            {
                "tasks": TASKS,
                "demos_per_task": DEMOS,
                "raw_steps_per_s": round(raw, 1),
                "collect_1_worker_steps_per_s": round(one, 1),
                "collect_2_workers_steps_per_s": round(two, 1),
                "ratio_1_worker_vs_raw": round(one / raw, 3),
                "ratio_2_workers_vs_raw": round(two / raw, 3),
            }
        )
    )


if __name__ == "__main__":
    main()
