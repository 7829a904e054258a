"""Run folders: the resolved configuration, the metrics log (JSON lines and TensorBoard) and
the device choice."""

from __future__ import annotations

import json
import math
from pathlib import Path

import torch

from demoformer.errors import UserError

METRICS_FILE = "metrics.jsonl"
CONFIG_FILE = "config.json"


def sized_policy_config(preset_name: str, arch: str, d_model: int = 0, max_demo_tokens: int = -1):
    """A size preset with the command line's width (0: keep) and demonstration sub-sampling
    (-1: keep) overrides; the LSTM's hidden size follows the width."""
    from demoformer.policies import preset

    overrides: dict = {}
    if d_model:
        overrides.update(d_model=d_model, lstm_hidden=d_model, d_ff=2 * d_model)
    if max_demo_tokens >= 0:
        overrides["max_demo_tokens"] = max_demo_tokens
    return preset(preset_name, arch, **overrides)


def resolve_device(name: str) -> torch.device:
    """``auto`` is CUDA when available, else the CPU; an unavailable CUDA is a clear error."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise UserError("--device cuda asked for, but no CUDA device is available")
    if name != "cpu" and not name.startswith("cuda"):
        raise UserError(f"unknown device {name!r}; use cpu, cuda or auto")
    return torch.device(name)


class RunLogger:
    """Appends metric records to ``metrics.jsonl`` and mirrors numbers to TensorBoard.

    On resume the log is cut back to ``offset`` bytes (what the saved state had seen), so a
    resumed run's log equals an uninterrupted one's.
    """

    def __init__(self, run_dir: Path, offset: int = 0, purge_step: int | None = None):
        from torch.utils.tensorboard import SummaryWriter

        self.path = Path(run_dir) / METRICS_FILE
        with open(self.path, "a+b") as f:
            f.truncate(offset)
        self.file = open(self.path, "a")
        self.tb = SummaryWriter(str(Path(run_dir) / "tensorboard"), purge_step=purge_step)

    def log(self, record: dict) -> None:
        """Write one record; its numeric fields go to TensorBoard at ``record['step']``."""
        self.file.write(json.dumps(record) + "\n")
        self.file.flush()
        step = record.get("step", 0)
        for key, value in record.items():
            if key != "step" and isinstance(value, int | float) and math.isfinite(value):
                self.tb.add_scalar(key, value, step)
            elif isinstance(value, dict):
                for sub, v in value.items():
                    if isinstance(v, int | float):
                        self.tb.add_scalar(f"{key}/{sub}", v, step)

    @property
    def offset(self) -> int:
        """Bytes written so far (saved with the training state)."""
        self.file.flush()
        return self.path.stat().st_size

    def close(self) -> None:
        """Flush and close both logs."""
        self.file.close()
        self.tb.close()
