"""The experts that demonstrate tasks: Meta-World's scripted policies (``scripted``) and PPO
policies learned per task (``ppo``: training, the expert file format, the experts folder)."""

from __future__ import annotations

from pathlib import Path

from demoformer.config import EXPERT_KINDS
from demoformer.errors import UserError
from demoformer.experts.scripted import scripted_expert


def make_expert(task: str, kind: str = "scripted", experts_dir: Path | None = None):
    """The expert of ``kind`` for ``task``: Meta-World's scripted one, or a learned PPO one
    (only that imports PyTorch: collecting with scripted experts does without it)."""
    if kind == "scripted":
        return scripted_expert(task)
    if kind == "ppo":
        if experts_dir is None:
            raise UserError("--expert ppo needs --experts EXPERTS (from demoformer expert train)")
        import torch

        from demoformer.experts.ppo.expert_file import load_ppo_expert

        torch.set_num_threads(1)
        return load_ppo_expert(experts_dir, task)
    raise UserError(f"unknown expert {kind!r}; choose from {', '.join(EXPERT_KINDS)}")
