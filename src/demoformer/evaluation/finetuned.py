"""A fine-tuned run folder as evaluation uses it: its policy, metadata and K demonstrations."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from demoformer.data.store import Demo, read_task_file
from demoformer.errors import UserError
from demoformer.io.platform import resolve_device
from demoformer.policies.checkpoint import load_policy
from demoformer.training.finetune import DEMOS_FILE


def load_run(run_dir: Path | str, device: str) -> tuple[Any, dict, list[Demo]]:
    """The fine-tuned policy of a run folder, its metadata and its K demonstrations."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"{run_dir}: no such run folder")
    policy, metadata = load_policy(run_dir, resolve_device(device))
    if metadata.get("kind") != "finetune":
        raise UserError(f"{run_dir}: not a fine-tuned run (policy kind {metadata.get('kind')!r});"
                        " evaluate the output folder of `demoformer finetune`")  # fmt: skip
    demos, _ = read_task_file(run_dir / DEMOS_FILE)
    return policy, metadata, demos
