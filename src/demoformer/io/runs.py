"""Run folders: the resolved configuration (``config.json``) and the metrics log (JSON lines,
mirrored to TensorBoard), shared by pre-training, fine-tuning and PPO experts."""

from __future__ import annotations

import json
import math
from pathlib import Path

from demoformer.config import SCHEMA_VERSION, Config
from demoformer.config.args import as_dict
from demoformer.config.compat import normalize
from demoformer.errors import UserError
from demoformer.io.atomic import read_json, write_json

METRICS_FILE = "metrics.jsonl"
CONFIG_FILE = "config.json"


def write_config(run_dir: Path, resolved: dict, resume: bool = False) -> None:
    """Write the run's resolved configuration, with the tree's ``schema_version``; when
    resuming, refuse other options than those the run was started with, both read by the one
    compatibility rule (``config.compat``: moved fields migrated, missing ones at their
    defaults), naming the keys that differ."""
    path = Path(run_dir) / CONFIG_FILE
    resolved = {"schema_version": SCHEMA_VERSION, **resolved}
    if resume and path.exists():
        old = normalize(read_json(path), Config)
        new = normalize(json.loads(json.dumps(resolved)), Config)
        if old != new:
            diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            raise UserError(
                f"{run_dir}: was started with other options ({', '.join(diff)}); "
                "resume it with the same ones, or use another --out"
            )
    write_json(path, resolved)


PLACES = ("out", "data", "train_data", "resume")
"""Pre-training options that say where a run reads and writes, not what it learns: a run folder
linked from elsewhere holds other values of them."""


def trained_options(config: Config) -> dict[str, dict]:
    """What decides a pre-training's weights, as its ``config.json`` holds it: the ``pretrain``
    section bar ``PLACES``, and the ``policy`` section."""
    pretrain = {k: v for k, v in as_dict(config.pretrain).items() if k not in PLACES}
    return json.loads(json.dumps({"pretrain": pretrain, "policy": config.policy.to_dict()}))


def refuse_other_options(run_dir: Path | str, sections: dict[str, dict]) -> None:
    """Refuse to reuse the finished run ``run_dir`` when its ``config.json`` (read by the one
    compatibility rule) differs from ``sections`` in a key they give, naming the keys: a
    finished run is reused as it is, so it would report another configuration's weights."""
    saved = normalize(read_json(Path(run_dir) / CONFIG_FILE), Config)
    diff = sorted(
        f"{name}.{key}"
        for name, values in sections.items()
        for key, value in values.items()
        if saved.get(name, {}).get(key) != value
    )
    if diff:
        raise UserError(
            f"{run_dir}: holds a finished run trained with other options ({', '.join(diff)}); "
            "use another --out"
        )


class RunLogger:
    """Appends metric records to ``metrics.jsonl`` and mirrors numbers to TensorBoard.

    On resume the log is cut back to ``offset`` bytes (what the saved state had seen), so a
    resumed run's log equals an uninterrupted one's.
    """

    def __init__(self, run_dir: Path, offset: int = 0, purge_step: int | None = None):
        self.path = Path(run_dir) / METRICS_FILE
        with open(self.path, "a+b") as f:
            f.truncate(offset)
        self.file = open(self.path, "a")
        from torch.utils.tensorboard import SummaryWriter  # a second's import, for writers only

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
