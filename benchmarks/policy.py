"""Policy speed on this machine (the "cpu" preset transformer, torch's default thread count).

1. one run-time step with 100 parallel episodes at steps 10, 100 and 500: cached decoding
   (``act``) versus a full recompute (``forward`` over the whole prefix);
2. one training step (forward, behaviour-cloning loss, backward, Adam) of our transformer versus
   ``torch.nn.Transformer`` with the same sizes, input projections and head, on 16 pairs;
3. training pairs per second of the default configuration.

Prints one JSON object on the last line. Run: ``.venv/bin/python benchmarks/policy.py``.
"""

from __future__ import annotations

import json
import statistics
import time
import warnings
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from demoformer.policies import PolicyConfig, build_policy, preset
from demoformer.policies.base import pad_demonstrations
from demoformer.policies.transformer import sinusoidal_positions

EPISODES = 100
STEPS = (10, 100, 500)
ROLLOUTS = 3
TRAIN_PAIRS = 16
TRAIN_REPEATS = 20
LENGTH_RANGE = (80, 100)


@dataclass
class Demo:
    """A random demonstration."""

    obs: np.ndarray
    actions: np.ndarray


def random_demos(rng: np.random.Generator, n: int) -> list[Demo]:
    """``n`` random demonstrations of about 100 steps."""
    lengths = rng.integers(LENGTH_RANGE[0], LENGTH_RANGE[1] + 1, size=n)
    lengths[0] = LENGTH_RANGE[1]
    return [
        Demo(
            rng.normal(size=(k, 39)).astype(np.float32),
            rng.uniform(-1, 1, size=(k, 4)).astype(np.float32),
        )
        for k in lengths
    ]


class NNTransformerBaseline(nn.Module):
    """``torch.nn.Transformer`` (batch_first, norm_first) with our input projections and head."""

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        self.register_buffer("obs_mean", torch.zeros(config.obs_dim))
        self.register_buffer("obs_std", torch.ones(config.obs_dim))
        self.demo_in = nn.Linear(config.obs_dim + config.action_dim, config.d_model)
        self.obs_in = nn.Linear(config.obs_dim, config.d_model)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            self.transformer = nn.Transformer(
                d_model=config.d_model,
                nhead=config.n_heads,
                num_encoder_layers=config.n_encoder_layers,
                num_decoder_layers=config.n_decoder_layers,
                dim_feedforward=config.d_ff,
                dropout=config.dropout,
                activation="gelu",
                batch_first=True,
                norm_first=True,
            )
        self.head = nn.Linear(config.d_model, config.action_dim)
        self.register_buffer("positions", sinusoidal_positions(1024, config.d_model))

    def forward(
        self, demo_obs: Tensor, demo_actions: Tensor, demo_mask: Tensor, obs: Tensor, mask: Tensor
    ) -> Tensor:
        """Teacher-forced actions, as ``DemoConditionedPolicy.forward``."""
        demo_obs = (demo_obs - self.obs_mean) / self.obs_std
        obs = (obs - self.obs_mean) / self.obs_std
        src = self.demo_in(torch.cat([demo_obs, demo_actions], -1))
        src = src + self.positions[: src.shape[1]]
        tgt = self.obs_in(obs) + self.positions[: obs.shape[1]]
        causal = nn.Transformer.generate_square_subsequent_mask(obs.shape[1])
        out = self.transformer(
            src,
            tgt,
            tgt_mask=causal,
            src_key_padding_mask=~demo_mask,
            memory_key_padding_mask=~demo_mask,
            tgt_is_causal=True,
        )
        return torch.tanh(self.head(out)).masked_fill(~mask.unsqueeze(-1), 0.0)


def timed(fn, *args) -> float:
    """Seconds that one call ``fn(*args)`` takes."""
    start = time.perf_counter()
    fn(*args)
    return time.perf_counter() - start


