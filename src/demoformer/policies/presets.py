"""Named size presets: sets of overrides of the ``policy`` section (whose own defaults are the
quick profile's sizes). ``cpu`` is the width that fits a laptop; ``gpu`` the paper profile's;
``paper`` the paper's own sizes."""

from __future__ import annotations

import dataclasses
from typing import Any

from demoformer.config import PolicyConfig
from demoformer.errors import UserError

PRESETS: dict[str, dict[str, Any]] = {
    "cpu": dict(d_model=128, d_ff=256, max_demo_tokens=100, lstm_hidden=128),
    "gpu": dict(
        d_model=256, n_heads=8, n_encoder_layers=4, n_decoder_layers=4, d_ff=1024, dropout=0.1,
        max_demo_tokens=0, lstm_hidden=256, lstm_layers=2,
    ),
    "paper": dict(
        d_model=512, n_heads=8, n_encoder_layers=6, n_decoder_layers=6, d_ff=2048, dropout=0.1,
        max_demo_tokens=0, lstm_hidden=512, lstm_layers=2,
    ),
}  # fmt: skip


def preset_overrides(name: str) -> dict[str, Any]:
    """The dotted overrides (``policy.FIELD``) of the named preset."""
    if name not in PRESETS:
        raise UserError(f"unknown policy preset {name!r} (choose from {', '.join(PRESETS)})")
    return {f"policy.{k}": v for k, v in PRESETS[name].items()}


def preset(name: str, arch: str = "transformer", **overrides: Any) -> PolicyConfig:
    """The policy section with the named preset applied, for architecture ``arch``, with fields
    replaced by ``overrides``."""
    preset_overrides(name)
    return dataclasses.replace(PolicyConfig(), **(PRESETS[name] | overrides | {"arch": arch}))
