"""Demonstration-conditioned policies by name: the transformer, the LSTM baseline and the MLP of
per-task behaviour cloning."""

from __future__ import annotations

from demoformer.config import PolicyConfig
from demoformer.errors import UserError
from demoformer.policies.base import DemoConditionedPolicy
from demoformer.policies.mlp import MLPPolicy
from demoformer.policies.presets import PRESETS, preset
from demoformer.policies.recurrent import RecurrentPolicy
from demoformer.policies.transformer import TransformerPolicy

POLICIES: dict[str, type[DemoConditionedPolicy]] = {
    "transformer": TransformerPolicy,
    "lstm": RecurrentPolicy,
    "mlp": MLPPolicy,
}


def build_policy(config: PolicyConfig) -> DemoConditionedPolicy:
    """A freshly (Xavier-uniform) initialised policy of architecture ``config.arch``."""
    if config.arch not in POLICIES:
        raise UserError(
            f"unknown policy architecture {config.arch!r} (choose from {list(POLICIES)})"
        )
    return POLICIES[config.arch](config)


__all__ = [
    "POLICIES",
    "PRESETS",
    "DemoConditionedPolicy",
    "MLPPolicy",
    "PolicyConfig",
    "RecurrentPolicy",
    "TransformerPolicy",
    "build_policy",
    "preset",
]
