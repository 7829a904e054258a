"""Benchmark: the cost of evaluation over the simulator alone, and the speed-up of two workers.

A freshly initialised default transformer (it mostly fails, so episodes run to the step cap) is
saved as a fine-tuned run with one expert demonstration. Arms, all on the same variations and
with the same step cap:

* ``simulator``: one environment stepped with a constant action, episode after episode, for as
  many steps as each evaluated episode lasted (no policy, no batching);
* ``ours_1_worker`` / ``ours_2_workers``: ``demoformer.evaluate.evaluate`` with 1 and 2 workers.

Prints progress, then one JSON line with ``ratio_vs_simulator`` (ours with 1 worker / simulator),
``speedup_2_workers`` (1 worker / 2 workers, medians over rounds that interleave the two arms; the
evaluation worker pool starts once, in the first round, and serves the others), its bound
``speedup_2_workers_bound`` (batches are fixed by episode index, so 5 batches on 2 workers can
be at most 5/3 faster: the default 120 episodes make 6 batches of 20, 3 a worker),
``policy_share`` (fraction of the per-step time spent in ``policy.act``) and the raw timings;
CPU seconds too, since wall times on a machine shared with other work mostly measure the
contention. Goals: ratio <= 1.25, speed-up >= 1.7.

    .venv/bin/python benchmarks/evaluate.py [--episodes 120] [--max-steps 150] [--task push-v3]
                                            [--batch-size N] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def make_run(task: str, run_dir: Path) -> None:
    """Save a default transformer and one expert demonstration of ``task`` as a fine-tuned run."""
    from demoformer.data.store import Demo, write_task_file
    from demoformer.envs.factory import make_env
    from demoformer.envs.seeds import demo_seed
    from demoformer.experts.scripted import run_expert_episode, scripted_expert
    from demoformer.policies import PolicyConfig, build_policy
    from demoformer.policies.checkpoint import save_policy

    seed = demo_seed(0, 0)
    episode = run_expert_episode(make_env(task), scripted_expert(task), seed)
    demo = Demo(episode.obs, episode.actions, episode.rewards, seed, task)
    metadata = {"kind": "finetune", "task": task, "num_demos": 1, "demo_seeds": [seed]}
    save_policy(run_dir, build_policy(PolicyConfig()), metadata)
    write_task_file(run_dir / "demonstrations.hdf5", task, [demo], {})


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and of its finished child processes."""
    own, children = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def simulator_alone(task: str, seeds: list[int], lengths: list[int]) -> float:
    """Seconds to step one environment through every variation with a constant action."""
    from demoformer.envs.factory import make_env, reset_to_seed

    start = time.perf_counter()
    env = make_env(task)
    action = np.zeros(4, dtype=np.float32)
    for seed, length in zip(seeds, lengths, strict=True):
        reset_to_seed(env, seed)
        for _ in range(length):
            env.step(action)
    return time.perf_counter() - start


def main() -> None:
    """Run the three arms and print the JSON summary as the last line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="push-v3")
    parser.add_argument("--episodes", type=int, default=120, help="6 batches of 20")
    parser.add_argument("--max-steps", type=int, default=150)
    parser.add_argument("--batch-size", type=int, default=None, help="default: evaluate's")
    parser.add_argument("--repeats", type=int, default=3, help="rounds of both arms (medians)")
    args = parser.parse_args()

    from demoformer.evaluation.evaluate import evaluate

    load_before = os.getloadavg()[0]

    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp)
        make_run(args.task, run_dir)
        common = dict(task=args.task, episodes=args.episodes, max_steps=args.max_steps,
                      device="cpu")  # fmt: skip
        if args.batch_size:
            common["batch_size"] = args.batch_size
        timings, cpu, results, rounds = {}, {}, {}, {1: [], 2: []}
        for _ in range(args.repeats):  # arms interleaved; the worker pool starts in round one
            for workers in (1, 2):
                start, start_cpu = time.perf_counter(), cpu_seconds()
                results[workers] = evaluate(run_dir, workers=workers, **common)
                rounds[workers].append(time.perf_counter() - start)
                cpu[workers] = cpu_seconds() - start_cpu
                print(f"ours, {workers} worker(s): {rounds[workers][-1]:.2f} s", flush=True)
        timings = {w: statistics.median(t) for w, t in rounds.items()}
    one = results[1]
    batches = math.ceil(args.episodes / one["batch_size"])
    assert one["per_episode"] == results[2]["per_episode"], "workers changed the results"
    seeds = [r["seed"] for r in one["per_episode"]]
    lengths = [r["length"] for r in one["per_episode"]]
    start_cpu = cpu_seconds()
    simulator = simulator_alone(args.task, seeds, lengths)
    simulator_cpu = cpu_seconds() - start_cpu
    print(f"simulator alone: {simulator:.2f} s", flush=True)
    timing = one["timing"]
    summary = {
        "ratio_vs_simulator": timings[1] / simulator,
        "speedup_2_workers": timings[1] / timings[2],
        "speedup_2_workers_bound": batches / math.ceil(batches / 2),
        "policy_share": timing["policy_s"] / (timing["policy_s"] + timing["env_s"]),
        "cpu_ratio_vs_simulator": cpu[1] / simulator_cpu,
        "simulator_s": simulator,
        "ours_1_worker_s": timings[1],
        "ours_2_workers_s": timings[2],
        "rounds_s": rounds,
        "speedup_2_workers_first_round": rounds[1][0] / rounds[2][0],
        "cpu_s": {"simulator": simulator_cpu, "ours_1_worker": cpu[1], "ours_2_workers": cpu[2]},
        "policy_s_1_worker": timing["policy_s"],
        "env_s_1_worker": timing["env_s"],
        "policy_ms_per_call": 1e3 * timing["policy_s"] / timing["policy_calls"],
        "env_ms_per_step": 1e3 * timing["env_s"] / timing["env_steps"],
        "env_steps": int(sum(lengths)),
        "episodes": args.episodes,
        "max_steps": args.max_steps,
        "task": args.task,
        "success_rate": one["success_rate"],
        "batch_size": one["batch_size"],
        "cpus": os.cpu_count(),
        "load_average_before": load_before,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