def bench_decoding(config: PolicyConfig, rng: np.random.Generator) -> dict[str, float]:
    """Seconds of one step at each of ``STEPS``: cached ``act`` versus ``forward`` on the prefix.

    A cached step's time is the median of the three steps ending there over ``ROLLOUTS`` rollouts.
    """
    policy = build_policy(config).eval()
    demos = random_demos(rng, EPISODES)
    obs = rng.normal(size=(EPISODES, max(STEPS), 39)).astype(np.float32)
    step_times = np.zeros((ROLLOUTS, max(STEPS)))
    for r in range(ROLLOUTS):
        policy.reset(demos)
        for t in range(max(STEPS)):
            step_times[r, t] = timed(policy.act, obs[:, t])
    results: dict[str, float] = {}
    demo_tensors = pad_demonstrations(demos)
    with torch.no_grad():
        for t in STEPS:
            results[f"cached_step_s_at_{t}"] = float(np.median(step_times[:, t - 3 : t]))
            prefix = torch.from_numpy(obs[:, :t])
            mask = torch.ones(EPISODES, t, dtype=torch.bool)
            full = [timed(policy, *demo_tensors, prefix, mask) for _ in range(ROLLOUTS)]
            results[f"full_recompute_s_at_{t}"] = statistics.median(full)
    return results


def training_batch(rng: np.random.Generator) -> tuple[Tensor, ...]:
    """16 (demonstration, episode) pairs with ~100 steps each, plus target actions."""
    demo_obs, demo_actions, demo_mask = pad_demonstrations(random_demos(rng, TRAIN_PAIRS))
    episode = pad_demonstrations(random_demos(rng, TRAIN_PAIRS))
    return demo_obs, demo_actions, demo_mask, *episode


def train_step_fn(model: nn.Module, batch: tuple[Tensor, ...]):
    """A closure doing one behaviour-cloning training step of ``model`` on ``batch``."""
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    demo_obs, demo_actions, demo_mask, obs, target, mask = batch
    valid = mask.unsqueeze(-1).float()

    def step() -> None:
        optimizer.zero_grad(set_to_none=True)
        predicted = model(demo_obs, demo_actions, demo_mask, obs, mask)
        loss = (F.mse_loss(predicted, target, reduction="none") * valid).sum() / (
            valid.sum() * target.shape[-1]
        )
        loss.backward()
        optimizer.step()

    return step


def bench_training(config: PolicyConfig, rng: np.random.Generator) -> dict[str, float]:
    """Median seconds of one training step: ours versus ``nn.Transformer`` (interleaved runs)."""
    batch = training_batch(rng)
    ours = train_step_fn(build_policy(config).train(), batch)
    baseline = train_step_fn(NNTransformerBaseline(config).train(), batch)
    for _ in range(3):
        ours()
        baseline()
    ours_times, baseline_times = [], []
    for _ in range(TRAIN_REPEATS):
        ours_times.append(timed(ours))
        baseline_times.append(timed(baseline))
    return {
        "train_step_s": statistics.median(ours_times),
        "nn_transformer_train_step_s": statistics.median(baseline_times),
    }


def main() -> None:
    """Run the three measurements and print the JSON summary last."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    config = preset("cpu", "transformer")
    started = time.perf_counter()
    timings = bench_decoding(config, rng)
    timings.update(bench_training(config, rng))
    summary = {
        "cached_speedup_at_500": timings["full_recompute_s_at_500"]
        / timings["cached_step_s_at_500"],
        "cached_cost_ratio_500_vs_10": timings["cached_step_s_at_500"]
        / timings["cached_step_s_at_10"],
        "train_step_ratio_vs_nn_transformer": timings["train_step_s"]
        / timings["nn_transformer_train_step_s"],
        "train_pairs_per_s": TRAIN_PAIRS / timings["train_step_s"],
        "timings_s": timings,
        "config": config.to_dict(),
        "torch_threads": torch.get_num_threads(),
        "torch_version": torch.__version__,
        "benchmark_wall_s": time.perf_counter() - started,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
