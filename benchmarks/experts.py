"""PPO experts: what learning costs over bare simulation, and what a learned expert's action costs
over a scripted one's, both in steps per second measured in this run. Prints one JSON object
on its last line."""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np

from demoformer.config import PPOConfig
from demoformer.envs.factory import make_env, reset_to_seed
from demoformer.experts.ppo.expert_file import load_ppo_expert
from demoformer.experts.ppo.train import train_experts
from demoformer.experts.scripted import scripted_expert

TASK = "push-v3"
STEPS = 16_000


def steps_per_s(act, steps: int = STEPS) -> float:
    """Environment steps per second with ``act(obs)`` choosing each action (500-step episodes)."""
    env = make_env(TASK)
    obs = reset_to_seed(env, 0)
    start = time.perf_counter()
    for t in range(steps):
        obs, _, _, truncated, _ = env.step(np.clip(act(obs), -1, 1))
        if truncated:
            obs = reset_to_seed(env, t)
    return steps / (time.perf_counter() - start)


def ppo_steps_per_s(out: Path) -> float:
    """`demoformer expert train` with the default config (one process, 8 environments; the
    evaluations cut to one episode each); the run is kept for the action benchmark."""
    config = PPOConfig(timesteps=STEPS, eval_every=10 * STEPS, eval_episodes=1, report_episodes=1)
    start = time.perf_counter()
    train_experts([TASK], out, config)
    return STEPS / (time.perf_counter() - start)


def main() -> None:
    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        rng = np.random.default_rng(0)
        raw = steps_per_s(lambda _: rng.uniform(-1, 1, 4))
        ppo = ppo_steps_per_s(Path(tmp))
        scripted = steps_per_s(scripted_expert(TASK).get_action, 4000)
        learned = steps_per_s(load_ppo_expert(Path(tmp), TASK).get_action, 4000)
    print(
        json.dumps(
            {
                "raw_steps_per_s": round(raw, 1),
                "ppo_train_steps_per_s": round(ppo, 1),
                "ppo_train_vs_raw": round(ppo / raw, 3),
                "collect_ppo_vs_scripted": round(learned / scripted, 3),
            }
        )
    )


if __name__ == "__main__":
    main()
