"""Demonstration-conditioned policies: the transformer and the LSTM baseline, by name."""

from __future__ import annotations

from demoformer.config import PolicyConfig
from demoformer.errors import UserError
from demoformer.policies.base import DemoConditionedPolicy
from demoformer.policies.presets import PRESETS, preset
from demoformer.policies.recurrent import RecurrentPolicy
from demoformer.policies.transformer import TransformerPolicy

POLICIES: dict[str, type[DemoConditionedPolicy]] = {
    "transformer": TransformerPolicy,
    "lstm": RecurrentPolicy,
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
    "PolicyConfig",
    "RecurrentPolicy",
    "TransformerPolicy",
    "build_policy",
    "preset",
]
