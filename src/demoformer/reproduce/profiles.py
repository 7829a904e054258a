"""Reproduction profiles: named sets of dotted overrides of the configuration tree (whose own
defaults are the quick profile), and the task lists each setting of the grid uses."""

from __future__ import annotations

import dataclasses
from typing import Any

from demoformer.config import Config
from demoformer.config.args import override
from demoformer.envs.catalog import Setting, get_setting
from demoformer.errors import UserError
from demoformer.policies.presets import preset_overrides


def _every_batch(size: int) -> dict[str, int]:
    """One batch size for pre-training, Reptile's inner loop and fine-tuning."""
    keys = ("pretrain.batch_size", "pretrain.reptile.inner_batch_size", "adapt.batch_size")
    return dict.fromkeys(keys, size)


PROFILES: dict[str, dict[str, Any]] = {
    "smoke": {
        "grid.settings": ["reach-to-pick-place"], "grid.ks": [1, 2], "grid.seeds": [0],
        "grid.test_tasks": 1, "grid.train_tasks": 2, "collect.num_demos": 4,
        "eval.episodes": 2, "eval.max_steps": 30, "policy.d_model": 32, "policy.d_ff": 64,
        "policy.lstm_hidden": 32, "policy.max_demo_tokens": 16, "pretrain.steps": 8,
        "pretrain.eval_every": 8, "pretrain.validation.steps": 2,
        "pretrain.validation.demos": 2, "pretrain.validation.heldout": 2,
        "pretrain.reptile.inner_steps": 2, "adapt.steps": 3, **_every_batch(4),
        "parallel.workers": 2,
    },
    "quick": {},
    "cpu": {
        "grid.test_tasks": 0, "eval.episodes": 50, "eval.max_steps": 500,
    },
    "paper": {
        "grid.ks": [1, 5, 10, 15, 20], "grid.seeds": [0, 1, 2, 3], "grid.test_tasks": 0,
        "collect.num_demos": 5000, "eval.episodes": 100, "eval.max_steps": 500,
        **preset_overrides("gpu"), "pretrain.steps": 200_000, **_every_batch(64),
        "pretrain.eval_every": 5000, "pretrain.patience": 5, "pretrain.validation.steps": 200,
        "pretrain.validation.heldout": 20, "adapt.steps": 500,
        "adapt.lr": 3e-4, "pretrain.lr": 3e-4, "pretrain.reptile.inner_lr": 3e-4,
        "pretrain.reptile.inner_steps": 10, "runtime.device": "auto",
    },
}  # fmt: skip
"""The quick profile is the tree's defaults; the others say only how they differ from it."""


def build_config(profile: str = "quick", *layers: dict[str, Any]) -> Config:
    """The tree with the named profile's overrides, then each layer of dotted overrides in turn
    (values may be strings, parsed to the field's type); the grid's settings are checked."""
    if profile not in PROFILES:
        raise UserError(f"unknown profile {profile!r}; choose from {', '.join(PROFILES)}")
    config = override(Config(), PROFILES[profile])
    for layer in layers:
        config = override(config, layer)
    for setting in config.grid.settings:
        get_setting(setting)
    return config


def plan(config: Config) -> list[Setting]:
    """The grid's settings, their train and test lists trimmed to ``grid.train_tasks`` and
    ``grid.test_tasks`` (0: all)."""
    grid, plans = config.grid, []
    for name in grid.settings:
        s = get_setting(name)
        train, test = s.train[: grid.train_tasks or None], s.test[: grid.test_tasks or None]
        plans.append(dataclasses.replace(s, train=train, test=test))
    return plans
