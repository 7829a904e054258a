"""Which expert demonstrates a collection, and what its dataset files record of it: Meta-World's
scripted policies, or learned PPO experts checked for task, observation size and success."""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from pathlib import Path

from demoformer.config import CollectConfig
from demoformer.errors import UserError


@dataclass
class ExpertSource:
    """Which expert demonstrates: its kind, the experts folder (PPO), the std of the noise on its
    executed actions (DART) and what files record."""

    kind: str = "scripted"
    experts_dir: str | None = None
    identity: dict = field(default_factory=dict)
    action_noise: float = 0.0

    def attrs(self, task: str) -> dict:
        """The dataset file attributes naming this expert for ``task`` and its action noise."""
        if self.kind == "scripted":
            expert = dict(expert="metaworld.policies (scripted)", expert_kind="scripted")
        else:
            expert = dict(expert_kind="ppo", **self.identity[task])
        return expert | dict(action_noise=float(self.action_noise))


def check_same_origin(path: Path, attrs: dict, expected: dict) -> None:
    """Refuse to top up the task file at ``path`` (its ``attrs``) with demonstrations of another
    origin than ``expected`` (the attributes a new writer would record): expert kind and id,
    and the action noise (DART; files without it hold clean demonstrations)."""
    found = (attrs.get("expert_kind", "scripted"), attrs.get("expert_id"))
    if found != (expected["expert_kind"], expected.get("expert_id")):
        origin = attrs.get("expert")
        raise UserError(
            f"{path}: holds demonstrations of another origin ({origin}); use another --out"
        )
    noise, wanted = (float(a.get("action_noise", 0.0)) for a in (attrs, expected))
    if noise != wanted:
        raise UserError(
            f"{path}: holds demonstrations collected with --action-noise {noise:g}, not"
            f" {wanted:g}; use another --out"
        )


def ppo_source(
    tasks: list[str], experts_dir: Path, min_success: float
) -> tuple[ExpertSource, dict[str, float]]:
    """The learned experts of ``tasks`` (each checked: right task, right observation size)
    and, by task, the success rates of those to skip because they succeed too rarely. (PyTorch
    is imported here, so that a collection with scripted experts does without it.)"""
    from demoformer.experts.ppo.expert_file import (
        expert_identity,
        load_ppo_expert,
        read_experts_index,
    )

    summaries = read_experts_index(experts_dir)
    identity, skipped = {}, {}
    for task in tasks:
        load_ppo_expert(experts_dir, task)
        summary = summaries[task]
        if summary["success_rate"] < min_success:
            skipped[task] = summary["success_rate"]
            continue
        path = Path(experts_dir) / summary["file"]
        identity[task] = dict(
            expert=f"ppo ({Path(experts_dir).resolve() / summary['file']})",
            expert_id=expert_identity(path),
            expert_success=summary["success_rate"],
            expert_timesteps=summary["timesteps"],
        )
    return ExpertSource("ppo", str(experts_dir), identity), skipped


def expert_source(tasks: list[str], config: CollectConfig) -> tuple[ExpertSource, list[str]]:
    """The expert of a collection and the tasks it collects (a PPO expert that succeeds too
    rarely is reported on stderr and its task left out)."""
    if config.expert == "scripted":
        return ExpertSource(action_noise=config.action_noise), tasks
    if not config.experts:
        raise UserError("--expert ppo needs --experts EXPERTS (from demoformer expert train)")
    source, skipped = ppo_source(tasks, Path(config.experts), config.min_expert_success)
    for task, rate in skipped.items():
        print(
            f"demoformer: skipping {task}: its PPO expert succeeds on {rate:.0%} of its"
            f" report variations (< --min-expert-success {config.min_expert_success:.0%})",
            file=sys.stderr,
        )
    source = dataclasses.replace(source, action_noise=config.action_noise)
    return source, [t for t in tasks if t not in skipped]
