"""The rollout loop at the bottom of evaluation: N episodes as one batch, one simulator per
episode and one batched ``policy.act`` per step; finished episodes leave the batch. Episode ``i``
runs on the variation of its seed, conditioned on one of the K demonstrations (or on all)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from demoformer.config import DEMO_SELECTS, EvalConfig
from demoformer.data.pairs import concatenated
from demoformer.data.store import Demo
from demoformer.envs.catalog import ACTION_DIM, MAX_EPISODE_STEPS
from demoformer.envs.factory import make_envs, reset_to_seed
from demoformer.errors import UserError
from demoformer.evaluation.metrics import start_trackers


@dataclass(frozen=True)
class RolloutSpec:
    """How episodes run, shared by evaluation (``rollout_spec`` of the ``eval`` section) and the
    validation's success in simulation."""

    demo_select: str = "seed"
    """seed, all, nearest or concat (``eval.demo_select``)."""
    max_steps: int = 500
    """Step limit per episode."""
    stop_at_success: bool = True
    """End an episode at its first success (``not eval.full_return``)."""
    rng_seed: int = 0
    """Seed of the choice of conditioning demonstration (the evaluation seed)."""


def rollout_spec(config: EvalConfig) -> RolloutSpec:
    """The rollout spec of the ``eval`` section."""
    return RolloutSpec(config.demo_select, config.max_steps, not config.full_return, config.seed)


def choose_demo(seed: int, num_demos: int, rng_seed: int = 0) -> int:
    """Index of the demonstration that conditions the episode of variation ``seed``."""
    return int(np.random.default_rng([rng_seed % 2**63, seed % 2**63]).integers(num_demos))


def rollout(
    policy,
    task: str,
    demos: Sequence[Demo],
    seeds: Sequence[int],
    spec: RolloutSpec | None = None,
    *,
    envs: Sequence | None = None,
    on_step: Callable[[int, Any], None] | None = None,
    on_done: Callable[[int], None] | None = None,
    stats: dict[str, float] | None = None,
) -> list[dict]:
    """Run one episode per seed as ``spec`` says, as one batch; per-episode return, length,
    success, seeds and every registered metric's values (``metrics``).

    ``envs`` (one per seed) replaces the default fresh environments; ``on_step(i, env)`` is called
    after the reset and after every step of episode ``i``; ``on_done(n)`` when ``n`` episodes end;
    ``stats`` accumulates ``policy_s``, ``env_s``, ``policy_calls`` and ``env_steps``.
    """
    spec = spec or RolloutSpec()
    demo_select, max_steps = spec.demo_select, spec.max_steps
    check_rollout_args(demos, seeds, demo_select, max_steps)
    k = len(demos)
    chosen = [choose_demo(s, k, spec.rng_seed) for s in seeds]
    rows = k if demo_select == "all" else 1
    row_demos = [demos[j] for c in chosen for j in (range(k) if rows > 1 else [c])]
    envs = list(envs) if envs is not None else make_envs(task, len(seeds))
    obs = np.stack([reset_to_seed(env, s) for env, s in zip(envs, seeds, strict=True)])
    if demo_select == "nearest":
        chosen = nearest_demos(demos, obs)
        row_demos = [demos[c] for c in chosen]
    if demo_select == "concat":
        row_demos = [concatenated(demos)] * len(seeds)
    for i, env in enumerate(envs if on_step else ()):
        on_step(i, env)
    n = len(seeds)
    returns, lengths, success = np.zeros(n), np.zeros(n, dtype=int), np.zeros(n, dtype=bool)
    trackers = [start_trackers(task, o, demos) for o in obs]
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
            for tracker in trackers[i]:
                tracker.update(o, info)
            if on_step:
                on_step(i, envs[i])
            ended = terminated or truncated or lengths[i] >= max_steps
            if not (ended or (spec.stop_at_success and success[i])):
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
        add_stats(stats, timing)
    records, one = [], demo_select in ("seed", "nearest")  # one demonstration per episode
    for i, (s, c) in enumerate(zip(seeds, chosen, strict=True)):
        record = {"seed": int(s), "demo_seed": int(demos[c].seed) if one else None,
                  "success": bool(success[i]), "return": float(returns[i]),
                  "length": int(lengths[i])}  # fmt: skip
        for tracker in trackers[i]:
            record |= tracker.record()
        records.append(record)
    return records


def nearest_demos(demos: Sequence[Demo], obs: np.ndarray) -> list[int]:
    """Per episode, the index of the demonstration whose first observation is nearest to the
    episode's first observation ``obs`` [N, obs_dim] (the closest object and goal placement)."""
    starts = np.stack([np.asarray(d.obs[0], dtype=np.float64) for d in demos])
    distances = np.linalg.norm(obs[:, None, :] - starts[None, :, :], axis=-1)
    return [int(i) for i in distances.argmin(axis=1)]


def check_rollout_args(demos, seeds, demo_select: str, max_steps: int) -> None:
    """One-line errors for an empty batch, an unknown demo selection, a step limit beyond
    Meta-World's, or evaluation seeds that are demonstration seeds (leakage)."""
    if not demos or not seeds:
        raise UserError("an evaluation needs at least one demonstration and one episode")
    if demo_select not in DEMO_SELECTS:
        raise UserError(f"unknown demo selection {demo_select!r} (choose from {DEMO_SELECTS})")
    if not 1 <= max_steps <= MAX_EPISODE_STEPS:
        raise UserError(f"max_steps must be in [1, {MAX_EPISODE_STEPS}], got {max_steps}")
    leaked = sorted({int(s) for s in seeds} & {int(d.seed) for d in demos})
    if leaked:
        raise UserError(f"evaluation seeds {leaked[:5]} are demonstration seeds (leakage)")


def add_stats(total: dict[str, float], part: dict[str, float]) -> None:
    """Add the timing stats ``part`` into ``total``."""
    for key, value in part.items():
        total[key] = total.get(key, 0.0) + value
