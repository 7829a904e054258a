"""A fine-tuned run folder as evaluation uses it: its policy, metadata and K demonstrations,
loaded through ``FewShotPolicy``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from demoformer.data.store import Demo
from demoformer.errors import UserError
from demoformer.training.fewshot import FewShotPolicy


def load_finetuned(run_dir: Path | str, device: str) -> FewShotPolicy:
    """The ``FewShotPolicy`` of a fine-tuned run folder (refusing any other kind of run)."""
    policy = FewShotPolicy.from_pretrained(run_dir, device)
    kind = policy.metadata.get("kind")
    if kind != "finetune" or not policy.demos:
        raise UserError(f"{run_dir}: not a fine-tuned run (policy kind {kind!r});"
                        " evaluate the output folder of `demoformer finetune`")  # fmt: skip
    return policy


def load_run(run_dir: Path | str, device: str) -> tuple[Any, dict, list[Demo]]:
    """The fine-tuned policy module of a run folder, its metadata and its K demonstrations."""
    policy = load_finetuned(run_dir, device)
    return policy.module, policy.metadata, policy.demos
