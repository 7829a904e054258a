"""Bring your own demonstrations: record a few episodes of a task with your own controller
(here Meta-World's scripted policy stands in for it), save them as plain arrays, then adapt a
pre-trained policy to them from Python, save it as a run folder, run it for an episode, and
measure its success rate.

Usage: python examples/own_demos.py --run runs/reptile --out own [--task push-v3]
(without --run, a small policy starts from random weights: that runs, but rarely succeeds).
The same file then works on the command line:
    demoformer import own/my_demos.npz --task push-v3 --out own/data
    demoformer finetune --run runs/reptile --task push-v3 --num-demos 5 --data own/data --out own/ft
    demoformer evaluate --run own/ft --episodes 20
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import demoformer
from demoformer.config import PolicyConfig
from demoformer.envs.gym_env import SeededMetaWorldEnv
from demoformer.errors import run_script
from demoformer.experts import make_expert


def record(task: str, seeds: list[int]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Your own episodes: (obs [T, 39], actions [T, 4]) up to the first success."""
    env, controller, episodes = SeededMetaWorldEnv(task), make_expert(task), []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        observations, actions = [], []
        for _ in range(500):
            action = np.clip(controller.get_action(obs), -1, 1).astype(np.float32)
            observations.append(obs)
            actions.append(action)
            obs, _, _, _, info = env.step(action)
            if info["success"]:
                break
        episodes.append((np.stack(observations), np.stack(actions)))
    return episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--run", default=None, help="pre-trained run folder")
    parser.add_argument("--task", default="push-v3")
    parser.add_argument("--demos", type=int, default=5)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--max-steps", type=int, default=250)
    args = parser.parse_args()

    demos = record(args.task, seeds=list(range(args.demos)))
    args.out.mkdir(parents=True, exist_ok=True)
    arrays = {f"{key}_{i}": a for i, d in enumerate(demos) for key, a in zip(("obs", "actions"), d)}
    np.savez(args.out / "my_demos.npz", **arrays, **{f"seed_{i}": i for i in range(len(demos))})

    if args.run:
        policy = demoformer.FewShotPolicy.from_pretrained(args.run)
    else:
        policy = demoformer.FewShotPolicy.from_config(PolicyConfig(d_model=32, d_ff=64), seed=0)
    losses = policy.adapt(demos, steps=args.steps, task=args.task)
    print(f"adapted: L_bc {losses[0]:.3f} -> {losses[-1]:.3f}" if losses else "not adapted")
    run = policy.save(args.out / "ft-python")

    env = SeededMetaWorldEnv(args.task)
    obs, _ = env.reset(seed=1_000_000_000)  # an evaluation variation, never a demonstration's
    policy.reset(demos[0])
    steps, success = 0, False
    while steps < args.max_steps and not success:
        obs, _, _, _, info = env.step(policy.act(obs))
        steps, success = steps + 1, bool(info["success"])
    print(f"one episode: success {success} after {steps} steps")

    result = demoformer.evaluate(run, args.task, episodes=args.episodes, max_steps=args.max_steps)
    print(f"{run}: success {result['success_rate']:.0%} over {result['episodes']} episodes")


if __name__ == "__main__":
    run_script(main)
