"""The policy configuration (architecture and sizes) and named size presets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from demoformer.errors import UserError

ARCHS = ("transformer", "lstm")


@dataclass
class PolicyConfig:
    """Architecture and sizes of a demonstration-conditioned policy (JSON-serialisable)."""

    arch: str = "transformer"
    """The architecture: "transformer" (encoder-decoder) or "lstm" (one-shot-imitation baseline)."""

    obs_dim: int = 39
    """Size of one raw Meta-World observation."""

    action_dim: int = 4
    """Size of one action (each component in [-1, 1])."""

    d_model: int = 128
    """Transformer: width of every token embedding."""

    n_heads: int = 4
    """Transformer: attention heads per attention layer (must divide ``d_model``)."""

    n_encoder_layers: int = 2
    """Transformer: blocks of the demonstration encoder."""

    n_decoder_layers: int = 2
    """Transformer: blocks of the episode decoder."""

    d_ff: int = 256
    """Transformer: hidden width of each block's feed-forward network."""

    dropout: float = 0.0
    """Dropout probability during training (both architectures)."""

    max_demo_tokens: int = 0
    """0: use the whole demonstration; else sub-sample it evenly to at most this many steps,
    always keeping the first and the last step (train and run time see the same tokens)."""

    max_episode_steps: int = 500
    """Transformer: steps of the preallocated decoding cache (longest episode ``act`` can run)."""

    lstm_hidden: int = 128
    """LSTM: hidden size of the demonstration encoder, the attention and the core."""

    lstm_layers: int = 1
    """LSTM: stacked layers of the encoder and of the core."""

    def __post_init__(self) -> None:
        if self.arch not in ARCHS:
            raise UserError(f"unknown policy architecture {self.arch!r} (choose from {ARCHS})")
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.type in ("int", int) and (
                isinstance(value, bool) or not isinstance(value, int)
            ):
                raise UserError(f"policy config {field.name} must be an integer, got {value!r}")
            if field.type in ("float", float) and (
                isinstance(value, bool) or not isinstance(value, (int, float))
            ):
                raise UserError(f"policy config {field.name} must be a number, got {value!r}")
        positive = ("obs_dim", "action_dim", "d_model", "n_heads", "n_encoder_layers")
        positive += ("n_decoder_layers", "d_ff", "max_episode_steps", "lstm_hidden", "lstm_layers")
        for name in positive:
            if getattr(self, name) < 1:
                raise UserError(f"policy config {name} must be >= 1, got {getattr(self, name)}")
        if self.d_model % self.n_heads:
            raise UserError(f"d_model {self.d_model} is not divisible by n_heads {self.n_heads}")
        if not 0.0 <= self.dropout < 1.0:
            raise UserError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.max_demo_tokens < 0 or self.max_demo_tokens == 1:
            raise UserError(f"max_demo_tokens must be 0 (all) or >= 2, got {self.max_demo_tokens}")

    def to_dict(self) -> dict[str, Any]:
        """The configuration as a plain JSON-serialisable dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PolicyConfig:
        """Build from a dict as written by ``to_dict``; unknown keys raise ``UserError``."""
        if not isinstance(d, dict):
            raise UserError(f"policy config must be a JSON object, got {type(d).__name__}")
        known = {field.name for field in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise UserError(f"unknown policy config keys: {', '.join(map(str, unknown))}")
        return cls(**d)


PRESETS: dict[str, PolicyConfig] = {
    "cpu": PolicyConfig(
        d_model=128, n_heads=4, n_encoder_layers=2, n_decoder_layers=2, d_ff=256,
        max_demo_tokens=100, lstm_hidden=128, lstm_layers=1,
    ),
    "gpu": PolicyConfig(
        d_model=256, n_heads=8, n_encoder_layers=4, n_decoder_layers=4, d_ff=1024,
        dropout=0.1, lstm_hidden=256, lstm_layers=2,
    ),
    "paper": PolicyConfig(
        d_model=512, n_heads=8, n_encoder_layers=6, n_decoder_layers=6, d_ff=2048,
        dropout=0.1, lstm_hidden=512, lstm_layers=2,
    ),
}  # fmt: skip


def preset(name: str, arch: str = "transformer", **overrides: Any) -> PolicyConfig:
    """The named size preset for architecture ``arch``, with fields replaced by ``overrides``."""
    if name not in PRESETS:
        raise UserError(f"unknown policy preset {name!r} (choose from {', '.join(PRESETS)})")
    config = PRESETS[name].to_dict()
    config.update(overrides, arch=arch)
    return PolicyConfig.from_dict(config)
